"""A leaner single-threaded executor for the graph's nodes.

Why: at 500 Hz most of a node's time went to rclpy's executor, not to its callbacks
(``python -m aerial_manipulator.bench.graph --profile``). For every wake-up
:class:`rclpy.executors.SingleThreadedExecutor` rebuilds its wait set from scratch in Python
(filters every entity through its callback group, enters each handle's context in an
``ExitStack``, constructs a new ``WaitSet``), then wraps each ready callback in a ``Task``
coroutine whose bookkeeping triggers the executor's own guard condition twice — so the next
wait returns at once just to rebuild the set again.

:class:`LeanExecutor` keeps the same contract for what the graph uses — subscriptions,
timers, services (the parameter services), guard conditions, on one thread — and does less:

* the entity lists, their handles (entered once, kept alive while cached) and one
  ``WaitSet`` are rebuilt only when a node is added or removed or a node's entities change
  (compared by identity, and only after :meth:`LeanExecutor.wake`: rclpy's node calls it on
  every entity it creates or destroys: comparing on every wake-up cost more than the wait);
  refilling the wait set calls pre-bound ``add_*`` methods on the kept handles;
* the services — rclpy's parameter services, 7 of a graph node's ~15 entities — join the
  wait set at least every :data:`SERVICE_POLL_S`, not on every wake-up: each entity added
  is one pybind11 call, the refill was most of a wake-up's own cost, and at 500 Hz a node
  wakes two or three times a tick. A wait without them ends when their turn comes (then
  they are waited on for the rest of the caller's timeout), so a request waits at most
  :data:`SERVICE_POLL_S` longer; a node idle for that long waits with them in;
* after one wait it runs *every* ready callback directly, in rclpy's order (per node:
  timers, subscriptions, guard conditions, services), then waits again;
* a ready subscription is taken until its queue is empty (:data:`MAX_TAKES` at most), where
  rclpy takes one message per wake-up: a subscriber of a 500 Hz topic in a process whose
  other callbacks run for milliseconds at a time (a composed graph delivering in-process,
  :mod:`.intra`) would otherwise take one sample per wake-up and fall ever further behind;
* waitables (rclpy's QoS-event handlers) are waited on and executed in the same pass;
* what a callback published to the nodes' in-process bus (:mod:`.intra`) is delivered
  right after it, in the same pass: waking through the bus's timer cost a wait-set round
  trip (~0.1 ms a tick in a composed graph at 500 Hz, between sim_node's publishing and the
  first delivery);
* anything it does not handle itself — a node with service clients, a pending task
  (``create_task``, a coroutine callback) — makes that spin fall back to rclpy's own
  implementation, so behaviour is never silently different.

Callback groups are not consulted: on one thread nothing runs concurrently, which is what a
MutuallyExclusive group guarantees and all a Reentrant one could get. Exceptions from a
callback propagate out of ``spin_once`` as they do from rclpy's executor.

Measured by ``python -m aerial_manipulator.bench.graph`` (both executors in the same run):
docs/performance.md; the reason it exists, in figures: docs/architecture.md.
"""
from __future__ import annotations

import inspect
import time
from contextlib import ExitStack

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.utilities import timeout_sec_to_nsec


#: Messages taken from one ready subscription per wake-up (its queue's depth, 50, at most:
#: the cap only keeps a callback that publishes to its own topic from looping here).
MAX_TAKES = 50
#: The services (rclpy's parameter services: 7 of a graph node's ~15 entities) are in the
#: wait set at least this often, s: the longest a request waits beyond its arrival. A wait
#: without them that runs this long costs one wake-up more, so it is longer than a 100 Hz
#: stream's period (their turn then falls on a wake-up for a sample); a sparser stream pays
#: at most one such wake-up per period of this.
SERVICE_POLL_S = 0.02
SERVICE_POLL_NS = int(SERVICE_POLL_S * 1e9)


class _Unsupported(Exception):
    """Something only rclpy's own implementation handles (the spin falls back to it)."""


class _Plan:
    """The cached wait set and, per node, the entities with their handle pointers."""

    def __init__(self, executor: 'LeanExecutor', nodes: list) -> None:
        self.key = LeanExecutor._key(nodes)
        self.stack = ExitStack()
        # per node: (timers, subs, guards, services) as lists of (pointer, entity), waitables
        self.per_node = []
        n_sub = n_tmr = n_srv = n_gc = n_ev = 0
        try:
            for node in nodes:
                groups = []
                for ents in (node.timers, node.subscriptions, node.guards, node.services):
                    entered = []
                    for e in ents:
                        self.stack.enter_context(e.handle)
                        entered.append((e.handle.pointer, e))
                    groups.append(entered)
                waitables = list(node.waitables)
                for w in waitables:
                    self.stack.enter_context(w)
                    counts = w.get_num_entities()
                    n_sub += counts.num_subscriptions
                    n_gc += counts.num_guard_conditions
                    n_tmr += counts.num_timers
                    n_srv += counts.num_services
                    n_ev += counts.num_events
                    if counts.num_clients:
                        raise _Unsupported('a waitable with clients')
                groups.append(waitables)
                self.per_node.append(tuple(groups))
                n_tmr += len(groups[0])
                n_sub += len(groups[1])
                n_gc += len(groups[2])
                n_srv += len(groups[3])
            own = [executor._guard, executor._sigint_gc]
            for gc in own:
                self.stack.enter_context(gc.handle)
            ctx_handle = executor._context.handle
            self.stack.enter_context(ctx_handle)
            self.wait_set = _rclpy.WaitSet(n_sub, n_gc + len(own), n_tmr, 0, n_srv, n_ev,
                                           ctx_handle)
        except BaseException:
            self.stack.close()
            raise
        self.own = own
        # the wait set's refill, pre-bound: (add method, handle); the services apart (they are
        # waited on at their own cadence, module doc)
        ws = self.wait_set
        self.adds, self.service_adds = [], []
        for timers, subs, guards, services, _ in self.per_node:
            for add, ents in ((ws.add_timer, timers), (ws.add_subscription, subs),
                              (ws.add_guard_condition, guards)):
                self.adds += [(add, e.handle) for _, e in ents]
            self.service_adds += [(ws.add_service, e.handle) for _, e in services]
        self.adds += [(ws.add_guard_condition, g.handle) for g in own]
        self.waitables = [w for groups in self.per_node for w in groups[4]]
        self.has_timers = any(groups[0] for groups in self.per_node)
        self.has_guards = any(groups[2] for groups in self.per_node)
        # in-process buses of these nodes (runtime/intra.py): drained right after a callback
        self.buses = []
        for node in nodes:
            bus = getattr(node, '_bus', None)
            if bus is not None and all(bus is not b for b in self.buses):
                self.buses.append(bus)

    def fill(self, with_services: bool) -> None:
        ws = self.wait_set
        ws.clear_entities()
        for w in self.waitables:
            w.add_to_wait_set(ws)
        for add, handle in self.adds:
            add(handle)
        if with_services:
            for add, handle in self.service_adds:
                add(handle)

    def close(self) -> None:
        self.stack.close()


class LeanExecutor(SingleThreadedExecutor):
    """SingleThreadedExecutor with a cached wait set and direct dispatch (module doc)."""

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self._plan: _Plan | None = None
        self._changed = True   # entities may have changed since the plan was checked
        self._services_due = 0   # steady ns: the services are in the next wait set from then

    def wake(self) -> None:
        """rclpy's (trigger the guard), noting that the nodes' entities may have changed."""
        self._changed = True
        super().wake()

    def add_node(self, node) -> bool:
        self._changed = True
        return super().add_node(node)

    @staticmethod
    def _key(nodes) -> list:
        return [(n, list(n.timers), list(n.subscriptions), list(n.guards),
                 list(n.services)) for n in nodes]

    @staticmethod
    def _unsupported(nodes) -> bool:
        return any(next(n.clients, None) is not None for n in nodes)

    def _current_plan(self, nodes) -> _Plan:
        plan = self._plan
        if plan is not None and not self._changed:
            return plan
        self._changed = False      # before the comparison: a change during it is seen next
        if plan is None or plan.key != self._key(nodes):
            if plan is not None:
                plan.close()
            self._plan = None
            self._plan = plan = _Plan(self, nodes)
        return plan

    def _drop_plan(self) -> None:
        if self._plan is not None:
            self._plan.close()
            self._plan = None

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False) -> None:
        if self._is_shutdown or wait_condition():
            return
        nodes = self.get_nodes()
        with self._tasks_lock:
            tasks = bool(self._tasks)
        # a client is created through rclpy's node, which wakes the executor (plan unchanged:
        # none since the last spin)
        if tasks or ((self._changed or self._plan is None) and self._unsupported(nodes)):
            self._drop_plan()
            super()._spin_once_impl(timeout_sec, wait_condition)
            return
        try:
            plan = self._current_plan(nodes)
        except _Unsupported:
            super()._spin_once_impl(timeout_sec, wait_condition)
            return
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        deadline = None if timeout_ns < 0 else time.monotonic_ns() + timeout_ns
        wait_ns, with_services = self._wait_budget(plan, timeout_ns)
        plan.fill(with_services)
        plan.wait_set.wait(wait_ns)
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._dispatch(plan, with_services) or with_services:
            return
        now = time.monotonic_ns()
        if now >= self._services_due and (deadline is None or now < deadline):
            # the wait ended at the services' turn with nothing else to do: their pass, for
            # what is left of the caller's timeout
            self._spin_once_impl(None if deadline is None else (deadline - now) * 1e-9,
                                 wait_condition)

    def _wait_budget(self, plan: _Plan, timeout_ns: int) -> tuple[int, bool]:
        """(the wait's timeout, ns, -1 for none; whether the services are in the set): they
        are every :data:`SERVICE_POLL_S` at least, and the wait without them ends then."""
        now = time.monotonic_ns()
        if not plan.service_adds or now >= self._services_due:
            self._services_due = now + SERVICE_POLL_NS
            return timeout_ns, True
        cap = self._services_due - now
        return (cap if timeout_ns < 0 or timeout_ns > cap else timeout_ns), False

    def _dispatch(self, plan: _Plan, with_services: bool) -> bool:
        """Run every ready callback, in rclpy's order per node (module doc); True if any ran."""
        ws = plan.wait_set
        timers_ready = ws.get_ready_entities('timer') if plan.has_timers else ()
        subs_ready = ws.get_ready_entities('subscription')
        guards_ready = ws.get_ready_entities('guard_condition') if plan.has_guards else ()
        services_ready = ws.get_ready_entities('service') if with_services else ()
        ran = False
        for timers, subs, guards, services, waitables in plan.per_node:
            ready = [w for w in waitables if w.is_ready(ws)]   # before the next fill
            for w in ready:
                self._run_waitable(w)
                ran = True
            if timers_ready:
                for ptr, tmr in timers:
                    if ptr in timers_ready and tmr.handle.is_timer_ready():
                        tmr.handle.call_timer()
                        self._run(tmr.callback)
                        ran = True
            if subs_ready:
                for ptr, sub in subs:
                    if ptr in subs_ready:
                        ran = self._take_all(sub) or ran
            for ptr, gc in guards:
                if ptr in guards_ready and gc.callback is not None:
                    self._run(gc.callback)
                    ran = True
            if services_ready:
                for ptr, srv in services:
                    if ptr in services_ready:
                        request, header = srv.handle.service_take_request(srv.srv_type.Request)
                        if header is None:
                            continue
                        response = srv.callback(request, srv.srv_type.Response())
                        srv.send_response(response, header)
                        ran = True
        return ran

    def _take_all(self, sub) -> bool:
        """Take ``sub``'s queue (:data:`MAX_TAKES` at most) into its callback; True if any."""
        message_only = sub._callback_type is sub.CallbackType.MessageOnly
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        for n in range(MAX_TAKES):
            taken = handle.take_message(msg_type, raw)
            if taken is None:
                return n > 0
            if message_only:
                self._run(sub.callback, taken[0])
            else:
                self._run(sub.callback, *taken)
        return True

    def _run(self, callback, *args) -> None:
        result = callback(*args)
        # an async callback: rclpy's machinery runs it
        if result is not None and inspect.iscoroutine(result):
            self.create_task(result)
        plan = self._plan
        if plan is not None:
            for bus in plan.buses:
                bus.after_callback(callback)

    def _run_waitable(self, waitable) -> None:
        """A waitable's ``execute`` is a coroutine; the QoS-event handlers' never awaits,
        so it completes in one step here; one that does await continues as a task."""
        coro = waitable.execute(waitable.take_data())
        try:
            coro.send(None)
        except StopIteration:
            return
        self.create_task(coro)

    def remove_node(self, node) -> None:
        self._drop_plan()
        super().remove_node(node)

    def shutdown(self, timeout_sec=None) -> bool:
        self._drop_plan()
        return super().shutdown(timeout_sec)

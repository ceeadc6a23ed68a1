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
  (compared by identity on each spin: a list comparison, not a rebuild);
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
from contextlib import ExitStack

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.utilities import timeout_sec_to_nsec


#: Messages taken from one ready subscription per wake-up (its queue's depth, 50, at most:
#: the cap only keeps a callback that publishes to its own topic from looping here).
MAX_TAKES = 50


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
        # in-process buses of these nodes (runtime/intra.py): drained right after a callback
        self.buses = []
        for node in nodes:
            bus = getattr(node, '_bus', None)
            if bus is not None and all(bus is not b for b in self.buses):
                self.buses.append(bus)

    def fill(self) -> None:
        ws = self.wait_set
        ws.clear_entities()
        for timers, subs, guards, services, waitables in self.per_node:
            for w in waitables:
                w.add_to_wait_set(ws)
            for _, t in timers:
                ws.add_timer(t.handle)
            for _, s in subs:
                ws.add_subscription(s.handle)
            for _, g in guards:
                ws.add_guard_condition(g.handle)
            for _, v in services:
                ws.add_service(v.handle)
        for g in self.own:
            ws.add_guard_condition(g.handle)

    def close(self) -> None:
        self.stack.close()


class LeanExecutor(SingleThreadedExecutor):
    """SingleThreadedExecutor with a cached wait set and direct dispatch (module doc)."""

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self._plan: _Plan | None = None

    @staticmethod
    def _key(nodes) -> list:
        return [(n, list(n.timers), list(n.subscriptions), list(n.guards),
                 list(n.services)) for n in nodes]

    @staticmethod
    def _unsupported(nodes) -> bool:
        return any(next(n.clients, None) is not None for n in nodes)

    def _current_plan(self, nodes) -> _Plan:
        plan = self._plan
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
        if tasks or self._unsupported(nodes):
            self._drop_plan()
            super()._spin_once_impl(timeout_sec, wait_condition)
            return
        try:
            plan = self._current_plan(nodes)
        except _Unsupported:
            super()._spin_once_impl(timeout_sec, wait_condition)
            return
        plan.fill()
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        plan.wait_set.wait(timeout_ns)
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        ws = plan.wait_set
        timers_ready = set(ws.get_ready_entities('timer'))
        subs_ready = set(ws.get_ready_entities('subscription'))
        guards_ready = set(ws.get_ready_entities('guard_condition'))
        services_ready = set(ws.get_ready_entities('service'))
        for timers, subs, guards, services, waitables in plan.per_node:
            ready = [w for w in waitables if w.is_ready(ws)]   # before the next fill
            for w in ready:
                self._run_waitable(w)
            for ptr, tmr in timers:
                if ptr in timers_ready and tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._run(tmr.callback)
            for ptr, sub in subs:
                if ptr in subs_ready:
                    message_only = sub._callback_type is sub.CallbackType.MessageOnly
                    for _ in range(MAX_TAKES):
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        if message_only:
                            self._run(sub.callback, taken[0])
                        else:
                            self._run(sub.callback, *taken)
            for ptr, gc in guards:
                if ptr in guards_ready and gc.callback is not None:
                    self._run(gc.callback)
            for ptr, srv in services:
                if ptr in services_ready:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is None:
                        continue
                    response = srv.callback(request, srv.srv_type.Response())
                    srv.send_response(response, header)

    def _run(self, callback, *args) -> None:
        result = callback(*args)
        if inspect.iscoroutine(result):   # an async callback: rclpy's machinery runs it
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

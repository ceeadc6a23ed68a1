"""In-process delivery between the nodes of one ``composed`` process (rclcpp's intra-process idea).

Why: in a composed graph every message between two of its nodes still went through DDS —
serialised by the publisher, handed to Fast DDS, woken for in the executor's wait set, taken
by rclpy — though both ends share one Python interpreter. ``bench_graph --profile`` counted
14.3 messages taken per 2 ms control tick, each a wait-set wake-up and a take; most of a
composed tick was that, not the nodes' work.

With an :class:`IntraProcessBus` connected (``composed``, on by default; ``--intra-process
off`` for plain DDS) a subscription whose topic is published by a node of the same process
is served by the bus instead of DDS:

* the publisher (:class:`GraphPublisher`) appends what it publishes to the bus's queue for
  each local subscription, and hands it to DDS only when a subscription outside the process
  is matched (``get_subscription_count`` counts DDS readers, and the local ones no longer
  have one; a transient-local publisher always does, for its late joiners) — recorders,
  test rigs and other processes see the topic as before;
* the queue is drained on the process' one executor by a steady timer armed per use (as
  sim_node's "step again" kick: it works with every executor, and rclpy's EventsExecutor has
  no guard conditions), so the callbacks run on the executor thread one after another,
  depth first (what a callback publishes is delivered next: :meth:`IntraProcessBus.drain`);
  a drain stops after :data:`DRAIN_S` so timers, services and DDS traffic still get their
  turn, and re-arms itself if work is left;
* a local subscription receives exactly what was published: the same bytes for a ``raw``
  subscription of a CDR publisher, the same :class:`~.cdr.Encoded` for a graph node's raw
  subscription of a node that publishes one (its codec decodes it without the bytes, which
  are made only for DDS or a raw subscriber that wants bytes), the same message object for
  a message (callbacks must not modify a message they are handed, as with rclcpp's shared
  intra-process messages); a raw subscription of a message publisher, or the other way
  round, gets it (de)serialised.

A topic is served in-process only where DDS would have matched: same type, and the
subscription asks for no more reliability or durability than every local publisher offers.
What a local subscription no longer hears is a publisher of the same topic *outside* the
process (it has no DDS reader): such a publisher is counted on the node's ``/diagnostics``
(``intra_process.unheard``) and warned about once — with two publishers of one topic the
graph is miswired anyway. Publisher counts (``count_publishers``, ``sim_node``'s lockstep
gate) still see the local publishers, which keep their DDS writers.

Over 400 lines: the bus, its publisher and its input are one delivery contract (order, depth,
QoS, who hears what) and change together.
"""
from __future__ import annotations

import threading
import time
from collections import defaultdict, deque
from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from aerial_manipulator.runtime.cdr import Encoded

#: Longest a drain runs before the executor waits again (timers, services, DDS), s. Well
#: under the nodes' 20 ms matching timeouts; composed lockstep hover (fly_in_process, lean,
#: 4 sim-s, two runs each): 1.93 / 2.07 x real time at 2 ms, 2.14 / 2.21 at 5 ms, 2.20 / 2.17
#: at 20 ms.
DRAIN_S = 0.005


class GraphPublisher(Publisher):
    """rclpy's publisher, which also delivers to the subscriptions of its own process."""

    _bus: 'IntraProcessBus | None' = None
    _local: tuple = ()

    _volatile: bool | None = None

    def publish(self, msg) -> None:
        """Deliver ``msg`` (a message, CDR bytes or a :class:`~.cdr.Encoded`) to the local
        subscriptions, and to DDS if a subscription outside the process is matched. With
        none, a volatile publisher skips DDS (nobody there to hear it, nor later: no history
        is kept for late joiners), which rclpy would still serialise and hand to Fast DDS
        (~10 µs); any other durability (transient-local, the system default) publishes."""
        encoded = msg.__class__ is Encoded
        if not (encoded or isinstance(msg, (self.msg_type, bytes))):   # as rclpy refuses it
            raise TypeError(f'Expected {self.msg_type}, got {type(msg)}')
        local = self._local
        if local:
            self._bus.post(local, msg)
        if self._volatile is None:
            self._volatile = self.qos_profile.durability == DurabilityPolicy.VOLATILE
        if self._volatile and self._dds_readers() == 0:
            return
        Publisher.publish(self, bytes(msg) if encoded else msg)

    _count_drain = -1
    _count = 0

    def _dds_readers(self) -> int:
        """``get_subscription_count``, asked once per drain of the bus (~1 µs a call, and a
        composed tick publishes ~14 times): a reader matched during a drain (≤ ``DRAIN_S``)
        is published to from the next one. sim_node's start hold, which waits for its
        readers to match, releases in a timer callback, outside any drain."""
        bus = self._bus
        if bus is None or not bus._draining:
            return Publisher.get_subscription_count(self)
        if self._count_drain != bus.drains:
            self._count = Publisher.get_subscription_count(self)
            self._count_drain = bus.drains
        return self._count

    def has_subscribers(self) -> bool:
        """Anyone to publish to, in the process or outside (a node skips building a message
        nobody reads: a Python message costs tens of µs to build and serialise)."""
        return bool(self._local) or self._dds_readers() > 0

    def intra_process_subscription_count(self) -> int:
        """Subscriptions of this process served without DDS (not in ``get_subscription_count``)."""
        return len(self._local)


class Input:
    """One subscription of a graph node: over DDS, or served in-process.

    What the node keeps of a subscription: the resolved topic, the type, the QoS, whether the
    callback wants CDR bytes, the (guarded) callback, and the publisher count the lockstep
    gate asks for.
    """

    def __init__(self, node, msg_type, topic_name: str, callback: Callable, qos_profile,
                 raw: bool, subscription) -> None:
        self.node = node
        self.msg_type = msg_type
        self.topic_name = topic_name
        self.callback = callback
        self.qos_profile = qos_profile
        self.raw = raw
        # the callback decodes with .cdr's codecs, which take an Encoded as it is (a graph
        # node's subscribe sets it); any other raw callback is handed bytes
        self.takes_encoded = False
        self.subscription = subscription   # None once served in-process
        self.created_with = subscription   # what the node's caller holds
        self.local_publishers: tuple[GraphPublisher, ...] = ()
        # KEEP_LAST in-process: posts numbered; those more than ``depth`` behind are dropped
        self.depth = max(int(qos_profile.depth), 1)
        self.posted = 0
        self.skip_to = 0
        self.dropped = 0

    @property
    def in_process(self) -> bool:
        return self.subscription is None

    def get_publisher_count(self) -> int:
        """Publishers this input hears: DDS-matched ones, or the local ones."""
        if self.subscription is None:
            return len(self.local_publishers)
        return self.subscription.get_publisher_count()

    def take_received(self, limit: int = 50) -> int:
        """Run the callback now on what DDS has already received for this input (at most
        ``limit`` messages), as the executor would on its next pass; returns how many. For a
        node that must act on what has arrived before it does something else in a callback
        of its own (sim_node applies the answers that came before it steps). An input served
        in-process has nothing waiting: the bus delivers right after the publishing callback;
        nor has one whose subscription was destroyed (0, as rclpy's executor skips it).
        """
        sub = self.subscription
        if sub is None:
            return 0
        message_only = sub._callback_type is sub.CallbackType.MessageOnly
        handle = sub.handle
        try:
            handle.__enter__()
        except _rclpy.InvalidHandle:   # destroyed (the node's, or with it)
            return 0
        n = 0
        try:
            while n < limit:
                taken = handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                n += 1
                if message_only:
                    sub.callback(taken[0])
                else:
                    sub.callback(*taken)
        finally:
            handle.__exit__(None, None, None)
        return n

    def deliver(self, msg) -> None:
        """Run the callback with ``msg`` in the form it asked for (CDR when ``raw``: the
        bytes, or the :class:`~.cdr.Encoded` as published, which the codecs decode without
        the bytes)."""
        if msg.__class__ is Encoded:
            if self.raw and self.takes_encoded:
                self.callback(msg)
            else:
                data = bytes(msg)
                self.callback(data if self.raw else deserialize_message(data, self.msg_type))
        elif isinstance(msg, bytes):
            self.callback(msg if self.raw else deserialize_message(msg, self.msg_type))
        else:
            self.callback(serialize_message(msg) if self.raw else msg)


def _matches(pub: Publisher, inp: Input) -> bool:
    """Would DDS match ``pub`` to ``inp``? Same type; no more reliability or durability asked
    than offered (the two policies the graph's profiles differ in)."""
    if pub.msg_type is not inp.msg_type:
        return False
    p, s = pub.qos_profile, inp.qos_profile
    if (s.reliability == ReliabilityPolicy.RELIABLE
            and p.reliability != ReliabilityPolicy.RELIABLE):
        return False
    if (s.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and p.durability != DurabilityPolicy.TRANSIENT_LOCAL):
        return False
    return True


class IntraProcessBus:
    """The in-process delivery of one process' nodes (module doc).

    Nodes built with ``intra_process=bus`` register each publisher and input as they make
    them; a topic is re-examined whenever one is added or removed, so the order in which the
    nodes are built does not matter and what a node publishes from its constructor (sim_node's
    first tick) is already delivered in-process.

    Each input keeps its QoS depth as DDS would (KEEP_LAST): a message more than ``depth``
    posts behind the newest is dropped when its turn comes, counted on the node's
    ``/diagnostics`` (``event.intra_process_dropped.<topic>``). A publish from a thread other
    than the one draining is queued at the back and wakes the executor through a guard
    condition (the drain's own timer is for the executor thread).
    """

    def __init__(self) -> None:
        self._queue: deque = deque()
        self._nested: list = []     # what the callback being delivered has published
        self._wake = self._guard = self._wake_node = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._draining = False
        self._posted = False        # posted outside a drain since the last one began
        self._drain_thread: int | None = None
        self._closing = False
        self.delivered = 0
        self.drains = 0
        self._pubs: dict[str, list[GraphPublisher]] = defaultdict(list)
        self._inputs: dict[str, list[Input]] = defaultdict(list)

    # ---------------------------------------------------------------- wiring
    def add_publisher(self, pub: GraphPublisher) -> None:
        pub._bus = self
        self._pubs[pub.topic_name].append(pub)
        self._rewire(pub.topic_name)

    def add_input(self, inp: Input) -> None:
        self._inputs[inp.topic_name].append(inp)
        if self._wake_node is None:   # the first node with an input drains the queue
            self._wake_node = inp.node
        self._rewire(inp.topic_name)

    def remove_input(self, inp: Input) -> None:
        """Forget one input (its node destroys the subscription); its queued messages go."""
        inputs = self._inputs.get(inp.topic_name, [])
        if inp in inputs:
            inputs.remove(inp)
            self._purge(lambda i: i is inp)
            self._rewire(inp.topic_name)

    def remove_node(self, node) -> None:
        """Forget ``node``'s publishers and inputs (it is being destroyed): what is queued for
        it is dropped, and its publishers deliver nothing more."""
        mine = list(node.publishers)
        for pub in mine:
            if isinstance(pub, GraphPublisher):
                pub._local, pub._bus = (), None
        for topic in set(self._pubs) | set(self._inputs):
            self._pubs[topic] = [p for p in self._pubs[topic] if p not in mine]
            self._inputs[topic] = [i for i in self._inputs[topic] if i.node is not node]
            self._rewire(topic)
        self._purge(lambda i: i.node is node)
        if self._wake_node is node:
            self._wake = self._guard = self._wake_node = None
            rest = [i for ins in self._inputs.values() for i in ins]
            if rest:
                self._wake_node = rest[0].node
                if self._queue:
                    self._arm()

    def close(self) -> None:
        """The process is shutting down: nodes about to be destroyed get no DDS readers back."""
        self._closing = True

    def _purge(self, gone) -> None:
        for seq in (self._queue, self._nested):
            kept = [e for e in seq if e[0] is None or not gone(e[0])]
            if len(kept) != len(seq):
                seq.clear()
                seq.extend(kept)

    def _rewire(self, topic: str) -> None:
        pubs = self._pubs.get(topic, [])
        served = []
        for inp in self._inputs.get(topic, []):
            local = bool(pubs) and all(_matches(p, inp) for p in pubs)
            if local and not inp.in_process:
                Node.destroy_subscription(inp.node, inp.subscription)
                inp.subscription = None
            elif (not local and inp.in_process and not self._closing
                  and inp.node.context.ok()):
                inp.subscription = inp.node.dds_subscription(
                    inp.msg_type, inp.topic_name, inp.callback, inp.qos_profile, raw=inp.raw)
            inp.local_publishers = tuple(pubs) if local else ()
            if local:
                served.append(inp)
        for pub in pubs:
            pub._local = tuple(served)

    def topics(self) -> dict[str, int]:
        """Topic → number of inputs served in-process."""
        out = {}
        for topic, inputs in self._inputs.items():
            n = sum(1 for i in inputs if i.in_process)
            if n:
                out[topic] = n
        return out

    # ---------------------------------------------------------------- delivery
    def post(self, inputs: tuple, msg) -> None:
        """Queue ``msg`` for each of ``inputs`` (a publisher's local subscriptions): at the
        back, or, published by a callback the drain is running, ahead of what was queued
        before it (see :meth:`drain`)."""
        entries = []
        for inp in inputs:
            inp.posted += 1
            if inp.posted - inp.skip_to > inp.depth:
                inp.skip_to = inp.posted - inp.depth
            entries.append((inp, msg, inp.posted))
        if self._draining and threading.get_ident() == self._drain_thread:
            self._nested.extend(entries)
            return
        q = self._queue
        idle = not q
        q.extend(entries)
        self._posted = True
        if self._drain_thread is not None and threading.get_ident() != self._drain_thread:
            self._wake_from_another_thread()
        elif idle and not self._draining:
            self._arm()

    def _arm(self) -> None:
        """Have the executor drain the queue as soon as it is free (not once shut down: what
        is left then goes with the process)."""
        if self._closing or self._shut_down():
            return
        if self._wake is None:   # made on first use: the node may still be under construction
            self._wake = self._wake_node.create_timer(1e-6, self.drain, clock=self._steady,
                                                      autostart=False)
        self._wake.reset()

    def _wake_from_another_thread(self) -> None:
        if self._wake_node is None:
            return
        if self._guard is None:
            self._guard = self._wake_node.create_guard_condition(self.drain)
        self._guard.trigger()

    def _shut_down(self) -> bool:
        node = self._wake_node
        return node is not None and not node.context.ok()

    @property
    def pending(self) -> int:
        return len(self._queue)

    @property
    def draining(self) -> bool:
        """A drain is running on this thread (a callback is being delivered)."""
        return self._draining and threading.get_ident() == self._drain_thread

    def call_soon(self, fn: Callable[[], None]) -> None:
        """From a callback the drain is running: call ``fn`` once everything queued before
        has been delivered (in this drain), not ahead of it as what the callback publishes
        would be. sim_node steps the next lockstep tick this way: stepped inside the
        answer's callback, the next tick would go ahead of what is left of this one, every
        tick, and the Vicon poses published after the imu would never be delivered."""
        self._queue.append((None, fn, 0))

    def after_callback(self, callback) -> None:
        """The executor ran ``callback``: if it published to the bus, drain now (the queue
        in order, so what an earlier drain left when it stopped at :data:`DRAIN_S` goes
        first; at most one drain per callback that posted). A callback that posted nothing
        does not drain: leftovers then wait for the timer, at the executor's next wait —
        draining after every callback starved DDS (a recorder in the process saw one sample
        per 5 ms drain and fell behind)."""
        if self._posted and not self._draining:
            self.drain()

    def drain(self) -> None:
        """Deliver what is queued, in order, for at most :data:`DRAIN_S`.

        Depth first: what a callback publishes is delivered next, before the rest of the
        queue (in the order it was published), as a chain of calls would run. In a lockstep
        tick the answer chain ``imu`` → ``angular_acceleration`` → ``control/feedforward``
        then completes without waiting behind the other nodes' inputs of the same tick. The
        order is still fixed by what was published, so a run repeats itself."""
        q, nested = self._queue, self._nested
        if self._wake is not None:
            self._wake.cancel()
        self._draining = True
        self.drains += 1
        self._posted = False
        self._drain_thread = threading.get_ident()
        deadline = time.perf_counter() + DRAIN_S
        n = 0
        try:
            while q:
                inp, msg, seq = q.popleft()
                try:
                    if inp is None:          # call_soon
                        msg()
                        continue
                    if seq <= inp.skip_to:   # overwritten, as in a KEEP_LAST queue of its depth
                        inp.dropped += 1
                        diag = getattr(inp.node, 'diag', None)
                        if diag is not None:
                            diag.event(f'intra_process_dropped.{inp.topic_name}')
                        continue
                    inp.deliver(msg)
                finally:   # what the callback published goes next, ahead of the queue
                    if nested:
                        q.extendleft(reversed(nested))
                        nested.clear()
                n += 1
                if not n % 8 and (time.perf_counter() > deadline
                                  or (not n % 64 and self._shut_down())):
                    break   # the executor's turn (or shut down under the drain: SIGINT)
        finally:
            self.delivered += n
            self._draining = False
            if q and self._wake_node is not None:
                self._arm()

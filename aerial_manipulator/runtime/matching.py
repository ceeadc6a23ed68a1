"""Stamp matching: process a primary sample once the samples it needs have arrived.

Determinism across processes (``sim_node`` in lockstep) needs every node to compute its
output for sample t from the *same* inputs on every run, whatever order DDS delivers the
topics in. A :class:`StampMatcher` therefore holds each primary sample (``imu``) until every
auxiliary topic has delivered what the sample needs:

* ``Need.SAME`` — the auxiliary sample stamped exactly t (the answer to, or the companion
  of, the same tick: ``angular_acceleration`` for ``feedforward_node``, the integrator
  topics for ``l1_node``);
* ``Need.BEFORE`` — the latest auxiliary sample stamped before t, which is final once one
  stamped at or after the previous primary stamp has arrived (``control/moment`` and
  ``control/feedforward`` for ``accel_estimator_node``: the moment that acted over the
  interval ending at t);
* ``Need.UP_TO`` — the latest auxiliary sample stamped at or before t, final once one
  stamped at or after t has arrived (``arm/command`` for ``feedforward_node`` in lockstep:
  the command the ground station has issued by the sample's time, as a real ground station
  holds its own latest command when a log block arrives).

A topic may name a *substitute* (``substitutes``): while the substitute has publishers the
topic is not waited for (``accel_estimator_node`` reads ``control/feedforward`` only when
the vehicle does not publish ``control/feedforward_applied``; waiting for both would chain
the estimate of tick k to the graph's own answer to tick k−1).

A topic may be an *answer of the graph* (``answers``): a node's output to an earlier primary
sample (``control/feedforward`` for ``accel_estimator_node``, whose answer to tick k−1 waits
for this node's own answer to k−1). Under simulated time it is waited for like any other
(lockstep stays deterministic); under a live clock it is matched from what has arrived and
never waited for: waiting would make every tick wait out one round trip through two other
processes, which at 500 Hz is about a period, so one slow trip delays every tick after it
(the matcher then falls behind and its timeouts become the latency). The firmware itself
applies whichever answer it last received, so the latest one in is also the one in force.

A topic whose sample was refused (:meth:`StampMatcher.refuse`: a wrong frame, a value out of
range) counts as delivered up to that stamp: the sample it would have completed is released
at once, with that topic missing (the node's fallback), instead of waiting out the timeout
for a sample that came and was dropped.

Overload sheds, never queues. A node that falls behind (a burst after it was descheduled,
a slow callback) answers the newest complete sample and drops the stale ones, each counted
on ``/diagnostics``:

* ``shed`` — a pending sample whose successor is complete too: its answer would be
  superseded before it left (the stateful estimators take the longer interval next time);
* ``stale`` — a sample older than :data:`MAX_INPUT_AGE_S` by the node clock when its turn
  comes: the firmware holds an augmentation for at most that long, so an answer to it would
  be applied as current when it is not (the oldest input answered is reported as
  ``value.answered_age_max_ms``). Only stamps on the node's clock are aged: one more
  than :data:`CLOCK_WINDOW_S` in the past (a bag replayed without ``--clock``, a test's
  synthetic stream) is not from a live source on that clock and is never called stale;
* ``match_overflow`` — more than :data:`MAX_PENDING` samples waiting: the oldest is dropped
  (not computed with its inputs missing).

Under simulated time (``use_sim_time`` with a ``/clock``) nothing is shed or called stale:
there the clock waits for the graph (lockstep), and while a simulator runs ahead of a graph
still discovering it, answering every sample in order is what makes two runs one; only a
live clock can leave a node behind.

It stops waiting for a topic without publishers, and after ``timeout_s`` of wall-clock
(steady) time (checked on every arrival and by a timer every ``timeout_s / 2`` while samples
flow: a stream that stops leaves its last sample waiting 1.5 × ``timeout_s`` at most), so
that a dead node delays the graph but cannot stall it; a sample resolved
without its auxiliary is passed on with that topic missing and counted. Samples leave in
stamp order. "Without publishers": ``count_publishers`` is 0 *and* the topic delivered
nothing in the last :data:`PUBLISHER_CACHE_S`. The graph cache learns of a publisher from a
discovery message of its own, which can come after the publisher's first samples: on a
loaded host a matcher that trusted a 0 there (and cached it) released a lockstep run's
early ticks without their inputs, and the run stopped repeating itself from its second
tick. A positive count is cached for :data:`PUBLISHER_CACHE_S` (3.9 µs a query); a 0 is
asked again each time under simulated time, and cached like a positive one on a live clock,
where nothing is replayed and a topic that delivers is waited for whatever the cache says:
a vehicle without ``control/feedforward_applied`` otherwise cost ``accel_estimator_node``
a graph query on every tick (7–15 µs of CPU each on this host).
"""
from __future__ import annotations

import enum
from bisect import bisect_left, bisect_right
from collections import deque
from typing import Any, Callable

from aerial_manipulator.errors import AerialManipulatorError
from aerial_manipulator.estimation.angular_acceleration import HELD_APPLIED_S

PUBLISHER_CACHE_S = 0.2
PUBLISHER_CACHE_NS = int(PUBLISHER_CACHE_S * 1e9)
MAX_PENDING = 32
#: Oldest input a node answers, s, by its clock: the firmware's augmentation timeout
#: (``firmware.augmentation_timeout_s`` in config/sim.yaml), the longest an answer is applied.
MAX_INPUT_AGE_S = HELD_APPLIED_S
#: A stamp further in the past than this, s, is not on the node's clock (module doc, stale).
CLOCK_WINDOW_S = 10.0
CLOCK_WINDOW_NS = int(CLOCK_WINDOW_S * 1e9)


class Need(enum.Enum):
    SAME = 'same'
    BEFORE = 'before'
    UP_TO = 'up_to'


class StampBuffer:
    """The last ``maxlen`` samples of one topic, in stamp order (integer ns)."""

    def __init__(self, maxlen: int = 64) -> None:
        self._stamps: deque[int] = deque(maxlen=maxlen)
        self._values: deque[Any] = deque(maxlen=maxlen)

    def add(self, stamp_ns: int, value) -> None:
        """Append (stamps arrive increasing: the StampGuard rejected the others)."""
        self._stamps.append(stamp_ns)
        self._values.append(value)

    @property
    def latest_stamp(self) -> int | None:
        return self._stamps[-1] if self._stamps else None

    def exact(self, stamp_ns: int):
        """The value stamped exactly ``stamp_ns``, or None."""
        if self._stamps and self._stamps[-1] == stamp_ns:   # the usual case: the latest
            return self._values[-1]
        s = list(self._stamps)
        i = bisect_left(s, stamp_ns)
        return self._values[i] if i < len(s) and s[i] == stamp_ns else None

    def last_before(self, stamp_ns: int, *, inclusive: bool = False):
        """``(stamp, value)`` of the latest sample stamped before (or at) ``stamp_ns``."""
        if self._stamps:                                   # the usual case: the latest
            last = self._stamps[-1]
            if last < stamp_ns or (inclusive and last == stamp_ns):
                return last, self._values[-1]
        s = list(self._stamps)
        i = (bisect_right if inclusive else bisect_left)(s, stamp_ns)
        return (s[i - 1], self._values[i - 1]) if i > 0 else None


class StampMatcher:
    """Holds primary samples until their auxiliaries are in (see module doc).

    Parameters
    ----------
    node : GraphNode
    needs : dict
        Auxiliary topic → :class:`Need`.
    on_ready : callable
        ``on_ready(stamp_ns, primary_value, matched: dict, missing: list[str])``; ``matched``
        maps each topic to the matched ``(stamp, value)`` (or None when missing).
    timeout_s : float
        Longest wall-clock wait for one sample's auxiliaries, s (0: never wait).
    primary_topic : str
        Where a domain error raised by ``on_ready`` is counted as a rejection.
    substitutes : dict, optional
        Auxiliary topic → the topic that replaces it: not waited for while that one has
        publishers (still buffered and matched).
    answers : iterable of str, optional
        Auxiliary topics that are the graph's own answers to earlier primaries: waited for
        only under simulated time (module doc).
    """

    def __init__(self, node, needs: dict[str, Need], on_ready: Callable, *,
                 timeout_s: float, primary_topic: str = 'imu',
                 substitutes: dict[str, str] | None = None, answers=()) -> None:
        self.node = node
        self.substitutes = dict(substitutes or {})
        self.answers = frozenset(answers)
        if not self.answers <= set(needs):
            raise ValueError(f'answers {sorted(self.answers - set(needs))}: not auxiliary topics')
        for t, sub in self.substitutes.items():
            if t not in needs or sub not in needs:
                raise ValueError(f'substitute {t} -> {sub}: both must be auxiliary topics')
        self.primary_topic = primary_topic
        self.needs = dict(needs)
        self.buffers = {t: StampBuffer() for t in needs}
        self.on_ready = on_ready
        self.timeout_ns = int(timeout_s * 1e9)
        self._pending: deque[tuple[int, Any, int]] = deque()   # (stamp, value, arrival)
        self._prev_stamp: int | None = None
        self._pub_cache: dict[str, tuple[int, int]] = {}     # topic: (when, count > 0)
        self._delivered: dict[str, int] = {}                  # topic: steady ns of its last
        self._timer = node.steady_timer(max(timeout_s / 2.0, 1e-3), self._poll, autostart=False)
        self._armed = False   # the timer's state, kept here (rclpy's is_canceled: ~1 µs a call)
        self._primary_since_poll = False   # a primary sample came since the timer's last tick
        self._unread: set[str] = set()   # topics the node does not subscribe to now
        self._awaited_plan: dict[bool, list[tuple]] = {}   # live → _awaited's list
        self._refused: dict[str, int] = {}   # topic: stamp of its latest refused sample
        self.max_age_ns = int(MAX_INPUT_AGE_S * 1e9)
        self.answered_age_max_ns = 0   # the oldest input answered (value.answered_age_max_ms)
        if hasattr(node, 'matchers'):
            node.matchers.append(self)   # GraphNode routes refusals here (refuse)

    def set_read(self, topic: str, read: bool) -> None:
        """Whether the node reads ``topic`` now: one it does not subscribe to is not waited
        for, whatever its publishers (still matched from what is buffered)."""
        if read:
            self._unread.discard(topic)
        else:
            self._unread.add(topic)
        self._awaited_plan.clear()
        self._drain()

    def last_delivered_ns(self, topic: str) -> int | None:
        """Steady time (ns) ``topic`` last delivered a sample, or None."""
        return self._delivered.get(topic)

    def set_timeout(self, timeout_s: float) -> None:
        self.timeout_ns = int(timeout_s * 1e9)
        self._timer.timer_period_ns = int(max(timeout_s / 2.0, 1e-3) * 1e9)

    def add_aux(self, topic: str, stamp_ns: int, value) -> None:
        self.buffers[topic].add(stamp_ns, value)
        self._delivered[topic] = self.node.steady_ns()
        self._drain()

    def refuse(self, topic: str, stamp_ns: int) -> None:
        """``topic``'s sample stamped ``stamp_ns`` came and was refused: nothing waits for it
        (module doc); the primary's own refusal needs nothing (no sample is pending for it)."""
        if topic in self.needs:
            self._refused[topic] = max(stamp_ns, self._refused.get(topic, stamp_ns))
            self._delivered[topic] = self.node.steady_ns()
            self._drain()

    def add_primary(self, stamp_ns: int, value) -> None:
        self._pending.append((stamp_ns, value, self.node.steady_ns()))
        self._primary_since_poll = True
        while len(self._pending) > MAX_PENDING:
            stamp, _, _ = self._pending.popleft()
            self._prev_stamp = stamp
            self.node.diag.event('match_overflow')
        self._drain()

    def _publishers(self, topic: str, live: bool, now: int) -> int:
        """Publishers of ``topic`` as far as waiting goes (module doc): ≥ 1 while it delivers;
        ``now``: the steady clock, ns."""
        cached = self._pub_cache.get(topic)
        if cached is not None and now - cached[0] <= PUBLISHER_CACHE_NS:
            count = cached[1]
        else:
            count = self.node.count_publishers(topic)
            if count > 0 or live:   # a 0 only on a live clock (module doc)
                self._pub_cache[topic] = (now, count)
        if count > 0:
            return count
        delivered = self._delivered.get(topic)
        return 1 if delivered is not None and now - delivered <= PUBLISHER_CACHE_NS else 0

    def _awaited(self, live: bool) -> list[tuple]:
        """The topics a sample may wait for with this clock, as (topic, buffer, need is
        BEFORE, substitute or None): neither unread nor (live) an answer. Rebuilt when what
        the node reads changes (:meth:`set_read`)."""
        plan = self._awaited_plan.get(live)
        if plan is None:
            plan = [(t, self.buffers[t], need is Need.BEFORE, self.substitutes.get(t))
                    for t, need in self.needs.items()
                    if t not in self._unread and not (live and t in self.answers)]
            self._awaited_plan[live] = plan
        return plan

    def _waiting_for(self, stamp_ns: int, entry: tuple, prev_stamp: int | None, live: bool,
                     now: int) -> bool:
        """True while topic ``entry`` (of :meth:`_awaited`) may still deliver what sample
        ``stamp_ns`` (whose predecessor is ``prev_stamp``) needs; ``live``: the node clock is
        not simulated; ``now``: the steady clock, ns."""
        topic, buf, before, sub = entry
        if sub is not None and self._publishers(sub, live, now) > 0:
            return False
        stamps = buf._stamps
        latest = stamps[-1] if stamps else None
        refused = self._refused.get(topic)
        if refused is not None and (latest is None or refused > latest):
            latest = refused
        if not before:   # SAME, UP_TO: one stamped at or after t
            done = latest is not None and latest >= stamp_ns
        else:
            done = prev_stamp is None or (latest is not None and latest >= prev_stamp)
        return not done and self._publishers(topic, live, now) > 0

    def _complete(self, i: int, awaited: list, live: bool, now: int) -> bool:
        """Pending sample i needs nothing more."""
        stamp = self._pending[i][0]
        prev = self._pending[i - 1][0] if i > 0 else self._prev_stamp
        for entry in awaited:   # stops at the first topic waited for
            if self._waiting_for(stamp, entry, prev, live, now):
                return False
        return True

    def _drain(self) -> None:
        live = not self.node.clock_simulated()
        awaited = self._awaited(live)
        now = self.node.steady_ns()
        while self._pending:
            stamp, _, arrived = self._pending[0]
            prev = self._prev_stamp
            waiting = ()
            if not self._complete(0, awaited, live, now):
                if now - arrived < self.timeout_ns:
                    break
                waiting = [e[0] for e in awaited
                           if self._waiting_for(stamp, e, prev, live, now)]
            if live and len(self._pending) > 1 and self._complete(1, awaited, live, now):
                self._drop('shed')          # superseded: its successor is complete too
                continue
            for t in waiting:
                self.node.diag.event(f'timeout.{t}')
            age = self.node.now_ns() - stamp
            if live and age < CLOCK_WINDOW_NS:
                if age > self.max_age_ns:
                    self._drop('stale')
                    continue
                if age > self.answered_age_max_ns:
                    self.answered_age_max_ns = age
                    self.node.diag.values['answered_age_max_ms'] = f'{age * 1e-6:.3f}'
            self._release()
            now = self.node.steady_ns()   # the release ran a node's whole answer
        if self._pending and not self._armed:
            self._timer.reset()
            self._armed = True

    def _drop(self, why: str) -> None:
        """Drop the oldest pending sample unanswered, counted as ``why`` (module doc)."""
        stamp, _, _ = self._pending.popleft()
        self._prev_stamp = stamp
        self.node.diag.event(why)

    def _release(self) -> None:
        stamp, value, _ = self._pending.popleft()
        matched, missing = {}, []
        for t, need in self.needs.items():
            buf = self.buffers[t]
            hit = None
            if need is Need.SAME:
                v = buf.exact(stamp)
                hit = (stamp, v) if v is not None else None
            else:
                hit = buf.last_before(stamp, inclusive=need is Need.UP_TO)
            matched[t] = hit
            if hit is None:
                missing.append(t)
        self._prev_stamp = stamp
        try:
            self.on_ready(stamp, value, matched, missing)
        except AerialManipulatorError as exc:   # e.g. an input the core refuses
            self.node.rejected(self.primary_topic, 'invalid', str(exc))

    def _poll(self) -> None:
        """The timer's tick: drain (the timeouts); stop the timer once a whole period went
        by with nothing pending and no primary sample in.

        Why not arm and stop it around each sample: rcl's ``rcl_timer_reset`` triggers the
        timer's guard condition, which ends the executor's next wait at once. Armed on every
        primary sample, the timer cost one wake-up with nothing to do per tick (500 a second
        behind a 500 Hz vehicle); kept running while samples flow, it costs one wake-up per
        period of it (``timeout_s / 2``) and none when the stream stops."""
        self._drain()
        if not self._pending and not self._primary_since_poll and self._armed:
            self._timer.cancel()
            self._armed = False
        self._primary_since_poll = False

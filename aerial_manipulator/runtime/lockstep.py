"""Lockstep bookkeeping of ``sim_node``: has every present publisher answered this tick?

The protocol (``real_time_factor`` 0): at control tick k, stamped t_k (integer ns of sim time),
``sim_node`` publishes the tick's samples (``/clock``, ``imu``, ``control/*``), then spins its
executor until, on every *answer topic* (``control/feedforward``, ``control/l1``), as many
messages stamped t_k have arrived as that topic has matched publishers — each node stamps its
output with the stamp of the sample that caused it, so "stamp t_k" means "the answer to tick
k". Only then does it step the physics to t_{k+1}. A topic with no publisher is not waited for
(that node is absent from the graph); a wait longer than the timeout gives up on the tick,
counts it, and goes on, so a crashed node slows the run instead of hanging it.

Because nothing advances until the answers are in, the sequence of inputs the simulator sees
is the same on every run however the processes are scheduled; the run is deterministic.

This module is the ROS-free part (stamps, counts); the node asks rclpy for the publisher counts
and feeds arrivals in.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field


@dataclass
class GateStats:
    """Counters over a run: ticks gated, ticks given up on, late answers, answers per topic."""

    ticks: int = 0
    timeouts: int = 0
    late: int = 0
    answers: dict[str, int] = field(default_factory=lambda: defaultdict(int))


class LockstepGate:
    """Tracks, per answer topic, how many answers to the open tick have arrived.

    Parameters
    ----------
    topics : iterable of str
        The answer topics (as the node resolves them; only used as keys).
    """

    def __init__(self, topics: Iterable[str]) -> None:
        self.topics = tuple(topics)
        self._arrived: dict[str, dict[int, int]] = {t: defaultdict(int) for t in self.topics}
        self._stamp_ns: int | None = None
        self._needed: dict[str, int] = {}
        self.stats = GateStats()

    def open(self, stamp_ns: int, publishers: Mapping[str, int]) -> None:
        """Start waiting for answers stamped ``stamp_ns``; ``publishers`` = count per topic."""
        self._stamp_ns = int(stamp_ns)
        self._needed = {t: int(publishers.get(t, 0)) for t in self.topics}
        self.stats.ticks += 1
        for arrived in self._arrived.values():
            for s in [s for s in arrived if s < self._stamp_ns]:
                del arrived[s]

    def note(self, topic: str, stamp_ns: int) -> None:
        """An answer on ``topic`` stamped ``stamp_ns`` arrived."""
        stamp_ns = int(stamp_ns)
        self.stats.answers[topic] += 1
        if self._stamp_ns is not None and stamp_ns < self._stamp_ns:
            self.stats.late += 1
            return
        self._arrived[topic][stamp_ns] += 1

    def arrived(self, topic: str, stamp_ns: int) -> int:
        """How many answers stamped ``stamp_ns`` arrived on ``topic`` (kept for the open tick
        and later ones)."""
        return self._arrived[topic].get(int(stamp_ns), 0)

    def missing(self) -> dict[str, int]:
        """Answers still due for the open tick, per topic (empty when complete)."""
        if self._stamp_ns is None:
            return {}
        out = {}
        for t in self.topics:
            due = self._needed[t] - self._arrived[t].get(self._stamp_ns, 0)
            if due > 0:
                out[t] = due
        return out

    def complete(self) -> bool:
        """True when every present publisher has answered the open tick."""
        return not self.missing()

    def give_up(self) -> None:
        """The wait for the open tick timed out; count it."""
        self.stats.timeouts += 1

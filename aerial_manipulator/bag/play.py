"""Play a rosbag2 bag back onto the ROS graph, as ``ros2 bag play`` does.

Timing: message k goes out at wall time

.. math::  w_k = w_0 + (t_k - t_0) / r

with :math:`t_k` its recorded timestamp, :math:`t_0` the bag start plus the start offset,
:math:`r` the rate factor and :math:`w_0` the wall time playback began, so the recorded spacing
is kept (scaled by :math:`1/r`), not accumulated from per-message sleeps. Each message is
published as the serialized CDR bytes the bag holds (rclpy 7.1's ``Publisher.publish`` takes
``bytes`` and hands them to ``publish_raw``), never deserialised.

With ``clock_hz > 0``, ``/clock`` (rosgraph_msgs/Clock) carries the bag time of the playback
position at that rate, so nodes running with ``use_sim_time`` follow the bag.
Each topic is offered with the QoS derived from the bag's ``offered_qos_profiles``
(:func:`~aerial_manipulator.bag.qos.playback_qos`).
"""
from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.qos import playback_qos
from aerial_manipulator.bag.reader import full_name, open_bag
from aerial_manipulator.bag.record import message_class

#: At the end, wait at most this long for reliable subscribers to acknowledge, s.
ACK_TIMEOUT_S = 2.0
#: Default /clock rate, Hz (``ros2 bag play --clock`` uses 40 Hz too).
CLOCK_HZ = 40.0
#: /clock QoS: reliable, so both best-effort (rclpy's TimeSource) and reliable readers match.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class PlayOptions:
    """How to play.

    Attributes
    ----------
    rate
        Rate factor r > 0 (2.0 = twice as fast).
    topics
        Topics to play, as in the bag; a relative name is taken under the player node's
        namespace (``imu`` with ``-r __ns:=/cf1`` is ``/cf1/imu``); ``None`` = all.
    start_offset_s
        Skip the first seconds of the bag, s.
    clock_hz
        Publish ``/clock`` at this rate, Hz (0 = no clock).
    loop
        Start again at the end, until stopped.
    """

    rate: float = 1.0
    topics: tuple[str, ...] | None = None
    start_offset_s: float = 0.0
    clock_hz: float = 0.0
    loop: bool = False

    def __post_init__(self) -> None:
        if not self.rate > 0.0 or self.rate == float('inf'):
            raise BagError(f'rate must be a finite number > 0, got {self.rate!r}')
        if not self.start_offset_s >= 0.0:
            raise BagError(f'start offset must be >= 0 s, got {self.start_offset_s!r}')
        if not self.clock_hz >= 0.0 or self.clock_hz == float('inf'):
            raise BagError(f'clock rate must be a finite number >= 0 Hz, got {self.clock_hz!r}')


class Player:
    """Publish the messages of the bag at ``path`` through ``node``.

    The bag is opened and checked (metadata, index, message types importable) when the player
    is made, so a bad bag fails before anything is published. ``play()`` runs in the calling
    thread; the node needs no spinning (publishing does not need an executor).
    """

    def __init__(self, node: Node, path: str | os.PathLike,
                 options: PlayOptions = PlayOptions()) -> None:
        self.node = node
        self.path = path
        self.options = options
        self._publishers = {}
        with open_bag(path) as reader:
            wanted = None if options.topics is None else {
                full_name(t, node.get_namespace()) for t in options.topics}
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if wanted is not None:
                missing = sorted(wanted - {c.topic for c in conns})
                if missing:
                    raise BagError(f'bag {str(path)!r} has no topic {", ".join(missing)}')
            self.start_ns = reader.start_time
            self.end_ns = reader.end_time
            for c in conns:
                if c.topic not in self._publishers:
                    qos = playback_qos(c.ext.offered_qos_profiles)
                    self._publishers[c.topic] = node.create_publisher(
                        message_class(c.msgtype), c.topic, qos)
        self._clock = (node.create_publisher(Clock, '/clock', CLOCK_QOS)
                       if options.clock_hz > 0 else None)
        self.counts: dict[str, int] = dict.fromkeys(self._publishers, 0)

    @property
    def publishers(self) -> dict:
        """Playback publishers by topic (to wait for subscribers before ``play()``)."""
        return self._publishers

    def play(self, stop: threading.Event | None = None) -> dict[str, int]:
        """Play (and loop if asked) until the end or ``stop`` is set; return counts per topic."""
        stop = stop or threading.Event()
        while not stop.is_set():
            self._play_once(stop)
            if not self.options.loop:
                break
        self._wait_acked()
        return dict(self.counts)

    def _wait_acked(self) -> None:
        """Let reliable readers acknowledge the last samples before the publishers go away."""
        for pub in self._publishers.values():
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))

    def _messages(self) -> Iterator[tuple[str, int, bytes]]:
        start = self.start_ns + int(round(self.options.start_offset_s * 1e9))
        with open_bag(self.path) as reader:
            conns = [c for c in reader.connections if c.topic in self._publishers]
            if not conns:   # rosbags reads every connection when given none
                return
            for conn, t_ns, data in reader.messages(connections=conns, start=start):
                yield conn.topic, t_ns, data if isinstance(data, bytes) else bytes(data)

    def _play_once(self, stop: threading.Event) -> None:
        rate = self.options.rate
        t0 = self.start_ns + int(round(self.options.start_offset_s * 1e9))
        messages = self._messages()
        first = next(messages, None)   # open the bag and read its first chunk before w0
        if first is None:
            return
        w0 = time.monotonic()
        clock = _ClockTicker(self._clock, self.options.clock_hz, t0, w0, rate)
        for topic, t_ns, data in itertools.chain([first], messages):
            due = w0 + (t_ns - t0) * 1e-9 / rate
            clock.until(due, stop)
            if not _sleep_until(due, stop):
                return
            self._publishers[topic].publish(data)
            self.counts[topic] += 1
        clock.tick_once()


class _ClockTicker:
    """Publishes /clock = bag time of the playback position, every 1/hz s of wall time."""

    def __init__(self, publisher, hz: float, t0_ns: int, w0: float, rate: float) -> None:
        self.publisher = publisher
        self.period = 1.0 / hz if hz > 0 else 0.0
        self.t0_ns, self.w0, self.rate = t0_ns, w0, rate
        self.next = w0

    def until(self, wall: float, stop: threading.Event) -> None:
        """Publish every tick due before wall time ``wall``."""
        if self.publisher is None:
            return
        while self.next <= wall and _sleep_until(self.next, stop):
            self._publish(self.next)
            self.next += self.period

    def tick_once(self) -> None:
        """Publish the current bag time once (at the end of a pass)."""
        if self.publisher is not None:
            self._publish(time.monotonic())

    def _publish(self, wall: float) -> None:
        t_ns = self.t0_ns + int(round((wall - self.w0) * self.rate * 1e9))
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.publisher.publish(msg)


def _sleep_until(wall: float, stop: threading.Event) -> bool:
    """Sleep until monotonic time ``wall``; False if ``stop`` was set first."""
    remaining = wall - time.monotonic()
    if remaining > 0.0:
        return not stop.wait(remaining)
    return not stop.is_set()


def wait_for_subscribers(publishers: Sequence, *, timeout_s: float,
                         stop: threading.Event | None = None) -> bool:
    """Wait until every publisher has a matched subscription; False on timeout or stop."""
    stop = stop or threading.Event()
    end = time.monotonic() + timeout_s
    while not stop.is_set() and time.monotonic() < end:
        if all(p.get_subscription_count() > 0 for p in publishers):
            return True
        stop.wait(0.01)
    return False

"""Record live topics into a rosbag2 bag, as ``ros2 bag record`` does.

:class:`Recorder` polls the ROS graph (``get_topic_names_and_types`` every ``poll_s``), so
topics that appear after it started are recorded too. For each wanted topic with at least one
publisher it asks for the publishers' QoS (``get_publishers_info_by_topic``), subscribes with a
profile compatible with all of them (:func:`~aerial_manipulator.bag.qos.subscription_qos`),
and stores the offered profiles in the bag's metadata. Subscriptions are raw: the CDR bytes
the middleware delivers go to the storage as they are, never deserialised.

Timestamps are the middleware's receive time (ns since the epoch, from the message info), or
the node's clock under ``use_sim_time`` (so a bag recorded from the simulator is in sim time).
"""
from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from dataclasses import dataclass

from rclpy.node import Node

from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.qos import subscription_qos, to_bag_qos
from aerial_manipulator.bag.storage import BagWriter

#: Graph polling period for topics that appear later, s (rosbag2's default is 0.1 s too).
POLL_S = 0.1
#: After a stop request, keep taking already-delivered messages for at most this long, s.
DRAIN_S = 0.5
#: Most messages one callback takes from its queue before yielding to the other topics.
MAX_BURST = 200


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``'pkg/msg/Name'``; :class:`BagError` if not importable."""
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f'message type {msgtype!r} is not importable here') from None


@dataclass
class _Recorded:
    subscription: object
    connection: object
    msgtype: str


class Recorder:
    """Record ``topics`` (or every topic) seen by ``node`` into ``writer``.

    Parameters
    ----------
    node
        The node whose graph view and subscriptions are used; spin it with any executor
        (a SingleThreadedExecutor is the fast one).
    writer
        An open :class:`~aerial_manipulator.bag.storage.BagWriter`.
    topics
        Topic names to record, resolved against the node's namespace and remappings like
        any topic name (``imu`` under ``__ns:=/cf1`` is ``/cf1/imu``); ``None`` records all.
    poll_s
        Graph polling period, s.
    """

    def __init__(self, node: Node, writer: BagWriter, *, topics: Sequence[str] | None = None,
                 poll_s: float = POLL_S) -> None:
        self.node = node
        self.writer = writer
        self.wanted = None if topics is None else {node.resolve_topic_name(t) for t in topics}
        self._recorded: dict[str, _Recorded] = {}
        self._refused: set[str] = set()
        self._sim_time = bool(node.get_parameter('use_sim_time').value)
        self._timer = node.create_timer(poll_s, self.poll)
        self.poll()

    @property
    def topics(self) -> list[str]:
        """Topics subscribed so far."""
        return list(self._recorded)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return self.writer.counts

    def poll(self) -> None:
        """Subscribe to every wanted topic that now has a publisher."""
        for name, types in self.node.get_topic_names_and_types():
            if name in self._recorded or name in self._refused:
                continue
            if self.wanted is not None and name not in self.wanted:
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if publishers:
                self._subscribe(name, types[0], [p.qos_profile for p in publishers])

    def _subscribe(self, name: str, msgtype: str, offered: list) -> None:
        try:
            cls = message_class(msgtype)
            connection = self.writer.add_topic(
                name, msgtype, offered_qos=[to_bag_qos(q) for q in offered])
        except BagError as exc:
            self._refused.add(name)
            self.node.get_logger().warning(f'not recording {name}: {exc}')
            return
        holder: list = []
        callback = self._make_callback(connection, cls, holder)
        sub = self.node.create_subscription(cls, name, callback, subscription_qos(offered),
                                            raw=True)
        holder.append(sub)
        self._recorded[name] = _Recorded(sub, connection, msgtype)
        self.node.get_logger().info(f'recording {name} ({msgtype})')

    def _make_callback(self, connection, cls: type, holder: list):
        """The subscription callback: write this message, then every one already queued.

        The executor dispatches one message per wake-up, which costs far more than writing
        it; taking the rest of the queue here (``take_message`` until empty) lets one
        wake-up store a whole burst, which is what sustains tens of kHz in Python.
        """
        write = self.writer.write
        clock = self.node.get_clock()
        sim_time = self._sim_time

        def stamp(info: dict) -> int:
            if sim_time:
                return clock.now().nanoseconds
            return info['received_timestamp'] or time.time_ns()

        def callback(data: bytes, info: dict) -> None:
            write(connection, stamp(info), data)
            handle = holder[0].handle
            with handle:
                for _ in range(MAX_BURST):
                    taken = handle.take_message(cls, True)
                    if taken is None:
                        return
                    write(connection, stamp(taken[1]), taken[0])
        return callback

    def drain(self, executor, *, budget_s: float = DRAIN_S) -> None:
        """Take what the middleware already delivered, until nothing is ready or ``budget_s``."""
        self._timer.cancel()
        end = time.monotonic() + budget_s
        before = -1
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
            total = sum(self.writer.counts.values())
            if total == before:
                return
            before = total

    def close(self) -> dict:
        """Stop subscribing and polling, close the bag; return its metadata."""
        self._timer.cancel()
        self.node.destroy_timer(self._timer)
        for rec in self._recorded.values():
            self.node.destroy_subscription(rec.subscription)
        self._recorded.clear()
        return self.writer.close()


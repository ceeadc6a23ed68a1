"""In-process harness for the node tests: one node under test + a probe node on one executor.

The probe publishes synthetic inputs and records outputs; ``step()`` publishes and spins until
the expected answer arrives, so a test drives the node sample by sample, like lockstep.
"""
from __future__ import annotations

import time
from collections import defaultdict

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter

from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.runtime.executor import LeanExecutor


class Harness:
    def __init__(self, ctx, node_cls, params: dict | None = None, *, listen=()) -> None:
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        self.node = node_cls(context=ctx, parameter_overrides=overrides)
        self.probe = rclpy.create_node('probe', context=ctx)
        self.ex = LeanExecutor(context=ctx)   # what the nodes' executables spin on
        self.ex.add_node(self.node)
        self.ex.add_node(self.probe)
        self.out = defaultdict(list)
        self._pubs = {}
        self._subs = []
        for msg_type, topic in listen:
            self.listen(msg_type, topic)
        self.listen(DiagnosticArray, '/diagnostics', qos=COMMAND_QOS)

    def listen(self, msg_type, topic: str, *, qos=SENSOR_QOS) -> None:
        self._subs.append(self.probe.create_subscription(
            msg_type, topic, lambda m, t=topic: self.out[t].append(m), qos))

    def publisher(self, msg_type, topic: str, *, qos=COMMAND_QOS):
        if topic not in self._pubs:
            self._pubs[topic] = self.probe.create_publisher(msg_type, topic, qos)
        return self._pubs[topic]

    def spin_until(self, cond, timeout_s: float = 5.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.005)
        return cond()

    def connect(self, topics_in, topics_out, timeout_s: float = 10.0) -> None:
        """Wait for discovery: each probe publisher matched, each output topic matched."""
        ok = self.spin_until(lambda: all(self._pubs[t].get_subscription_count() > 0
                                         for t in topics_in)
                             and all(self.probe.count_publishers(t) > 0 for t in topics_out),
                             timeout_s)
        assert ok, f'discovery incomplete for {topics_in} / {topics_out}'

    def send(self, topic: str, msg) -> None:
        self._pubs[topic].publish(msg)

    def step(self, sends, wait_topic: str | None, timeout_s: float = 2.0):
        """Publish ``[(topic, msg), ...]``, then spin until one more message on wait_topic."""
        n = len(self.out[wait_topic]) if wait_topic else 0
        for topic, msg in sends:
            self.send(topic, msg)
        if wait_topic is None:
            for _ in range(3):
                self.ex.spin_once(timeout_sec=0.002)
            return None
        assert self.spin_until(lambda: len(self.out[wait_topic]) > n, timeout_s), \
            f'no answer on {wait_topic}'
        return self.out[wait_topic][-1]

    def step_for_stamp(self, sends, wait_topic: str, stamp_ns: int, timeout_s: float = 5.0):
        """Publish ``sends``, then spin until ``wait_topic`` carries the output stamped
        ``stamp_ns`` (earlier outputs still in flight, e.g. after a burst, are skipped)."""
        for topic, msg in sends:
            self.send(topic, msg)

        def stamped():
            for m in reversed(self.out[wait_topic]):
                st = m.header.stamp
                if st.sec * 1_000_000_000 + st.nanosec == stamp_ns:
                    return m
            return None
        assert self.spin_until(lambda: stamped() is not None, timeout_s), \
            f'no answer on {wait_topic} stamped {stamp_ns}'
        return stamped()

    def diagnostics(self, timeout_s: float = 5.0) -> dict[str, str]:
        """Key/values of the node's next /diagnostics status."""
        n = len(self.out['/diagnostics'])
        assert self.spin_until(lambda: len(self.out['/diagnostics']) > n, timeout_s)
        st = self.out['/diagnostics'][-1].status[0]
        kv = {v.key: v.value for v in st.values}
        kv['__level__'] = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) \
            else int(st.level)
        kv['__message__'] = st.message
        return kv

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()

"""Per-node health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, default 1 Hz).

One ``DiagnosticStatus`` per node, named by its fully qualified name. Key/values:

* ``<topic>.received``, ``<topic>.rate_hz`` (over the last period, node clock),
  ``<topic>.age_s`` (since the last message; ``never`` before the first),
* ``rejected.<topic>.<reason>`` (cumulative counts), ``rejected.total``,
* ``event.<name>`` (cumulative counts of fallbacks and other notable events),
* ``over_rate.<topic>`` (periods in which a topic came faster than 3× its nominal rate),
* ``qos_incompatible.<topic>`` (publishers of a subscribed topic whose QoS cannot reach this
  subscription, from the ROS graph once per period — this replaces rclpy's per-entity
  QoS-event handlers, which cost the executor a waitable each; see
  :meth:`~.common.GraphNode.create_subscription`), logged once per publisher,
* ``intra_process.unheard.<topic>`` for an input served in-process (:mod:`.intra`):
  publishers of the topic outside the process, which it does not hear; logged once,
* any ``value.<key>`` a node sets, and ``last_error``.

Level: ERROR after an internal error, WARN when something was rejected in the last period,
an input is stale or over rate, or the node set a warning; OK otherwise.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import QoSCompatibility, QoSProfile, ReliabilityPolicy, qos_check_compatible

OVER_RATE_FACTOR = 3.0
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class _Input:
    nominal_rate_hz: float | None
    stale_after_s: float | None
    received: int = 0
    window: int = 0
    last_rx_ns: int | None = None
    over_rate: int = 0
    subscription: object = None     # the node's intra.Input (topic name, QoS), if known


class Diagnostics:
    """Counters of one node, published on ``/diagnostics`` by a node-clock timer."""

    def __init__(self, node, period_s: float) -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._inputs: dict[str, _Input] = {}
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.events: Counter[str] = Counter()
        self.values: dict[str, str] = {}
        self.warning: str = ''
        self.last_error: str = ''
        self._internal_errors = 0
        self._rejected_in_window = 0
        self._window_start_ns = node.get_clock().now().nanoseconds
        self._incompatible_seen: set[tuple[str, str, str]] = set()
        self._unheard_warned: set[str] = set()
        self._timer = node.create_timer(period_s, self.publish)

    def set_period(self, period_s: float) -> None:
        self._timer.timer_period_ns = int(period_s * 1e9)
        self._timer.reset()

    def add_input(self, topic: str, *, nominal_rate_hz: float | None = None,
                  stale_after_s: float | None = None) -> None:
        """Count ``topic``; subscribed again (a node following its publishers), it keeps
        its counts."""
        s = self._inputs.get(topic)
        if s is None:
            self._inputs[topic] = _Input(nominal_rate_hz, stale_after_s)
        else:
            s.nominal_rate_hz, s.stale_after_s = nominal_rate_hz, stale_after_s

    def watch_qos(self, topic: str, subscription) -> None:
        """Check ``topic``'s publishers against ``subscription``'s QoS each period (None: not
        subscribed now, nothing to check)."""
        self._inputs[topic].subscription = subscription

    def incompatible_publishers(self, topic: str) -> list[str]:
        """Publishers of ``topic`` (``node: reason``) that cannot reach our subscription."""
        sub = self._inputs[topic].subscription
        if sub is None or getattr(sub, 'in_process', False):
            return []
        out = []
        for info in self._node.get_publishers_info_by_topic(sub.topic_name):
            compat, reason = qos_check_compatible(info.qos_profile, sub.qos_profile)
            if compat == QoSCompatibility.ERROR:
                who = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                out.append(f'{who}: {reason}')
                key = (sub.topic_name, who, reason)
                if key not in self._incompatible_seen:
                    self._incompatible_seen.add(key)
                    self._node.get_logger().warning(
                        f'{sub.topic_name}: publisher {who} offers an incompatible QoS; no '
                        f'message of it will arrive ({reason})')
        return out

    def unheard_publishers(self, topic: str) -> int | None:
        """For an input served in-process: publishers of its topic outside the process
        (None for a DDS input)."""
        sub = self._inputs[topic].subscription
        if sub is None or not getattr(sub, 'in_process', False):
            return None
        n = max(self._node.count_publishers(sub.topic_name) - len(sub.local_publishers), 0)
        if n and sub.topic_name not in self._unheard_warned:
            self._unheard_warned.add(sub.topic_name)
            self._node.get_logger().warning(
                f'{sub.topic_name}: {n} publisher(s) outside this process are not heard: the '
                f'topic is delivered in-process from this process\' own publisher')
        return n

    def received(self, topic: str, now_ns: int | None = None) -> None:
        """A message arrived on ``topic`` (at ``now_ns`` of the node clock, if read already)."""
        s = self._inputs[topic]
        s.received += 1
        s.window += 1
        s.last_rx_ns = self._node.now_ns() if now_ns is None else now_ns

    def reject(self, topic: str, reason: str, text: str) -> None:
        self.rejected[(topic, reason)] += 1
        self._rejected_in_window += 1
        self.last_error = f'{topic}: {text}'

    def internal_error(self, text: str) -> None:
        self._internal_errors += 1
        self.last_error = text

    def event(self, name: str, n: int = 1) -> None:
        self.events[name] += n

    def rejected_count(self, reason: str | None = None) -> int:
        return sum(v for (_, r), v in self.rejected.items() if reason in (None, r))

    def status(self) -> DiagnosticStatus:
        """Build the status and start a new rate window."""
        now = self._node.get_clock().now().nanoseconds
        elapsed = (now - self._window_start_ns) * 1e-9
        kv, warnings = [], []
        for topic, s in self._inputs.items():
            rate = s.window / elapsed if elapsed > 0 else float('nan')
            age = 'never' if s.last_rx_ns is None else f'{(now - s.last_rx_ns) * 1e-9:.3f}'
            if s.nominal_rate_hz and elapsed > 0 and rate > OVER_RATE_FACTOR * s.nominal_rate_hz:
                s.over_rate += 1
                warnings.append(f'{topic} over rate ({rate:.0f} Hz)')
            if (s.stale_after_s is not None and s.last_rx_ns is not None
                    and (now - s.last_rx_ns) * 1e-9 > s.stale_after_s):
                warnings.append(f'{topic} stale')
            bad = self.incompatible_publishers(topic)
            if bad:
                warnings.append(f'{topic}: incompatible QoS from {"; ".join(bad)}')
            kv += [(f'{topic}.received', str(s.received)), (f'{topic}.rate_hz', f'{rate:.1f}'),
                   (f'{topic}.age_s', age), (f'over_rate.{topic}', str(s.over_rate)),
                   (f'qos_incompatible.{topic}', str(len(bad)))]
            unheard = self.unheard_publishers(topic)
            if unheard is not None:
                kv.append((f'intra_process.unheard.{topic}', str(unheard)))
                if unheard:
                    warnings.append(f'{topic}: {unheard} publisher(s) outside the process '
                                    f'unheard')
            s.window = 0
        for (topic, reason), n in sorted(self.rejected.items()):
            kv.append((f'rejected.{topic}.{reason}', str(n)))
        kv.append(('rejected.total', str(sum(self.rejected.values()))))
        kv += [(f'event.{k}', str(v)) for k, v in sorted(self.events.items())]
        kv += [(f'value.{k}', v) for k, v in sorted(self.values.items())]
        kv.append(('last_error', self.last_error))
        if self._rejected_in_window:
            warnings.append(f'{self._rejected_in_window} message(s) rejected')
        if self.warning:
            warnings.append(self.warning)
        self._rejected_in_window = 0
        self._window_start_ns = now
        level, message = DiagnosticStatus.OK, 'ok'
        if warnings:
            level, message = DiagnosticStatus.WARN, '; '.join(warnings)
        if self._internal_errors:
            level, message = DiagnosticStatus.ERROR, f'internal errors: {self._internal_errors}'
        return DiagnosticStatus(
            level=level, name=self._node.get_fully_qualified_name(), message=message,
            hardware_id=self._node.get_namespace(),
            values=[KeyValue(key=k, value=v) for k, v in kv])

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)

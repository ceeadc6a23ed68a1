"""Raw rclpy ping-pong between two processes: the DDS round trip the graph is measured against.

The pinging side publishes ``sensor_msgs/Imu`` on ``bench/ping`` (best-effort, as ``imu`` is) at
a fixed rate; the echo process (``python -m aerial_manipulator.bench.pingpong --echo``)
answers each with a ``geometry_msgs/WrenchStamped`` on ``bench/pong`` (reliable, as the control
outputs are) carrying the same header. The round trip is the time from publishing a ping to
receiving its pong, on this process' monotonic clock — the same path shape as ``imu`` →
``control/l1`` → vehicle, minus the node's work, so a graph latency divided by it says how much
the nodes add over bare rclpy.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

PING_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
PONG_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Echo(Node):
    """Answers every ping with a pong carrying its header."""

    def __init__(self):
        super().__init__('bench_echo')
        self._pub = self.create_publisher(WrenchStamped, 'bench/pong', PONG_QOS)
        self.create_subscription(Imu, 'bench/ping', self._on_ping, PING_QOS)

    def _on_ping(self, msg: Imu) -> None:
        out = WrenchStamped()
        out.header = msg.header
        self._pub.publish(out)


class Pinger(Node):
    """Publishes numbered pings and records each round trip (s, monotonic clock)."""

    def __init__(self, *, context=None):
        super().__init__('bench_ping', context=context)
        self._pub = self.create_publisher(Imu, 'bench/ping', PING_QOS)
        self.create_subscription(WrenchStamped, 'bench/pong', self._on_pong, PONG_QOS)
        self.sent: dict[int, float] = {}
        self.rtt_s: list[float] = []

    def ping(self, seq: int) -> None:
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(seq, 1_000_000_000)
        self.sent[seq] = time.perf_counter()
        self._pub.publish(msg)

    def _on_pong(self, msg: WrenchStamped) -> None:
        seq = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        t0 = self.sent.pop(seq, None)
        if t0 is not None:
            self.rtt_s.append(time.perf_counter() - t0)


def run_echo() -> int:
    """The echo process' main: spin until SIGINT."""
    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    rclpy.init()
    node = Echo()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def measure(*, seconds: float = 5.0, rate_hz: float = 500.0, context=None) -> dict:
    """Start an echo process, ping it for ``seconds`` at ``rate_hz``; return the statistics.

    Needs an initialised rclpy (``context`` or the default one) on the domain the child
    inherits from the environment. Returns ``{'n', 'lost', 'median_s', 'p99_s', 'rtt_s'}``.
    """
    echo = subprocess.Popen([sys.executable, '-m', 'aerial_manipulator.bench.pingpong',
                             '--echo'], stdin=subprocess.DEVNULL)
    node = Pinger(context=context)
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while node.count_subscribers('bench/ping') < 1 or node.count_publishers('bench/pong') < 1:
            if echo.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError('ping-pong echo process did not come up')
            ex.spin_once(timeout_sec=0.05)
        _warm_up(node, ex)
        n = _ping_loop(node, ex, seconds=seconds, rate_hz=rate_hz)
    finally:
        echo.send_signal(subprocess.signal.SIGINT)
        try:
            echo.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            echo.kill()
        ex.shutdown()
        node.destroy_node()
    rtt = np.asarray(node.rtt_s)
    return {'n': n, 'lost': n - rtt.size, 'median_s': float(np.median(rtt)),
            'p99_s': float(np.percentile(rtt, 99)), 'rtt_s': rtt}


def _warm_up(node: Pinger, ex) -> None:
    """Ping until the first pong returns (discovery done both ways), then forget the pings."""
    deadline = time.monotonic() + 10.0
    seq = -1
    while not node.rtt_s and time.monotonic() < deadline:
        seq -= 1
        node.ping(1_000_000_000 + abs(seq))
        ex.spin_once(timeout_sec=0.02)
    node.sent.clear()
    node.rtt_s.clear()


def _ping_loop(node: Pinger, ex, *, seconds: float, rate_hz: float) -> int:
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    t_next = time.perf_counter()
    for seq in range(n):
        node.ping(seq)
        t_next += period
        while (left := t_next - time.perf_counter()) > 0.0:
            ex.spin_once(timeout_sec=left)
    end = time.perf_counter() + 0.5
    while node.sent and time.perf_counter() < end:
        ex.spin_once(timeout_sec=0.01)
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--echo', action='store_true', help='run the echo side (child process)')
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--rate-hz', type=float, default=500.0)
    args = ap.parse_args(argv)
    if args.echo:
        return run_echo()
    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    rclpy.init()
    try:
        r = measure(seconds=args.seconds, rate_hz=args.rate_hz)
    finally:
        rclpy.try_shutdown()
    print(f'ping-pong round trip over {r["n"]} pings at {args.rate_hz:.0f} Hz: '
          f'median {r["median_s"] * 1e3:.3f} ms, p99 {r["p99_s"] * 1e3:.3f} ms, lost {r["lost"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

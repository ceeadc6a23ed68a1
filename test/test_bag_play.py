"""bag_play of a bag written by rosbags alone: every message, in order, with the recorded timing.

Timing is measured on the receive side from the middleware's reception timestamps, as the
deviation of each inter-message interval from the recorded one (recorded spacing >= 5 ms);
the assertions are on the median and the 99th percentile, never on wall-clock totals.
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer

from aerial_manipulator.bag.qos import PLAY_DEPTH, playback_qos
from aerial_manipulator.bag.storage import typestore
from bag_support import Child
from conftest import child_env, executable
from geometry_msgs.msg import Vector3Stamped
from std_msgs.msg import Int64

T0_NS = 1_000 * 10**9          # bag time starts at 1000 s: far from wall-clock time
N = 200


def _schedule(seed: int = 3) -> list[tuple[str, int, int]]:
    """(topic, t_ns, index): spacing 5..15 ms, topics interleaved irregularly."""
    rng = np.random.default_rng(seed)
    t = T0_NS + np.cumsum(rng.integers(5_000_000, 15_000_000, N))
    topics = np.where(rng.random(N) < 0.6, '/p/a', '/p/b')
    return [(str(tp), int(tk), i) for i, (tp, tk) in enumerate(zip(topics, t))]


@pytest.fixture
def rosbags_bag(tmp_path):
    """A bag written by rosbags' own Writer (mcap, no QoS stored), not by bag_record."""
    store = typestore()
    Int, Vec = store.types['std_msgs/msg/Int64'], store.types['geometry_msgs/msg/Vector3Stamped']
    Header, Time = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    Vector3 = store.types['geometry_msgs/msg/Vector3']
    path = tmp_path / 'rb'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ca = w.add_connection('/p/a', 'std_msgs/msg/Int64', typestore=store)
        cb = w.add_connection('/p/b', 'geometry_msgs/msg/Vector3Stamped', typestore=store)
        for topic, t_ns, i in _schedule():
            if topic == '/p/a':
                w.write(ca, t_ns, store.serialize_cdr(Int(data=i), Int.__msgtype__))
            else:
                msg = Vec(header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                                        frame_id='base_link'),
                          vector=Vector3(x=float(i), y=-1.0, z=0.5))
                w.write(cb, t_ns, store.serialize_cdr(msg, Vec.__msgtype__))
    return path


class Receiver:
    """Subscribes to /p/a and /p/b; logs per message (topic, index, reception ns, node clock
    ns, callback wall-clock ns)."""

    def __init__(self, context, *, sim_time: bool = False) -> None:
        overrides = [Parameter('use_sim_time', value=True)] if sim_time else []
        self.node = Node('bag_play_rx', context=context, parameter_overrides=overrides)
        self.got: list[tuple[str, int, int, int]] = []
        self.node.create_subscription(Int64, '/p/a', self._cb('/p/a', lambda m: m.data), 100)
        self.node.create_subscription(Vector3Stamped, '/p/b',
                                      self._cb('/p/b', lambda m: int(m.vector.x)), 100)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _cb(self, topic, index):
        clock = self.node.get_clock()

        def callback(msg, info):
            self.got.append((topic, index(msg), info['received_timestamp'],
                             clock.now().nanoseconds, time.time_ns()))
        return callback

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        time.sleep(0.2)
        self._stop.set()
        self._thread.join()
        self.node.destroy_node()


def _play(bag, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([executable('bag_play'), str(bag), '--wait-for-subscribers', '15',
                           '--delay', '0.3', *args], env=child_env(), capture_output=True,
                          text=True, timeout=60)


#: The machine's own timing baseline, measured in the same run: a plain Python process
#: sleeping until the same absolute deadlines as the player (no ROS) sends a UDP datagram on
#: loopback at each, and a thread of this process stamps its arrival. It is the player's chain
#: without the player: two processes woken per message (the sender, then the receiving thread
#: here), each exposed to this VM's stalls of a sleeping process (up to ~100 ms, several a
#: second under load), which no player can hide. It plays the schedule twice over, so that
#: it spans the player's start-up and its playing. The player is held to 1 ms beyond 1.5
#: times the baseline's 99th percentile.
SLEEPER = """
import socket, sys, time
port, ts = int(sys.argv[1]), [int(x) for x in sys.argv[2:]]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
w0 = time.monotonic() + 0.3
for i, t in enumerate(ts):
    rem = w0 + (t - ts[0]) * 1e-9 - time.monotonic()
    if rem > 0:
        time.sleep(rem)
    s.sendto(i.to_bytes(4, 'little'), ('127.0.0.1', port))
"""
#: Schedule repetitions the baseline plays back to back.
BASELINE_REPEATS = 2

#: Passes a test may play before a timing fault in every one fails it.
PASSES = 4


class Baseline:
    """SLEEPER at ``rate``, started now, its datagrams stamped by a thread of this process."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(('127.0.0.1', 0))
        self._sock.settimeout(0.1)
        self.got: list[tuple[int, int]] = []
        self._bag = self._deadlines_ns()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()
        times = [str(T0_NS + int((t - T0_NS) / rate)) for t in self._bag]
        self._proc = subprocess.Popen([sys.executable, '-c', SLEEPER,
                                       str(self._sock.getsockname()[1]), *times])

    @staticmethod
    def _deadlines_ns() -> list[int]:
        """The bag's times, the schedule repeated: each repetition one mean spacing on."""
        bag = [t for _, t, _ in _schedule()]
        span = bag[-1] - bag[0] + (bag[-1] - bag[0]) // (N - 1)
        return [t + r * span for r in range(BASELINE_REPEATS) for t in bag]

    def _receive(self) -> None:
        while len(self.got) < len(self._bag) and not self._done.is_set():
            try:
                data = self._sock.recv(16)
            except socket.timeout:
                continue
            self.got.append((int.from_bytes(data, 'little'), time.monotonic_ns()))

    def close(self) -> None:
        """Stop the sleeper and the receiving thread (also when a pass failed early)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        self._done.set()
        self._thread.join()
        self._sock.close()

    def deviation_ms(self) -> tuple[np.ndarray | None, str | None]:
        """|recorded interval / rate - arrival interval| of each consecutive pair, ms; or
        None and why (a datagram lost or reordered on loopback spoils the pass, as a stall
        would)."""
        try:
            rc = self._proc.wait(timeout=60)
            self._thread.join(timeout=2.0)
        finally:
            self.close()
        if rc != 0:
            return None, f'baseline sleeper exited with {rc}'
        if [i for i, _ in self.got] != list(range(len(self._bag))):
            return None, f'baseline datagrams lost or reordered ({len(self.got)} received)'
        rx = np.array([t for _, t in self.got], dtype=float)
        bag = np.array(self._bag, dtype=float)
        return np.abs(np.diff(rx) - np.diff(bag) / self.rate) * 1e-6, None


def _timing_fault(dev: np.ndarray, base: np.ndarray) -> str | None:
    """None if the median is within 0.5 ms and the 99th percentile within 1 ms beyond 1.5
    times the machine's own; else what was wrong."""
    allowed = 1.0 + 1.5 * np.percentile(base, 99)
    if np.median(dev) < 0.5 and np.percentile(dev, 99) < allowed:
        return None
    return (f'median {np.median(dev):.3f} ms, p99 {np.percentile(dev, 99):.3f} ms '
            f'(allowed {allowed:.3f}); worst {np.sort(dev)[-4:].round(2).tolist()}')


def _play_pass(context, bag, rate: float, *args: str, sim_time: bool = False):
    """Play ``bag`` once at ``rate`` into a Receiver, the baseline running alongside.

    Completeness and order are asserted. Returns the received log (in reception order),
    bag_play's result and the timing fault (None if none). A VM stall can spoil a single
    pass, so the tests play up to PASSES, with the same bounds on each.
    """
    rx = Receiver(context, sim_time=sim_time)
    try:
        base = Baseline(rate)
        try:
            res = _play(bag, '-r', f'{rate:g}', *args)
        except BaseException:
            base.close()
            raise
    finally:
        rx.close()
    base_dev, why = base.deviation_ms()
    assert res.returncode == 0, res.stderr
    got = sorted(rx.got, key=lambda g: g[2])
    assert [(g[0], g[1]) for g in got] == [(tp, i) for tp, _, i in _schedule()]
    if base_dev is None:
        return got, res, why
    return got, res, _timing_fault(_interval_deviation_ms(got, rate), base_dev)


def _interval_deviation_ms(got, rate: float) -> np.ndarray:
    sched = {i: t for _, t, i in _schedule()}
    idx = [g[1] for g in got]
    rx = np.array([g[2] for g in got], dtype=float)
    bag = np.array([sched[i] for i in idx], dtype=float)
    return np.abs(np.diff(rx) - np.diff(bag) / rate) * 1e-6


def test_play_delivers_every_message_in_order_with_recorded_timing(ros_context, rosbags_bag):
    faults = []
    for _ in range(PASSES):
        _, res, fault = _play_pass(ros_context, rosbags_bag, 1.0)
        if fault is None:
            break
        faults.append(fault)
    else:
        raise AssertionError('timing off in every pass: ' + '; '.join(faults))
    assert f'bag_play: published {N} messages from {rosbags_bag}' in res.stdout


def test_sim_time_node_follows_clock_at_rate_two(ros_context, rosbags_bag):
    sched = {i: t for _, t, i in _schedule()}
    # The node's clock is bag time: in the callback of message k it reads the bag time of the
    # playback position, t_k + (callback time - reception time) x rate, less at most one /clock
    # period of bag time (5 ms x 2). Executor and VM stalls add a few ms either way; a clock
    # at the wrong rate or origin would be off by up to seconds. A stall of this VM (up to
    # ~0.5 s seen in CI) can spoil one pass, so up to PASSES are played, with the same bounds
    # (timing and clock) on every pass.
    faults = []
    for _ in range(PASSES):
        got, _, fault = _play_pass(ros_context, rosbags_bag, 2.0, '--clock', '200',
                                   sim_time=True)
        lag_ms = np.array([(sched[g[1]] + (g[4] - g[2]) * 2.0 - g[3]) * 1e-6 for g in got])
        median, p90 = np.median(lag_ms), np.percentile(np.abs(lag_ms), 90)
        if fault is None and not (-2.0 < median < 12.0 and p90 < 20.0):
            fault = f'clock lag median {median:.2f} ms, |lag| p90 {p90:.2f} ms'
        if fault is None:
            break
        faults.append(fault)
    else:
        raise AssertionError('timing or clock off in every pass: ' + '; '.join(faults))
    assert got[-1][3] * 1e-9 == pytest.approx(sched[got[-1][1]] * 1e-9, abs=0.05)


def test_topic_filter_start_offset_and_loop(ros_context, rosbags_bag):
    sched = _schedule()
    offset_s = 0.5
    start_ns = sched[0][1] + int(offset_s * 1e9)
    expected = [i for tp, t, i in sched if tp == '/p/b' and t >= start_ns]
    rx = Receiver(ros_context)
    player = Child('bag_play', str(rosbags_bag), '-r', '5', '-l', '--topics', 'b',
                   '--start-offset', str(offset_s), '--wait-for-subscribers', '15',
                   '--ros-args', '-r', '__ns:=/p')   # relative 'b' is /p/b
    try:
        deadline = time.monotonic() + 30
        while len(rx.got) < 2 * len(expected) + 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        rc, err = player.stop(signal.SIGINT)
    finally:
        player.kill()
        rx.close()
    assert rc == 0, err
    indices = [g[1] for g in sorted(rx.got, key=lambda g: g[2])]
    assert {g[0] for g in rx.got} == {'/p/b'}
    assert indices[:2 * len(expected)] == expected + expected


def test_playback_qos_follows_the_offered_profiles():
    def offered(rel, dur, depth=7):
        return Qos(QosHistory.KEEP_LAST, depth, rel, dur, QosTime(0, 0), QosTime(0, 0),
                   QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    be, rel = QosReliability.BEST_EFFORT, QosReliability.RELIABLE
    vol, tl = QosDurability.VOLATILE, QosDurability.TRANSIENT_LOCAL
    none = playback_qos([])
    assert (none.reliability, none.durability, none.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, PLAY_DEPTH)
    assert playback_qos([offered(be, vol)]).reliability == ReliabilityPolicy.BEST_EFFORT
    assert playback_qos([offered(be, vol), offered(rel, vol)]).reliability == (
        ReliabilityPolicy.RELIABLE)
    assert playback_qos([offered(rel, tl, 500)]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert playback_qos([offered(rel, tl, 500)]).depth == 500
    assert playback_qos([offered(rel, tl), offered(rel, vol)]).durability == (
        DurabilityPolicy.VOLATILE)


@pytest.mark.parametrize('damage', ['truncated', 'corrupt', 'no_metadata'])
def test_damaged_bag_fails_with_one_clear_line(rosbags_bag, damage):
    mcap = rosbags_bag / 'rb.mcap'
    data = mcap.read_bytes()
    if damage == 'truncated':
        mcap.write_bytes(data[: len(data) // 2])
    elif damage == 'corrupt':
        rng = np.random.default_rng(0)
        mid = bytearray(data)
        mid[200:-200] = rng.integers(0, 256, len(data) - 400, dtype=np.uint8).tobytes()
        mcap.write_bytes(bytes(mid))
    else:
        (rosbags_bag / 'metadata.yaml').unlink()
    res = subprocess.run([executable('bag_play'), str(rosbags_bag)], env=child_env(),
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"bag_play: error: cannot open bag '{rosbags_bag}'")
    assert 'Traceback' not in res.stderr and res.stdout == ''

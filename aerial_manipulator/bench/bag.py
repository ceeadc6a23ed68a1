"""Benchmarks of ``bag_record`` (a program, not a test: it prints figures, asserts nothing).

    python -m aerial_manipulator.bench.bag [--seconds 10] [--step-seconds 2]
        [--rates 10000 20000 30000 40000]

(a) soak: this process publishes 5 topics at 1 kHz each (3 reliable, 2 best-effort, imu-sized
    and wrench-sized messages) for ``--seconds`` while a ``bag_record`` child records them;
    prints published vs recorded per topic (lost = difference) and the recorder's resident
    memory (VmRSS) at start, middle and end.
(b) throughput: one reliable topic offered at stepped rates (default 10k..40k msg/s, 2 s
    each); prints published vs recorded per step, the rate the bag shows, the recorder's CPU
    time per message (all its threads, DDS included: a load-independent capacity figure),
    the highest rate recorded without loss ("sustained"), and its ratio to rosbags' own
    ``Writer`` writing the same bytes alone, measured in this run.

Run it on an otherwise idle machine: it measures a 2-process pipeline on shared cores.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TOPICS = [('/bench/imu', 'imu', True), ('/bench/moment', 'wrench', True),
          ('/bench/feedforward', 'wrench', True), ('/bench/imu_be', 'imu', False),
          ('/bench/accel_be', 'wrench', False)]


def _rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    return 0


def _cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` (all its threads), s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _recorder(out: Path, *topics: str) -> subprocess.Popen:
    exe = Path(sys.prefix) / 'lib' / 'aerial_manipulator' / 'bag_record'
    proc = subprocess.Popen([str(exe if exe.exists() else 'bag_record'), '-o', str(out),
                             *topics], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    line = proc.stdout.readline()
    if not line.startswith('bag_record: recording to'):
        raise SystemExit(f'bag_record did not start: {line!r}')
    return proc


def _messages():
    from aerial_manipulator.runtime import convert
    imu = convert.imu_msg(1, (0.0, 0.0, 0.0, 1.0), (0.1, 0.2, 0.3), (0.0, 0.0, 9.81))
    wrench = convert.wrench_msg(1, (0.0, 0.0, 2.0), (0.0, 1e-3, 0.0))
    return {'imu': imu, 'wrench': wrench}


def _wait_matched(node, pubs, timeout_s: float = 20.0) -> None:
    import rclpy
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if all(p.get_subscription_count() > 0 for p in pubs):
            time.sleep(0.3)
            return
        rclpy.spin_once(node, timeout_sec=0.05)
    raise SystemExit('the recorder did not subscribe')


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)


def _bag_counts(path: Path, *, seq: bool = False) -> dict[str, np.ndarray]:
    """Bag times (ns) per topic, or with ``seq`` the header stamps' nanosec (our counter)."""
    from aerial_manipulator.bag.reader import deserialize, open_bag
    times: dict[str, list[int]] = {}
    with open_bag(path) as reader:
        for conn, t_ns, data in reader.messages():
            value = deserialize(data, conn.msgtype)[0].header.stamp.nanosec if seq else t_ns
            times.setdefault(conn.topic, []).append(value)
    return {k: np.array(v) for k, v in times.items()}


def _gaps(seqs: np.ndarray, n: int) -> str:
    """The missing counter values 1..n as ranges, e.g. '1-38, 2051'."""
    missing = np.setdiff1d(np.arange(1, n + 1), seqs)
    if not len(missing):
        return ''
    runs, start = [], missing[0]
    for a, b in zip(missing, np.append(missing[1:], -1)):
        if b != a + 1:
            runs.append(f'{start}-{a}' if a != start else f'{a}')
            start = b
    return ' missing ' + ', '.join(runs[:6]) + (' ...' if len(runs) > 6 else '')


def soak(node, workdir: Path, seconds: float) -> None:
    """(a) 5 topics x 1 kHz: lost messages and the recorder's memory."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from geometry_msgs.msg import WrenchStamped
    msgs = _messages()
    types = {'imu': Imu, 'wrench': WrenchStamped}
    out = workdir / 'soak'
    proc = _recorder(out, *[t for t, _, _ in TOPICS])
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(types[kind], name, reliable if rel else
                                  qos_profile_sensor_data) for name, kind, rel in TOPICS]
    _wait_matched(node, pubs)
    rss = [('start', _rss_kb(proc.pid))]
    sent = [0] * len(TOPICS)
    n_ticks = int(seconds * 1000)
    t0 = time.monotonic()
    for k in range(n_ticks):
        for i, (pub, (_, kind, _)) in enumerate(zip(pubs, TOPICS)):
            msgs[kind].header.stamp.sec, msgs[kind].header.stamp.nanosec = 1, k + 1
            pub.publish(msgs[kind])
            sent[i] += 1
        if k % (n_ticks // 10) == 0 and k:
            rss.append((f'{k / 1000:g} s', _rss_kb(proc.pid)))
        delay = t0 + (k + 1) * 1e-3 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - t0
    for pub in pubs:
        pub.wait_for_all_acked()
    time.sleep(0.5)
    rss.append(('end', _rss_kb(proc.pid)))
    _stop(proc)
    got = _bag_counts(out, seq=True)
    print(f'(a) 5 topics x 1 kHz for {seconds:g} s (published at {sum(sent) / elapsed:.0f} '
          f'msg/s in total)')
    for (name, _, rel), n in zip(TOPICS, sent):
        seqs = got.get(name, np.array([], dtype=int))
        print(f'    {name:22s} {"reliable" if rel else "best-effort":11s} published {n:7d} '
              f'recorded {len(seqs):7d} lost {n - len(seqs):5d}{_gaps(seqs, n)}')
    print('    recorder RSS: ' + ', '.join(f'{w} {kb / 1024:.1f} MiB' for w, kb in rss))
    for pub in pubs:
        node.destroy_publisher(pub)


def _rosbags_writer_rate(data: bytes, n: int, workdir: Path) -> float:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    path = workdir / 'rosbags_alone'
    t0 = time.perf_counter()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/bench/imu', 'sensor_msgs/msg/Imu', typestore=store)
        for k in range(n):
            w.write(c, 1_000_000 * k + 1, data)
    return n / (time.perf_counter() - t0)


def _paced(pub, msg, rate: float, seconds: float, step: int) -> int:
    """Publish ``msg`` at ``rate`` msg/s for ``seconds`` (bursts of 10); return the count."""
    n = int(rate * seconds)
    t0 = time.monotonic()
    for k in range(n):
        msg.header.stamp.sec, msg.header.stamp.nanosec = step, k + 1
        pub.publish(msg)
        if k % 10 == 9:
            delay = t0 + (k + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return n


def throughput(node, workdir: Path, seconds: float, rates: list[float]) -> None:
    """(b) one topic at stepped rates; sustained = highest step recorded without loss."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu
    msg = _messages()['imu']
    out = workdir / 'throughput'
    proc = _recorder(out, '/bench/fast')
    pub = node.create_publisher(Imu, '/bench/fast', QoSProfile(
        depth=20_000, reliability=ReliabilityPolicy.RELIABLE))
    _wait_matched(node, [pub])
    sent, cpu = {}, {}
    for step, rate in enumerate(rates, start=1):
        c0 = _cpu_s(proc.pid)
        sent[step] = (rate, _paced(pub, msg, rate, seconds, step))
        pub.wait_for_all_acked()
        time.sleep(0.3)
        cpu[step] = _cpu_s(proc.pid) - c0
    time.sleep(0.5)
    _stop(proc)
    got: dict[int, list[int]] = {}
    from aerial_manipulator.bag.reader import open_bag
    with open_bag(out) as reader:
        for _, t_ns, data in reader.messages():
            got.setdefault(_step_of(data), []).append(t_ns)
    base = _rosbags_writer_rate(serialize_message(msg), 200_000, workdir)
    print(f'(b) one reliable topic (sensor_msgs/Imu, {len(serialize_message(msg))} B), '
          f'{seconds:g} s per rate step; rosbags Writer alone: {base:.0f} msg/s')
    sustained = 0.0
    for step, (rate, n) in sent.items():
        stamps = np.array(got.get(step, [0]), dtype=float)
        achieved = (len(stamps) - 1) / max(1e-9, (stamps[-1] - stamps[0]) * 1e-9)
        recorded = len(got.get(step, []))
        if recorded == n:
            sustained = max(sustained, achieved)
        per_msg_us = 1e6 * cpu[step] / max(1, recorded)
        print(f'    offered {rate:6.0f} msg/s: published {n:6d} recorded {recorded:6d} '
              f'lost {n - recorded:5d}; bag shows {achieved:6.0f} msg/s; recorder CPU '
              f'{per_msg_us:5.1f} us/msg (= {1e6 / per_msg_us:6.0f} msg/s per core)')
    print(f'    sustained without loss: {sustained:.0f} msg/s (the bag rate of the fastest '
          f'lossless step); ratio to rosbags Writer {sustained / base:.3f}')


def _step_of(data: bytes) -> int:
    """The rate step a message belongs to: its header.stamp.sec (first 4 CDR bytes after
    the encapsulation header, little-endian)."""
    return int.from_bytes(data[4:8], 'little')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='bench_bag', description=__doc__.split('\n')[0])
    p.add_argument('--seconds', type=float, default=10.0, help='soak length, s (README: 60)')
    p.add_argument('--step-seconds', type=float, default=2.0,
                   help='length of each throughput rate step, s')
    p.add_argument('--rates', type=float, nargs='+', default=[10e3, 20e3, 30e3, 40e3],
                   help='offered rates of the throughput steps, msg/s')
    opts = p.parse_args(argv)
    import rclpy
    from rclpy.node import Node
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from aerial_manipulator.dds import apply_dds_defaults
    apply_dds_defaults()
    rclpy.init()
    workdir = Path(tempfile.mkdtemp(prefix='bench_bag_'))
    try:
        node = Node('bench_bag')
        soak(node, workdir, opts.seconds)
        throughput(node, workdir, opts.step_seconds, opts.rates)
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

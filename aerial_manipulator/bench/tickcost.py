"""Benchmark: on what one control-path node spends its CPU per tick behind a real-clock vehicle.

:mod:`.realclock` measures how much CPU each node costs; this splits one node's cost by
phase. The node runs in this process on :class:`PhaseTimedExecutor` (the nodes' own
:class:`~aerial_manipulator.runtime.executor.LeanExecutor`, timed), behind realclock's
vehicle (a plain rclpy process: wall-clock stamps, ±30 % period jitter, 5 ms gaps), with a
reader of the node's answer in a process of its own (the vehicle's bridge is one: a
publisher with no reader costs next to nothing) and realclock's bare rclpy echo beside it,
all over the same window.

Per tick (CPU time over the window / the ``imu`` samples the node took in it):

* the spinning thread (``time.thread_time_ns`` around each part of a ``spin_once``):
  ``wait`` (inside ``rcl_wait``), ``fill`` (refilling the wait set), ``take`` (rcl takes,
  the empty one that ends each subscription's queue included), ``callbacks`` (the node's
  subscription callbacks, their own and what they call), of which ``publish`` (the node's
  publishers), and ``executor`` (the rest of ``spin_once``: dispatch, bookkeeping);
* the process' other threads (Fast DDS' receive and event threads), from /proc/self/task;
* the echo's whole process, from /proc: the floor of an rclpy node on the same host, then.

Then the callbacks' CPU per topic, and the median and p99 of the spinning thread's CPU per
``spin_once``. The instrumentation's own cost (two clock reads around each timed part) is in
the figures; it is small against the parts (0.1–0.2 µs a read).

``python -m aerial_manipulator.bench.tickcost [--node l1_node] [--rate 500] [--seconds 10]``
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from aerial_manipulator.runtime.executor import LeanExecutor

#: Node → (its class, as module:attribute; the answer topic; the answer's reliability).
NODES = {
    'l1_node': ('aerial_manipulator.nodes.l1_node:L1Node', 'control/l1', 'reliable'),
    'feedforward_node': ('aerial_manipulator.nodes.feedforward_node:FeedforwardNode',
                         'control/feedforward', 'reliable'),
    'accel_estimator_node': ('aerial_manipulator.nodes.accel_estimator_node:'
                             'AccelEstimatorNode', 'angular_acceleration', 'best_effort'),
}
PHASES = ('wait', 'fill', 'take', 'callbacks', 'executor')
WARMUP_S = 3.0


class _TimedWaitSet:
    """A WaitSet whose ``wait`` is timed (into ``wait``); everything else is the real one's."""

    def __init__(self, real, cpu: dict) -> None:
        self._real, self._cpu = real, cpu

    def __getattr__(self, name):
        return getattr(self._real, name)

    def wait(self, timeout_ns: int):
        t0 = time.thread_time_ns()
        try:
            return self._real.wait(timeout_ns)
        finally:
            self._cpu['wait'] += time.thread_time_ns() - t0


class PhaseTimedExecutor(LeanExecutor):
    """LeanExecutor that adds the spinning thread's CPU time (ns) per phase into
    :attr:`cpu` (keys :data:`PHASES`, ``spin``, ``publish``, ``topic.<name>``), counts
    takes in :attr:`counts` (``takes``, ``empty_takes``; ``topic.<name>``: messages taken
    into its callback) and keeps each ``spin_once``'s CPU in :attr:`spins` while
    :attr:`recording`."""

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self.cpu: dict[str, int] = dict.fromkeys((*PHASES, 'spin', 'publish'), 0)
        self.counts = {'takes': 0, 'empty_takes': 0}
        self.spins: list[int] = []
        self.recording = True
        self._topics: dict[int, str] = {}

    def time_publishers(self, node) -> None:
        """Time every ``publish`` of ``node``'s publishers (into ``publish``)."""
        for pub in node.publishers:
            real = pub.publish

            def timed(msg, _real=real) -> None:
                t0 = time.thread_time_ns()
                try:
                    _real(msg)
                finally:
                    self.cpu['publish'] += time.thread_time_ns() - t0
            pub.publish = timed

    def reset(self) -> None:
        for k in self.cpu:
            self.cpu[k] = 0
        for k in self.counts:
            self.counts[k] = 0
        self.spins.clear()

    def samples(self, topic: str) -> int:
        """Messages of ``topic`` taken into its callback since the last :meth:`reset`."""
        return self.counts.get(f'topic.{topic}', 0)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        t0 = time.thread_time_ns()
        try:
            super().spin_once(timeout_sec)
        finally:
            spent = time.thread_time_ns() - t0
            self.cpu['spin'] += spent
            if self.recording:
                self.spins.append(spent)
            # the executor's own share: what no timed part took
            self.cpu['executor'] = self.cpu['spin'] - sum(self.cpu[p] for p in PHASES[:4])

    def _current_plan(self, nodes):
        plan = super()._current_plan(nodes)
        if not isinstance(plan.wait_set, _TimedWaitSet):
            plan.wait_set = _TimedWaitSet(plan.wait_set, self.cpu)
            fill = plan.fill

            def timed_fill(with_services, _fill=fill) -> None:
                t0 = time.thread_time_ns()
                try:
                    _fill(with_services)
                finally:
                    self.cpu['fill'] += time.thread_time_ns() - t0
            plan.fill = timed_fill
        return plan

    def _topic(self, sub) -> str:
        name = self._topics.get(id(sub))
        if name is None:
            try:
                name = sub.topic_name.lstrip('/')
            except Exception:   # destroyed by a callback earlier in this pass
                name = '?'
            self._topics[id(sub)] = name
        return name

    def _take_all(self, sub) -> bool:
        """LeanExecutor's, timed: each take apart from the callback it feeds."""
        message_only = sub._callback_type is sub.CallbackType.MessageOnly
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        cpu, counts, topic = self.cpu, self.counts, self._topic(sub)
        for n in range(50):
            t0 = time.thread_time_ns()
            taken = handle.take_message(msg_type, raw)
            t1 = time.thread_time_ns()
            cpu['take'] += t1 - t0
            counts['takes'] += 1
            if taken is None:
                counts['empty_takes'] += 1
                return n > 0
            if message_only:
                self._run(sub.callback, taken[0])
            else:
                self._run(sub.callback, *taken)
            spent = time.thread_time_ns() - t1
            cpu['callbacks'] += spent
            key = f'topic.{topic}'
            cpu[key] = cpu.get(key, 0) + spent
            counts[key] = counts.get(key, 0) + 1
        return True


def _thread_cpu_ns(exclude: int) -> int:
    """CPU time (ns) of this process' threads other than native id ``exclude``."""
    total, tick = 0, os.sysconf('SC_CLK_TCK')
    for tid in os.listdir('/proc/self/task'):
        if int(tid) == exclude:
            continue
        try:
            with open(f'/proc/self/task/{tid}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
        except OSError:   # the thread ended
            continue
        total += int(fields[11]) + int(fields[12])
    return total * 1_000_000_000 // tick


def run_reader(topic: str, reliability: str) -> int:
    """A plain rclpy process that takes every sample of ``topic`` and does nothing with it."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import AccelStamped, WrenchStamped
    rclpy.init()
    node = rclpy.create_node('bench_reader')
    rel = (ReliabilityPolicy.RELIABLE if reliability == 'reliable'
           else ReliabilityPolicy.BEST_EFFORT)
    msg_type = AccelStamped if topic == 'angular_acceleration' else WrenchStamped
    node.create_subscription(msg_type, topic, lambda data: None,
                             QoSProfile(depth=10, reliability=rel), raw=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, Exception):
        pass
    rclpy.try_shutdown()
    return 0


def _load(path: str):
    module, attr = path.split(':')
    return getattr(__import__(module, fromlist=[attr]), attr)


def measure(node_name: str, rate_hz: float, seconds: float, log_dir: Path) -> dict:
    """One window (module doc); returns the figures as a dict."""
    import rclpy
    from aerial_manipulator.bench.realclock import _cpu_s
    cls, topic, reliability = NODES[node_name]
    realclock = [sys.executable, '-m', 'aerial_manipulator.bench.realclock']
    kids = {}
    reader = [sys.executable, '-m', 'aerial_manipulator.bench.tickcost', '--reader']
    for role, argv in (('reader', reader + [topic, reliability]),
                       ('echo', realclock + ['--echo'])):
        log = open(log_dir / f'{role}.log', 'wb')  # noqa: SIM115 - the child's
        kids[role] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
    rclpy.init()
    try:
        node = _load(cls)()
        ex = PhaseTimedExecutor()
        ex.add_node(node)
        ex.time_publishers(node)
        log = open(log_dir / 'vehicle.log', 'wb')  # noqa: SIM115 - the child's
        kids['vehicle'] = subprocess.Popen(
            realclock + ['--vehicle', '--rate', str(rate_hz), '--seconds',
                         str(seconds + WARMUP_S + 3.0)],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        log.close()
        main_tid = threading.get_native_id()
        ex.recording = False
        first = None
        while kids['vehicle'].poll() is None:
            ex.spin_once(timeout_sec=0.05)
            if first is None and ex.samples('imu'):
                first = time.monotonic()
            if first is not None and time.monotonic() - first > WARMUP_S:
                break
        else:
            raise RuntimeError(f'the vehicle stopped before {node_name} took its first imu '
                               f'sample (logs in {log_dir})')
        if not any(p.get_subscription_count() for p in node.publishers
                   if p.topic_name.lstrip('/') == topic):
            raise RuntimeError(f'the reader of {topic} did not match within the warm-up '
                               f'(logs in {log_dir})')
        ex.reset()
        ex.recording = True
        t0, other0, echo0 = time.monotonic(), _thread_cpu_ns(main_tid), _cpu_s(kids['echo'].pid)
        while time.monotonic() - t0 < seconds:
            if kids['vehicle'].poll() is not None:
                raise RuntimeError(f'the vehicle stopped inside the window (logs in {log_dir})')
            ex.spin_once(timeout_sec=0.05)
        window = time.monotonic() - t0
        other = _thread_cpu_ns(main_tid) - other0
        echo = _cpu_s(kids['echo'].pid) - echo0
        ticks = ex.samples('imu')
        readers = sum(p.get_subscription_count() for p in node.publishers
                      if p.topic_name.lstrip('/') == topic)
        cpu, spins = dict(ex.cpu), np.array(ex.spins, dtype=float)
        counts = dict(ex.counts)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        for k in kids.values():
            k.terminate()
            try:
                k.wait(timeout=10)
            except subprocess.TimeoutExpired:
                k.kill()
                k.wait()
    return {'node': node_name, 'rate_hz': rate_hz, 'window_s': window, 'ticks': ticks,
            'cpu_ns': cpu, 'other_threads_ns': other, 'echo_ns': int(echo * 1e9),
            'counts': counts, 'spins_ns': spins, 'answer': topic, 'readers': readers}


def report(r: dict) -> list[str]:
    """The window's figures as markdown (module doc)."""
    ticks = max(r['ticks'], 1)
    cpu = r['cpu_ns']
    per_tick = lambda ns: ns / ticks / 1e3   # noqa: E731 - µs per tick
    pct = lambda ns: 100.0 * ns / (r['window_s'] * 1e9)   # noqa: E731 - % of one core
    node_total = cpu['spin'] + r['other_threads_ns']
    rows = [f"### {r['node']} at {r['rate_hz']:g} Hz: {r['ticks']} ticks in "
            f"{r['window_s']:.1f} s; the process {pct(node_total):.1f} % of a core, the echo "
            f"{pct(r['echo_ns']):.1f} % ({node_total / max(r['echo_ns'], 1):.2f} × the echo); "
            f"{r['answer']}: {r['readers']} reader(s)",
            '', '| part | µs per tick | % of one core | share of the process |',
            '|---|---:|---:|---:|']
    parts = [(p, cpu[p]) for p in PHASES]
    parts.insert(4, ('  of which publish', cpu['publish']))
    parts.append(('other threads (Fast DDS)', r['other_threads_ns']))
    for name, ns in parts:
        rows.append(f'| {name} | {per_tick(ns):.1f} | {pct(ns):.1f} | '
                    f'{100.0 * ns / max(node_total, 1):.0f} % |')
    rows.append(f"| the echo's process | {per_tick(r['echo_ns']):.1f} | "
                f"{pct(r['echo_ns']):.1f} | |")
    rows.append('')
    topics = sorted((k[6:], v) for k, v in cpu.items() if k.startswith('topic.') and v)
    rows.append('callbacks by topic, µs per tick: ' + ', '.join(
        f'{t} {per_tick(v):.1f}' for t, v in topics))
    n = r['counts']
    spins = r['spins_ns'] / 1e3
    rows.append(f"takes per tick {n['takes'] / ticks:.2f} (empty {n['empty_takes'] / ticks:.2f});"
                f" spin_once per tick {spins.size / ticks:.2f}, its CPU median "
                f'{np.median(spins):.1f} µs, p99 {np.percentile(spins, 99):.1f} µs'
                if spins.size else 'no spin_once in the window')
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench.tickcost', description=__doc__.split('\n')[0])
    ap.add_argument('--node', choices=sorted(NODES), default='l1_node')
    ap.add_argument('--rate', type=float, default=500.0)
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--reader', nargs=2, metavar=('TOPIC', 'RELIABILITY'),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.reader:
        return run_reader(*args.reader)
    if args.rate <= 0 or args.seconds <= 0:
        ap.error(f'--rate and --seconds must be > 0, got {args.rate:g} and {args.seconds:g}')
    from aerial_manipulator.dds import apply_dds_defaults
    from aerial_manipulator.harness.procs import reserved_domain
    apply_dds_defaults()
    with reserved_domain(), tempfile.TemporaryDirectory(prefix='bench_tickcost_') as tmp:
        print('\n'.join(report(measure(args.node, args.rate, args.seconds, Path(tmp)))),
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

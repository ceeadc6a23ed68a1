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
  subscription callbacks, their own work and what they call), of which ``publish`` (the
  node's publishing from them), ``other_callbacks`` (timers: ``/diagnostics``, the matcher's
  timeouts, the follow checks; QoS events) and ``executor`` (the rest of ``spin_once``:
  dispatch, the plan, the rare parameter request, and the instrument's bookkeeping);
* the same thread outside ``spin_once`` (this benchmark's loop);
* the process' other threads (Fast DDS' receive and event threads), from
  /proc/self/task/*/schedstat;
* the echo's whole process, from /proc: the floor of an rclpy node on the same host, then.

The parts add up to the process. Then the subscription callbacks' CPU per topic, and the
median and p99 of the spinning thread's CPU per ``spin_once``. The instrumentation's own
cost (two clock reads around each timed part, ~0.1–0.2 µs a read) is in the figures.

``python -m aerial_manipulator.bench.tickcost [--node l1_node] [--rate 500] [--seconds 10]``
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from aerial_manipulator.runtime.executor import MAX_TAKES, LeanExecutor

#: Node → (its class, as module:attribute; the answer topic; the answer's reliability).
NODES = {
    'l1_node': ('aerial_manipulator.nodes.l1_node:L1Node', 'control/l1', 'reliable'),
    'feedforward_node': ('aerial_manipulator.nodes.feedforward_node:FeedforwardNode',
                         'control/feedforward', 'reliable'),
    'accel_estimator_node': ('aerial_manipulator.nodes.accel_estimator_node:'
                             'AccelEstimatorNode', 'angular_acceleration', 'best_effort'),
}
#: The spinning thread's parts of a ``spin_once`` (module doc), in report order.
PHASES = ('wait', 'fill', 'take', 'callbacks', 'other_callbacks', 'executor')
WARMUP_S = 3.0


def _timed(cpu: dict, key: str, fn, *args):
    """``fn(*args)``, its thread CPU time (ns) added to ``cpu[key]``, raise or return."""
    t0 = time.thread_time_ns()
    try:
        return fn(*args)
    finally:
        cpu[key] += time.thread_time_ns() - t0


class _TimedWaitSet:
    """A WaitSet whose ``wait`` is timed (into ``cpu['wait']``) and counted (``waits``);
    everything else is the real one's."""

    def __init__(self, real, cpu: dict, counts: dict) -> None:
        self._real, self._cpu, self._counts = real, cpu, counts

    def __getattr__(self, name):
        return getattr(self._real, name)

    def wait(self, timeout_ns: int):
        self._counts['waits'] += 1
        return _timed(self._cpu, 'wait', self._real.wait, timeout_ns)


class PhaseTimedExecutor(LeanExecutor):
    """LeanExecutor that adds the spinning thread's CPU time (ns) per phase into
    :attr:`cpu` (keys :data:`PHASES`; ``spin``, the whole of every ``spin_once``;
    ``publish``, the node's publishing inside its subscription callbacks; ``topic.<name>``,
    each topic's callbacks), counts in :attr:`counts` (``takes``, ``empty_takes``, ``waits``,
    ``fallback_spins``: a ``spin_once`` that went to rclpy's own implementation, untimed;
    ``topic.<name>``: messages taken into its callback) and keeps each ``spin_once``'s CPU in
    :attr:`spins` while :attr:`recording`.

    ``other_callbacks`` are the timers', guard conditions' and QoS events' (``/diagnostics``,
    the nodes' follow and matcher timers); ``executor`` is what no timed part took: dispatch,
    the plan, the services' rare requests and this class' own bookkeeping."""

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self.cpu: dict[str, int] = dict.fromkeys((*PHASES, 'spin', 'publish'), 0)
        self.counts = dict.fromkeys(('takes', 'empty_takes', 'waits', 'fallback_spins'), 0)
        self.spins: list[int] = []
        self.recording = True
        self._topics: dict = {}          # subscription → its topic (one read per entity)
        self._in_subscription = False    # a subscription's callback is running

    def time_publishers(self, node) -> None:
        """Time every ``publish`` of ``node``'s publishers made inside a subscription
        callback (into ``publish``)."""
        for pub in node.publishers:
            real = pub.publish

            def timed(msg, _real=real) -> None:
                if self._in_subscription:
                    _timed(self.cpu, 'publish', _real, msg)
                else:
                    _real(msg)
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
        waits = self.counts['waits']
        t0 = time.thread_time_ns()
        try:
            super().spin_once(timeout_sec)
        finally:
            spent = time.thread_time_ns() - t0
            self.cpu['spin'] += spent
            if self.recording:
                self.spins.append(spent)
            if self.counts['waits'] == waits and not self._is_shutdown:
                self.counts['fallback_spins'] += 1
            self.cpu['executor'] = self.cpu['spin'] - sum(self.cpu[p] for p in PHASES[:-1])

    def _current_plan(self, nodes):
        plan = super()._current_plan(nodes)
        if not isinstance(plan.wait_set, _TimedWaitSet):
            plan.wait_set = _TimedWaitSet(plan.wait_set, self.cpu, self.counts)
            fill = plan.fill
            plan.fill = lambda with_services: _timed(self.cpu, 'fill', fill, with_services)
        return plan

    def _topic(self, sub) -> str:
        name = self._topics.get(sub)
        if name is None:
            try:
                name = sub.topic_name.lstrip('/')
            except Exception:   # destroyed by a callback earlier in this pass
                name = '?'
            self._topics[sub] = name
        return name

    def _run(self, callback, *args) -> None:
        """LeanExecutor's, timed: a subscription's callback (from :meth:`_take_all`) into
        ``callbacks``, any other into ``other_callbacks``."""
        t0 = time.thread_time_ns()
        try:
            super()._run(callback, *args)
        finally:
            if not self._in_subscription:
                self.cpu['other_callbacks'] += time.thread_time_ns() - t0

    def _run_waitable(self, waitable) -> None:
        _timed(self.cpu, 'other_callbacks', super()._run_waitable, waitable)

    def _take_all(self, sub) -> bool:
        """LeanExecutor's, timed: each take apart from the callback it feeds."""
        message_only = sub._callback_type is sub.CallbackType.MessageOnly
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        cpu, counts = self.cpu, self.counts
        key = f'topic.{self._topic(sub)}'
        for n in range(MAX_TAKES):
            t0 = time.thread_time_ns()
            taken = handle.take_message(msg_type, raw)
            t1 = time.thread_time_ns()
            cpu['take'] += t1 - t0
            counts['takes'] += 1
            if taken is None:
                counts['empty_takes'] += 1
                return n > 0
            self._in_subscription = True
            try:
                if message_only:
                    self._run(sub.callback, taken[0])
                else:
                    self._run(sub.callback, *taken)
            finally:
                self._in_subscription = False
                spent = time.thread_time_ns() - t1
            cpu['callbacks'] += spent
            cpu[key] = cpu.get(key, 0) + spent
            counts[key] = counts.get(key, 0) + 1
        return True


def _thread_cpu_ns(exclude: int) -> int:
    """CPU time (ns, from schedstat) of this process' threads other than native id
    ``exclude``."""
    total = 0
    for tid in os.listdir('/proc/self/task'):
        if int(tid) == exclude:
            continue
        try:
            with open(f'/proc/self/task/{tid}/schedstat') as f:
                total += int(f.read().split()[0])
        except OSError:   # the thread ended
            continue
    return total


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
    except KeyboardInterrupt:
        pass
    except Exception as exc:   # the parent reads it in reader.log
        print(f'bench.tickcost --reader: {type(exc).__name__}: {exc}', file=sys.stderr)
    rclpy.try_shutdown()
    return 0


def _load(path: str):
    module, attr = path.split(':')
    return getattr(__import__(module, fromlist=[attr]), attr)


def _answer_readers(node, topic: str) -> int:
    return sum(p.get_subscription_count() for p in node.publishers
               if p.topic_name.lstrip('/') == topic)


def _warm_up(ex: PhaseTimedExecutor, node, vehicle, topic: str, log_dir: Path) -> None:
    """Spin until :data:`WARMUP_S` after the first ``imu`` sample, with the answer's reader
    matched; raise RuntimeError (naming ``log_dir``) if the vehicle stops first."""
    ex.recording = False
    first = None
    while vehicle.poll() is None:
        ex.spin_once(timeout_sec=0.05)
        if first is None and ex.samples('imu'):
            first = time.monotonic()
        if first is not None and time.monotonic() - first > WARMUP_S:
            break
    else:
        raise RuntimeError(f'the vehicle stopped before the node took its first imu sample '
                           f'(logs in {log_dir})')
    if not _answer_readers(node, topic):
        raise RuntimeError(f'the reader of {topic} did not match within the warm-up '
                           f'(logs in {log_dir})')
    ex.reset()
    ex.recording = True


def measure(node_name: str, rate_hz: float, seconds: float, log_dir: Path) -> dict:
    """One window (module doc); returns the figures as a dict. Every child is stopped and
    the node destroyed whatever fails; the children's logs are in ``log_dir``."""
    import rclpy
    from aerial_manipulator.bench.realclock import _cpu_s, start_child, stop_children
    cls, topic, reliability = NODES[node_name]
    realclock = [sys.executable, '-m', 'aerial_manipulator.bench.realclock']
    reader = [sys.executable, '-m', 'aerial_manipulator.bench.tickcost', '--reader']
    kids: dict[str, subprocess.Popen] = {}
    node = ex = None
    try:
        kids['reader'] = start_child(reader + [topic, reliability], log_dir / 'reader.log')
        kids['echo'] = start_child(realclock + ['--echo'], log_dir / 'echo.log')
        rclpy.init()
        node = _load(cls)()
        ex = PhaseTimedExecutor()
        ex.add_node(node)
        ex.time_publishers(node)
        kids['vehicle'] = start_child(realclock + ['--vehicle', '--rate', str(rate_hz),
                                                   '--seconds', str(seconds + WARMUP_S + 3.0)],
                                      log_dir / 'vehicle.log')
        main_tid = threading.get_native_id()
        _warm_up(ex, node, kids['vehicle'], topic, log_dir)
        t0, main0 = time.monotonic(), time.thread_time_ns()
        other0, echo0 = _thread_cpu_ns(main_tid), _cpu_s(kids['echo'].pid)
        while time.monotonic() - t0 < seconds:
            if kids['vehicle'].poll() is not None:
                raise RuntimeError(f'the vehicle stopped inside the window (logs in {log_dir})')
            ex.spin_once(timeout_sec=0.05)
        main = time.thread_time_ns() - main0
        window = time.monotonic() - t0
        other = _thread_cpu_ns(main_tid) - other0
        echo = _cpu_s(kids['echo'].pid) - echo0
        return {'node': node_name, 'rate_hz': rate_hz, 'window_s': window,
                'ticks': ex.samples('imu'), 'cpu_ns': dict(ex.cpu), 'main_ns': main,
                'other_threads_ns': other, 'echo_ns': int(echo * 1e9),
                'counts': dict(ex.counts), 'spins_ns': np.array(ex.spins, dtype=float),
                'answer': topic, 'readers': _answer_readers(node, topic)}
    finally:
        if ex is not None:
            ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop_children(kids.values())


#: Report rows: (label, key of the parts in :func:`report`).
_ROWS = (('wait (`rcl_wait`)', 'wait'), ('wait-set refill', 'fill'),
         ('takes (the empty one ending each queue included)', 'take'),
         ('subscription callbacks', 'callbacks'), ('  of which publishing', 'publish'),
         ('timer and event callbacks', 'other_callbacks'),
         ("the executor's rest (dispatch, plan, bookkeeping)", 'executor'),
         ('the benchmark loop outside spin_once', 'loop'),
         ("the process' other threads (Fast DDS)", 'other_threads'))


def report(r: dict) -> list[str]:
    """The window's figures as markdown (module doc): the parts of the process (all but
    ``publishing``, which is inside the subscription callbacks) add up to its total."""
    ticks = max(r['ticks'], 1)
    parts = dict(r['cpu_ns'], loop=r['main_ns'] - r['cpu_ns']['spin'],
                 other_threads=r['other_threads_ns'])
    total = r['main_ns'] + r['other_threads_ns']
    per_tick = lambda ns: ns / ticks / 1e3   # noqa: E731 - µs per tick
    pct = lambda ns: 100.0 * ns / (r['window_s'] * 1e9)   # noqa: E731 - % of one core
    rows = [f"### {r['node']} at {r['rate_hz']:g} Hz: {r['ticks']} ticks in "
            f"{r['window_s']:.1f} s; the process {pct(total):.1f} % of a core, the echo "
            f"{pct(r['echo_ns']):.1f} % ({total / max(r['echo_ns'], 1):.2f} × the echo); "
            f"{r['answer']}: {r['readers']} reader(s)",
            '', '| part | µs per tick | % of one core | share of the process |',
            '|---|---:|---:|---:|']
    for label, key in _ROWS:
        ns = parts[key]
        rows.append(f'| {label} | {per_tick(ns):.1f} | {pct(ns):.1f} | '
                    f'{100.0 * ns / max(total, 1):.0f} % |')
    rows.append(f'| **the process** | **{per_tick(total):.1f}** | **{pct(total):.1f}** | '
                '100 % |')
    rows.append(f"| the echo's process, same window | {per_tick(r['echo_ns']):.1f} | "
                f"{pct(r['echo_ns']):.1f} | |")
    rows.append('')
    topics = sorted((k[6:], v) for k, v in parts.items() if k.startswith('topic.') and v)
    rows.append('subscription callbacks by topic, µs per tick: ' + ', '.join(
        f'{t} {per_tick(v):.1f}' for t, v in topics))
    n = r['counts']
    spins = r['spins_ns'] / 1e3
    rows.append(f"takes per tick {n['takes'] / ticks:.2f} (empty {n['empty_takes'] / ticks:.2f});"
                f" spin_once per tick {spins.size / ticks:.2f}, its CPU median "
                f'{np.median(spins):.1f} µs, p99 {np.percentile(spins, 99):.1f} µs'
                if spins.size else 'no spin_once in the window')
    if n.get('fallback_spins'):
        rows.append(f"{n['fallback_spins']} spin_once went to rclpy's own implementation "
                    '(a task or a service client): their parts are in the executor row')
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
    log_dir = Path(tempfile.mkdtemp(prefix='bench_tickcost_'))
    with reserved_domain():
        try:
            r = measure(args.node, args.rate, args.seconds, log_dir)
        except RuntimeError as exc:   # the logs it names are kept
            print(f'bench.tickcost: {exc}', file=sys.stderr)
            return 1
    shutil.rmtree(log_dir, ignore_errors=True)
    print('\n'.join(report(r)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

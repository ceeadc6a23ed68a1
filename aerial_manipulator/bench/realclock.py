"""Benchmark: the control-path nodes behind a vehicle with a real clock (issue 16).

Measured in one run, on this machine, and printed (nothing asserted):

* a **vehicle** process — plain rclpy, no package code on its path (``--vehicle``): ``imu``
  best-effort; ``control/moment`` (WrenchStamped), ``control/attitude_reference``,
  ``control/rate_integral``, ``control/attitude_integral`` (Vector3Stamped) reliable, all at
  ``--rate`` Hz; ``arm/command`` (JointState) at 100 Hz. Stamps are the wall clock
  (``time.time_ns()``) when the tick is published; ticks are scheduled at k·T plus a uniform
  offset of ±15 % T (so periods vary by ±30 %) and once every ~0.5 s one tick is held 5 ms
  (the next follow in a burst), frame_id ``base_link``, message objects reused;
* ``accel_estimator_node``, ``feedforward_node``, ``l1_node`` as processes with the
  package's config;
* an **echo** process — bare rclpy, ``SingleThreadedExecutor`` (``--echo``): answers every
  ``imu`` with a WrenchStamped on ``bench/echo`` (reliable) carrying its header: the path
  shape vehicle → node → consumer without the node's work;
* this process, the probe: receives every answer (``angular_acceleration``,
  ``control/feedforward``, ``control/l1``, ``bench/echo``) and takes its latency as receive
  wall time minus stamp.

Per node, over the ``--seconds`` after ``WARMUP_S``: CPU per tick (its process' user + system
time from /proc over the window / ticks published), % of one core, answers per second
(distinct stamps answered / window), latency median and p99, and both as ratios to the echo
floor of the same run. Targets (issue 16): at 500 Hz ≥ 499 answers/s per node, latency median
≤ 2.5× and p99 ≤ 4× the echo floor, ≤ 25 % of one core per node; at 100 Hz the same ratios.

Each run also prints how busy the host was over the window (all processes, % of the whole
machine, from /proc/stat), the share of it the benchmark's own processes took (the nodes,
the echo, the vehicle and the probe, from /proc/<pid>/stat), the CPU time the hypervisor
took from this guest (steal) and the vehicle's and the probe's own cost (% of one core: the
instrument's share, which a real vehicle on its own processor does not take from the
ground's cores): on a shared host the same node costs more CPU per tick when the host is
contended (cold caches, preemption), the echo floor alike; then each target is checked
and the run says which are met. ``--repeat N`` runs N windows per rate and ends with each node's median and range of
CPU over them and how many runs met every target.

First, per core (L1, complementary filter, feedforward with its servo estimator): the time
per update on an exact 2 ms grid and on jittered stamps, same run (``--core``: only that).

``--nodes`` runs only the nodes named (the others' processes are not started): the cost of
one node on a host not also running the other two.

``python -m aerial_manipulator.bench.realclock [--rate 500 100] [--seconds 20] [--repeat 1]
[--nodes NODE ...] [--core]``
"""
from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NODES = ('accel_estimator_node', 'feedforward_node', 'l1_node')
ANSWERS = {'angular_acceleration': 'accel_estimator_node',
           'control/feedforward': 'feedforward_node', 'control/l1': 'l1_node',
           'bench/echo': 'echo'}
VEHICLE_TOPICS = ('imu', 'control/moment', 'control/attitude_reference',
                  'control/rate_integral', 'control/attitude_integral', 'arm/command')
WARMUP_S = 3.0
#: Targets of issue 16: answers/s at 500 Hz, latency median and p99 as multiples of the echo
#: floor, % of one core per node (at 500 Hz).
MIN_ANSWERS_500, MEDIAN_RATIO, P99_RATIO, MAX_CORE_PCT = 499.0, 2.5, 4.0, 25.0
GAP_EVERY_S, GAP_S, JITTER = 0.5, 0.005, 0.15
COMMAND_HZ = 100.0


# ------------------------------------------------------------------ the vehicle (plain rclpy)

def run_vehicle(rate_hz: float, seconds: float, seed: int = 0) -> int:
    """Publish the vehicle's topics with wall-clock stamps (module doc) for ``seconds``."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped, WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState
    rclpy.init()
    node = rclpy.create_node('bench_vehicle')
    best, rel = (QoSProfile(depth=10, reliability=r) for r in
                 (ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE))
    imu, moment, cmd = Imu(), WrenchStamped(), JointState()
    vecs = [Vector3Stamped() for _ in range(3)]
    pubs = [node.create_publisher(Imu, 'imu', best),
            node.create_publisher(WrenchStamped, 'control/moment', rel)]
    vec_pubs = [node.create_publisher(Vector3Stamped, t, rel) for t in VEHICLE_TOPICS[2:5]]
    cmd_pub = node.create_publisher(JointState, 'arm/command', rel)
    for m in (imu, moment, cmd, *vecs):
        m.header.frame_id = 'base_link'
    cmd.name = ['joint1', 'joint2']
    imu.orientation.w = 1.0
    imu.linear_acceleration.z = 9.81
    rng = np.random.default_rng(seed)
    period = 1.0 / rate_hz
    t0 = time.monotonic() + 2.0               # discovery before the first tick
    next_cmd, next_gap, k = 0.0, GAP_EVERY_S, 0
    while time.monotonic() - t0 < seconds and rclpy.ok():
        due = t0 + k * period + rng.uniform(-JITTER, JITTER) * period
        if k * period >= next_gap:
            due += GAP_S
            next_gap += GAP_EVERY_S
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        now = time.time_ns()
        sec, nsec = divmod(now, 1_000_000_000)
        s = k * period
        pitch = 0.05 * np.sin(2.0 * np.pi * 0.5 * s)
        imu.orientation.y, imu.orientation.w = np.sin(pitch / 2.0), np.cos(pitch / 2.0)
        imu.angular_velocity.y = 0.05 * np.pi * np.cos(2.0 * np.pi * 0.5 * s)
        moment.wrench.torque.y = 1e-3 * np.sin(s)
        vecs[0].vector.y = pitch
        vecs[1].vector.y = 1e-3 * s
        vecs[2].vector.y = 1e-4 * s
        for m in (imu, moment, *vecs):
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        pubs[0].publish(imu)
        pubs[1].publish(moment)
        for p, m in zip(vec_pubs, vecs):
            p.publish(m)
        if s >= next_cmd:
            cmd.header.stamp.sec, cmd.header.stamp.nanosec = sec, nsec
            cmd.position = [0.3 * np.sin(s), 0.0]
            cmd_pub.publish(cmd)
            next_cmd += 1.0 / COMMAND_HZ
        k += 1
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_echo() -> int:
    """Answer every ``imu`` with its header on ``bench/echo`` (bare rclpy)."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('bench_echo')
    pub = node.create_publisher(WrenchStamped, 'bench/echo',
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    out = WrenchStamped()

    def on_imu(msg: Imu) -> None:
        out.header = msg.header
        pub.publish(out)
    node.create_subscription(Imu, 'imu', on_imu, QoSProfile(
        depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, Exception):
        pass
    rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------ the probe

def _cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid``, s (/proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _host_jiffies() -> tuple[int, int, int]:
    """(busy, steal, total) jiffies of the whole machine since boot (/proc/stat, 'cpu')."""
    with open('/proc/stat') as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)      # idle + iowait
    steal = v[7] if len(v) > 7 else 0
    total = sum(v[:8])                             # guest time is already in user
    return total - idle - steal, steal, total


def _stamp_ns(data: bytes) -> int:
    sec, nsec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nsec


def _measured(r: dict) -> list[str]:
    """The nodes run ``r`` measured (``--nodes``), in :data:`NODES` order."""
    return [n for n in NODES if n in r]


def _probe(seconds: float, pids: dict[str, int], vehicle) -> dict:
    """Receive the answers until the vehicle stops; the window's figures per answer topic."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import AccelStamped, WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from aerial_manipulator.runtime.executor import LeanExecutor
    rclpy.init()
    node = rclpy.create_node('bench_probe')
    rx: dict[str, list[tuple[int, int]]] = {t: [] for t in (*ANSWERS, 'imu')}
    types = {'angular_acceleration': AccelStamped, 'imu': Imu}
    best_effort = ('imu', 'angular_acceleration')   # the sensor streams (DESIGN.md)

    def keep(topic):
        return lambda data: rx[topic].append((time.time_ns(), _stamp_ns(data)))
    for topic in rx:
        rel = ReliabilityPolicy.BEST_EFFORT if topic in best_effort else ReliabilityPolicy.RELIABLE
        node.create_subscription(types.get(topic, WrenchStamped), topic, keep(topic),
                                 QoSProfile(depth=50, reliability=rel), raw=True)
    diag: dict[str, dict[str, str]] = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            who = st.name.rsplit('/', 1)[-1]
            diag[who] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    ex = LeanExecutor()   # the instrument: rclpy's own executor fell behind 2500 messages/s
    ex.add_node(node)
    start_ns = end_ns = None
    cpu0 = cpu1 = None
    while vehicle.poll() is None:
        ex.spin_once(timeout_sec=0.05)
        if start_ns is None and rx['imu'] and (time.time_ns() - rx['imu'][0][0]) > WARMUP_S * 1e9:
            start_ns, cpu0 = time.time_ns(), {n: _cpu_s(p) for n, p in pids.items()}
            host0 = _host_jiffies()
        if start_ns is not None and end_ns is None and time.time_ns() - start_ns > seconds * 1e9:
            end_ns, cpu1 = time.time_ns(), {n: _cpu_s(p) for n, p in pids.items()}
            host1 = _host_jiffies()
    if end_ns is None:
        raise RuntimeError('the vehicle stopped before the window closed')
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:          # answers still in flight at the window's end
        ex.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    ticks = {s for r, s in rx['imu'] if start_ns <= s < end_ns}
    window = (end_ns - start_ns) * 1e-9
    busy, steal, total = (b - a for a, b in zip(host0, host1))
    ours = sum(cpu1[n] - cpu0[n] for n in pids)
    out = {'ticks': len(ticks), 'window_s': window, 'diagnostics': diag,
           'host_busy_pct': 100.0 * busy / max(total, 1),
           'host_steal_pct': 100.0 * steal / max(total, 1),
           # the benchmark's processes (nodes, echo, vehicle, this probe), % of the machine
           'bench_pct': 100.0 * ours / (window * (os.cpu_count() or 1)),
           # the instrument itself, % of one core: what a real vehicle does not cost the host
           'instrument_pct': {n: 100.0 * (cpu1[n] - cpu0[n]) / window
                              for n in ('vehicle', 'probe') if n in pids}}
    for topic, who in ANSWERS.items():
        if who not in pids:
            continue
        lat = np.array([(r - s) * 1e-6 for r, s in rx[topic] if s in ticks])
        answered = len({s for _, s in rx[topic] if s in ticks})
        cpu = cpu1[who] - cpu0[who]
        out[who] = {'answers_per_s': answered / window, 'answered': answered,
                    'median_ms': float(np.median(lat)) if lat.size else float('nan'),
                    'p99_ms': float(np.percentile(lat, 99)) if lat.size else float('nan'),
                    'cpu_ms_per_tick': 1e3 * cpu / max(len(ticks), 1),
                    'core_pct': 100.0 * cpu / window}
    return out


def start_child(argv: list[str], log_path: Path) -> subprocess.Popen:
    """Start one of the benchmark's own processes (vehicle, echo, reader) in its own session,
    its output into ``log_path``."""
    with open(log_path, 'wb') as log:   # the child keeps its own descriptor
        return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def stop_children(kids) -> None:
    """SIGTERM each of ``kids``, SIGKILL one still there after 10 s (stuck in rclpy's
    shutdown: the window is in by then)."""
    for k in kids:
        k.terminate()
        try:
            k.wait(timeout=10)
        except subprocess.TimeoutExpired:
            k.kill()
            k.wait()


def run_rate(rate_hz: float, seconds: float, log_dir: Path, nodes=NODES) -> dict:
    """One measurement at ``rate_hz`` (module doc) of ``nodes`` (a subset of
    :data:`NODES`)."""
    from aerial_manipulator.harness.procs import ProcessGroup
    me = [sys.executable, os.path.abspath(__file__)]
    with ProcessGroup(log_dir) as group:
        for name in nodes:
            group.start(name)
        kids = {}
        try:
            for role, args in (('echo', ['--echo']),
                               ('vehicle', ['--vehicle', '--rate', str(rate_hz), '--seconds',
                                            str(seconds + WARMUP_S + 3.0)])):
                kids[role] = start_child(me + args, log_dir / f'{role}.log')
            pids = {p.name: p.popen.pid for p in group.procs}
            pids['echo'] = kids['echo'].pid
            pids['vehicle'] = kids['vehicle'].pid
            pids['probe'] = os.getpid()
            result = _probe(seconds, pids, kids['vehicle'])
            group.check_alive()
        finally:
            stop_children(kids.values())
    return result


def core_cost(n: int = 5000, seed: int = 0) -> list[str]:
    """Per-update time (µs, perf_counter around each call) of the control path's stateful
    cores on 500 Hz stamps on an exact 2 ms grid and with ±30 % jitter, same run: the cost
    must not depend on the stamps (item 1 of the issue)."""
    from aerial_manipulator.control.feedforward import TorqueFeedforward
    from aerial_manipulator.control.l1 import L1Augmentation
    from aerial_manipulator.estimation.angular_acceleration import AngularAccelerationFilter
    from aerial_manipulator.vehicle_config import load_vehicle_config
    cfg = load_vehicle_config()
    rng = np.random.default_rng(seed)
    grids = {'exact grid': np.full(n, 0.002), 'jittered ±30 %': 0.002 * rng.uniform(0.7, 1.3, n)}
    cores = {
        'L1Augmentation.update': lambda: (L1Augmentation.from_config(cfg), lambda c, dt: c.update(
            np.zeros((3, 4)), np.zeros(3), dt)),
        'AngularAccelerationFilter.update': lambda: (AngularAccelerationFilter.from_config(cfg),
                                                     lambda c, dt: c.update(np.zeros(3),
                                                                            np.zeros(3), dt)),
        'TorqueFeedforward.update': lambda: (TorqueFeedforward(cfg), lambda c, dt: c.update(
            (0.3, 0.0), 0.0, 0.0, 0.0, dt)),
    }
    rows = ['| core | stamps | median (µs) | p99 (µs) | median / exact grid |',
            '|---|---|---:|---:|---:|']
    for name, make in cores.items():
        base = None
        for label, dts in grids.items():
            core, step = make()
            us = np.empty(n)
            for i, dt in enumerate(dts):
                t = time.perf_counter()
                step(core, dt)
                us[i] = (time.perf_counter() - t) * 1e6
            med = float(np.median(us[n // 10:]))
            base = base or med
            rows.append(f'| {name} | {label} | {med:.1f} | '
                        f'{np.percentile(us[n // 10:], 99):.1f} | {med / base:.2f} |')
    return rows


def missed_targets(rate_hz: float, r: dict) -> list[str]:
    """The issue's targets (module doc) that run ``r`` at ``rate_hz`` misses, each named with
    its figure; answers and CPU are targets at 500 Hz, the latency ratios at every rate."""
    echo, out = r['echo'], []
    for who in _measured(r):
        n = r[who]
        if rate_hz == 500.0 and n['answers_per_s'] < MIN_ANSWERS_500:
            out.append(f"{who} answers {n['answers_per_s']:.1f}/s < {MIN_ANSWERS_500:g}")
        if not n['median_ms'] <= MEDIAN_RATIO * echo['median_ms']:
            out.append(f"{who} median {n['median_ms'] / echo['median_ms']:.2f} x echo > "
                       f"{MEDIAN_RATIO:g}")
        if not n['p99_ms'] <= P99_RATIO * echo['p99_ms']:
            out.append(f"{who} p99 {n['p99_ms'] / echo['p99_ms']:.2f} x echo > {P99_RATIO:g}")
        if rate_hz == 500.0 and n['core_pct'] > MAX_CORE_PCT:
            out.append(f"{who} {n['core_pct']:.1f} % of a core > {MAX_CORE_PCT:g}")
    return out


def _table(rate_hz: float, r: dict) -> list[str]:
    echo = r['echo']
    missed = missed_targets(rate_hz, r)
    rows = [f"### {rate_hz:g} Hz: {r['ticks']} ticks in {r['window_s']:.1f} s "
            f"({r['ticks'] / r['window_s']:.1f}/s); echo floor median {echo['median_ms']:.2f} ms,"
            f" p99 {echo['p99_ms']:.2f} ms; host {r['host_busy_pct']:.0f} % busy (this "
            f"benchmark's processes {r['bench_pct']:.0f} %), steal {r['host_steal_pct']:.0f} %"
            + ''.join(f"; {who} {pct:.0f} % of a core"
                      for who, pct in r.get('instrument_pct', {}).items()),
            '',
            'targets: ' + ('all met' if not missed else 'missed: ' + '; '.join(missed)), '',
            '| node | CPU per tick (ms) | % of one core | answers/s | latency median (ms) | '
            'p99 (ms) | median / echo | p99 / echo |', '|---|---:|---:|---:|---:|---:|---:|---:|']
    for who in (*_measured(r), 'echo'):
        n = r[who]
        rows.append(f"| {who} | {n['cpu_ms_per_tick']:.3f} | {n['core_pct']:.1f} | "
                    f"{n['answers_per_s']:.1f} | {n['median_ms']:.2f} | {n['p99_ms']:.2f} | "
                    f"{n['median_ms'] / echo['median_ms']:.2f} | "
                    f"{n['p99_ms'] / echo['p99_ms']:.2f} |")
    rows.append('')
    for who in _measured(r):
        d = next((v for k, v in r['diagnostics'].items() if who in k), {})
        ev = {k[6:]: v for k, v in d.items() if k.startswith('event.')}
        rows.append(f"{who} /diagnostics events (whole run): "
                    + (', '.join(f'{k} {v}' for k, v in sorted(ev.items())) or 'none')
                    + f"; oldest input answered {d.get('value.answered_age_max_ms', '?')} ms")
    return rows


def _summary(rate_hz: float, runs: list[dict]) -> list[str]:
    """Each node's CPU over ``runs`` (median, min–max) and the runs that met every target."""
    met = sum(not missed_targets(rate_hz, r) for r in runs)
    rows = [f'### {rate_hz:g} Hz over {len(runs)} runs: every target met in {met}', '',
            '| node | % of one core: median | min – max | × echo (median) |',
            '|---|---:|---:|---:|']
    for who in (*_measured(runs[0]), 'echo'):
        pct = np.array([r[who]['core_pct'] for r in runs])
        with np.errstate(divide='ignore', invalid='ignore'):   # an echo that never ran: inf
            ratio = np.array([r[who]['core_pct'] for r in runs]) / np.array(
                [r['echo']['core_pct'] for r in runs])
        rows.append(f'| {who} | {np.median(pct):.1f} | {pct.min():.1f} – {pct.max():.1f} | '
                    f'{np.median(ratio):.2f} |')
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench.realclock', description=__doc__.split('\n')[0])
    ap.add_argument('--rate', type=float, nargs='+', default=[500.0, 100.0])
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--nodes', nargs='+', choices=NODES, default=list(NODES),
                    help='the nodes to run (default all three; fewer: less contention)')
    ap.add_argument('--repeat', type=int, default=1,
                    help='windows per rate; then each node\'s median and range over them')
    ap.add_argument('--core', action='store_true',
                    help='only the per-update cost of the cores, exact grid vs jittered stamps')
    ap.add_argument('--vehicle', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.vehicle:
        return run_vehicle(args.rate[0], args.seconds)
    if args.echo:
        return run_echo()
    print('\n'.join(core_cost()), flush=True)
    print(flush=True)
    if args.core:
        return 0
    from aerial_manipulator.dds import apply_dds_defaults
    from aerial_manipulator.harness.procs import reserved_domain
    apply_dds_defaults()
    with reserved_domain(), tempfile.TemporaryDirectory(prefix='bench_realclock_') as tmp:
        for rate in args.rate:
            runs = []
            for k in range(max(args.repeat, 1)):
                runs.append(run_rate(rate, args.seconds, Path(tmp) / f'{rate:g}_{k}',
                                     tuple(n for n in NODES if n in args.nodes)))
                print('\n'.join(_table(rate, runs[-1])), flush=True)
                print(flush=True)
            if len(runs) > 1:
                print('\n'.join(_summary(rate, runs)), flush=True)
                print(flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())

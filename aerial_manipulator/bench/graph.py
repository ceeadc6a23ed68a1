"""Benchmarks of the ROS graph: 500 Hz IMU through it, its latency, and lockstep speed.

Measured in one run, on this machine, and printed (nothing asserted):

1. **Ping-pong baseline** — raw rclpy round trip between two processes
   (:mod:`aerial_manipulator.bench.pingpong`), the floor any graph latency sits on.
2. **Graph at 500 Hz, wall clock** (``real_time_factor`` 1, hover mission) for
   ``--seconds``: ``sim_node`` and the ground nodes as separate processes, then all in one
   ``composed`` process. ``sim_node`` times, on its own steady clock, the span from publishing
   ``imu`` of tick k to each answer stamped t_k arriving back (``control/feedforward`` via
   ``accel_estimator_node`` → ``feedforward_node``: three hops; ``control/l1``: two), and
   counts, between its status after :data:`WARMUP_S` of sim time (discovery) and its last,
   ticks published, answers received, and ticks *unanswered*: no answer within
   ``ANSWER_WINDOW`` ticks (128 ms, past the firmware's 0.1 s augmentation timeout), a
   dropped message somewhere on its path (ticks minus answers, the count before, also
   counted the answers still in flight at the last status). Figures are read from its
   ``/diagnostics``; the latency percentiles cover the whole run. Reported: median, p99, and
   the median as a ratio to the ping-pong round trip's median.
3. **Lockstep speed** — the same graph and hover at
   ``real_time_factor`` 0, across processes and composed: sim time / wall time, of the graph
   alone (a probe reads only ``/diagnostics``; with each process' CPU time per tick) and with
   the flight recorder's tap (``fly``: five 500 Hz topics to another process over DDS). Also
   the same graph composed in this process on rclpy's SingleThreadedExecutor and on its C++
   EventsExecutor (all callbacks on one thread, so its known hang cannot occur).
   ``--lockstep-only``: just these (``taskset -c 0`` in front shows what one core gives).
4. ``--profile``: the composed lockstep loop in this process under cProfile (top functions),
   then each node's callback time per tick, not profiled (``--profile-only``: just that).

Targets: zero drops; latency median ≤ 1 ms and p99 ≤ 3 ms across processes,
median ≤ 0.5 ms composed; lockstep real-time factor ≥ 2 across processes, ≥ 5 composed.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.runtime.common import make_executor
from aerial_manipulator.runtime.intra import IntraProcessBus
from aerial_manipulator.nodes.sim_node import ANSWER_WINDOW
from aerial_manipulator.bench import pingpong as bench_pingpong
from aerial_manipulator.harness.graph_run import (START_HOLD_S, Configuration, fly,
                                                fly_in_process, node_params, sim_params,
                                                start_graph)
from aerial_manipulator.harness.procs import (ProcessGroup, graph_ready, node_sections_file,
                                            reserved_domain, wait_until)

NS = '/cf1'
#: Every node of the graph on its full message path (imu -> accel estimate -> feedforward,
#: imu + integrators -> L1), in a hover: the benchmark measures the transport, not the
#: control (static feedforward keeps the flight steady whatever the estimator does).
#: Sim seconds before ticks and answers are counted: sim_node starts ticking at once, and
#: the ticks it publishes before DDS has matched it with the ground nodes (≈ 1–2 s here)
#: have no answer; counting them made discovery look like ~25 % dropped messages.
WARMUP_S = 2.0
#: sim_node's control ticks per sim second (its ``control_rate_hz``, left at the default).
CONTROL_RATE_HZ = 500.0
BENCH_CONFIG = Configuration('static feedforward + L1', 'static', True)
ANSWERS = (f'{NS}/control/feedforward', f'{NS}/control/l1')


def _sim_diag(ctx, group: ProcessGroup, *, seconds: float, warmup_s: float = 0.0,
              others: dict | None = None) -> tuple[dict[str, str], dict[str, str]]:
    """Spin a listener on /diagnostics until sim_node reports ``seconds`` of sim time after
    its first counted status; return that status and its last. The first counted status is
    the first at or after ``warmup_s`` and at least 1 s after every answer topic had answered
    (the answers a node gives while it is still discovering the graph are not the steady
    state: counting from a fixed 2 s, a feedforward_node that first answered at 2.14 s on a
    noisy host made 64 start-up ticks look unanswered). ``others`` (if given) collects
    every other node's latest status (name → key → value)."""
    node = Node('bench_diag', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    latest: dict[str, str] = {}
    first: dict[str, str] = {}
    answering = []   # sim time of the first status in which every answer topic had answered

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith('/sim_node'):
                latest.clear()
                latest.update({kv.key: kv.value for kv in st.values})
                t = float(latest.get('value.sim_time_s', 0.0))
                if not answering and all(int(latest.get(f'value.answers.{a}', 0)) > 0
                                         for a in ANSWERS):
                    answering.append(t)
                if not first and answering and t >= max(warmup_s, answering[0] + 1.0):
                    first.update(latest)
            elif others is not None:
                others[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))

    def done() -> bool:
        return bool(first) and (float(latest.get('value.sim_time_s', 0.0))
                                >= float(first['value.sim_time_s']) + seconds)
    try:
        wait_until(done, spin=lambda dt: ex.spin_once(timeout_sec=dt),
                   timeout_s=3 * seconds + 60, what='sim_node diagnostics', group=group)
    finally:
        ex.shutdown()
        node.destroy_node()
    return first, latest


def graph_at_rate(ctx, *, composed: bool, seconds: float, log_dir: Path) -> dict:
    """500 Hz through the graph at real time (see module doc); figures from sim_node."""
    params = node_params(BENCH_CONFIG, lockstep_timeout_s=None)   # the nodes' own timeouts
    sim = {'real_time_factor': 1.0, 'mission': 'hover', 'start_airborne': True,
           'mission_duration_s': WARMUP_S + seconds + 10.0}
    probe = Node('bench_probe', namespace=NS, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    group = ProcessGroup(log_dir)
    try:
        if composed:
            sections = {**params, 'sim_node': sim}
            group.start('composed', args=['--nodes', ','.join(sections)], namespace=NS,
                        params_file=node_sections_file(log_dir / 'composed.yaml', sections))
        else:
            for exe, p in params.items():
                group.start(exe, namespace=NS, params=p)
            wait_until(lambda: graph_ready(probe, subscribers={'imu': 3}),
                       spin=lambda dt: ex.spin_once(timeout_sec=dt), timeout_s=60,
                       what='ground nodes', group=group)
            group.start('sim_node', namespace=NS, params=sim)
        ex.shutdown()
        probe.destroy_node()
        others: dict = {}
        d0, d = _sim_diag(ctx, group, seconds=seconds, warmup_s=WARMUP_S, others=others)
    finally:
        group.stop()

    def delta(key: str) -> int:
        return int(d.get(key, 0)) - int(d0.get(key, 0))
    out = {'ticks': delta('value.ticks_published'), 'events': _match_events(others)}
    for t in ANSWERS:
        out[t] = {'median_ms': float(d.get(f'value.latency_ms.{t}.median', 'nan')),
                  'p99_ms': float(d.get(f'value.latency_ms.{t}.p99', 'nan')),
                  'answers': delta(f'value.answers.{t}'),
                  'unanswered': delta(f'value.unanswered.{t}')}
    return out


def _match_events(statuses: dict) -> dict[str, int]:
    """The ground nodes' matching events (waits given up, overflows): where answers go."""
    out = {}
    for name, kv in sorted(statuses.items()):
        for k, v in kv.items():
            if k.startswith('event.') and ('timeout' in k or 'overflow' in k
                                           or 'fallback' in k):
                out[f'{name.rsplit("/", 1)[-1]}: {k[6:]}'] = int(v)
    return out


def lockstep_rtf(ctx, *, composed: bool, seconds: float, out_dir: Path) -> float:
    """With the flight recorder's tap (what ``flight`` flies): 500 Hz topics to it over DDS."""
    r = fly(BENCH_CONFIG, context=ctx, out_dir=out_dir, duration_s=max(4.0, seconds),
            stop_s=seconds, composed=composed, mission='hover', payload_kg=0.0)
    return r.real_time_factor


def _cpu_s(group: ProcessGroup) -> dict[str, float]:
    """CPU seconds (user + system, all threads) each live child has used, from
    ``/proc/<pid>/stat`` (empty where there is no /proc)."""
    tick = os.sysconf('SC_CLK_TCK')
    out = {}
    for p in group.procs:
        try:
            fields = Path(f'/proc/{p.popen.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        out[p.name] = (int(fields[11]) + int(fields[12])) / tick
    return out


def lockstep_rtf_alone(ctx, *, composed: bool, seconds: float,
                       log_dir: Path) -> tuple[float, dict[str, float]]:
    """The graph with no one else subscribed: its lockstep real-time factor over ``seconds``
    of sim time from 1 s on, and each process' CPU time per control tick, ms (where the
    time goes across processes).

    Read from sim_node's ``/diagnostics`` (published once a wall second): at each whole sim
    second sim_node sets ``sim_time_s`` and, with it, ``wall_time_s`` from its own steady
    clock, so each pair is exact whenever it arrives (pairing sim time with the arrival
    quantised the factor to ratios of whole seconds). The CPU times (``/proc/<pid>/stat``)
    are read at the arrivals of the first and last status: CPU per wall second there, times
    the wall time a tick takes. Nothing but ``/diagnostics`` leaves the graph: the flight
    recorder's tap takes five 500 Hz topics over DDS (in a composed process sending them was
    a quarter of its time, py-spy of ``flight --composed``: rclpy's publish 26 %), and even a
    ``/clock`` reader cost it ~30 µs a tick (cProfile: 158 µs a publish)."""
    node = Node('bench_lockstep', namespace=NS, context=ctx)
    ex = make_executor('lean', context=ctx)
    ex.add_node(node)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    group = ProcessGroup(log_dir)
    seen: list[tuple[float, float, dict[str, float]]] = []   # (sim s, its wall s, CPU s)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith('/sim_node'):
                kv = {v.key: v.value for v in st.values}
                if float(kv.get('value.sim_time_s', 0.0)) >= 1.0 and 'value.wall_time_s' in kv:
                    seen.append((float(kv['value.sim_time_s']), float(kv['value.wall_time_s']),
                                 {'wall': time.perf_counter(), **_cpu_s(group)}))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    try:
        params = node_params(BENCH_CONFIG, lockstep_timeout_s=1.0)
        sp = sim_params(duration_s=seconds + 30.0, seed=0, payload_kg=0.0,
                        expect=['control/feedforward', 'control/l1'],
                        lockstep_timeout_s=1.0, mission='hover', start_hold_s=START_HOLD_S)
        start_graph(group, params, sp, namespace=NS, composed=composed, node=node, spin=spin,
                    timeout_s=60.0)
        wait_until(lambda: bool(seen) and seen[-1][0] >= seen[0][0] + seconds, spin=spin,
                   timeout_s=60.0 * seconds + 60.0,
                   what=f'{seconds:g} s of lockstep sim time', group=group)
    finally:
        group.stop()
        ex.shutdown()
        node.destroy_node()
    (sim0, wall0, cpu0), (sim1, wall1, cpu1) = seen[0], seen[-1]
    rtf = (sim1 - sim0) / (wall1 - wall0)
    tick_wall_s = 1.0 / (CONTROL_RATE_HZ * rtf)
    probe_s = cpu1.pop('wall') - cpu0.pop('wall')
    used = {name: (cpu1[name] - c) / probe_s * tick_wall_s * 1e3
            for name, c in cpu0.items() if name in cpu1} if probe_s > 0 else {}
    return rtf, used


def _callback_times(ex, nodes, sim, seconds: float) -> None:
    """``seconds`` more of the same loop, not profiled: wall time in each node's callbacks
    per tick (each input's callback and sim_node's step timed with ``perf_counter``)."""
    spent: dict[str, float] = defaultdict(float)

    def timed(fn, key):
        def call(*args):
            t = time.perf_counter()
            try:
                return fn(*args)
            finally:
                spent[key] += time.perf_counter() - t
        return call
    for n in nodes:
        for inp in n.inputs:
            inp.callback = timed(inp.callback, n.get_name())
    sim._advance_if_due = timed(sim._advance_if_due, 'sim_node step + publish')
    tick0, t0 = sim.tick, time.perf_counter()
    while (sim.tick - tick0) * sim.period_ns * 1e-9 < seconds:
        ex.spin_once(timeout_sec=0.1)
    ticks, wall = sim.tick - tick0, time.perf_counter() - t0
    print(f'\nper tick, {ticks} ticks not profiled: {wall / ticks * 1e6:.0f} us wall')
    for key, s in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f'  {key:<26} {s / ticks * 1e6:7.1f} us')
    print(f'  {"(all callbacks)":<26} {sum(spent.values()) / ticks * 1e6:7.1f} us')


def profile_composed(*, seconds: float, top: int = 14, intra_process: bool = True,
                     domain_id: int = 0) -> None:
    """The composed lockstep loop in this process under cProfile, on the LeanExecutor the
    executables spin (messages between the nodes in-process, as ``composed`` delivers them,
    unless ``intra_process`` is off); prints the top functions, then the wall time per tick
    in each node's callbacks over as long again, not profiled."""
    from aerial_manipulator.runtime import registry
    ctx = Context()
    apply_dds_defaults()
    rclpy.init(context=ctx, domain_id=domain_id)
    params = node_params(BENCH_CONFIG, lockstep_timeout_s=1.0)
    params['sim_node'] = {'real_time_factor': 0.0, 'mission': 'hover',
                          'start_airborne': True, 'mission_duration_s': max(4.0, seconds)}
    ex = make_executor('lean', context=ctx)
    bus = IntraProcessBus() if intra_process else None
    nodes = []
    for name, p in params.items():
        over = [Parameter(k, value=v) for k, v in p.items()]
        n = registry.load(name)(context=ctx, check_unknown=True, parameter_overrides=over,
                                intra_process=bus)
        nodes.append(n)
    for n in nodes:
        ex.add_node(n)
    sim = nodes[-1]
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    while sim.tick * sim.period_ns * 1e-9 < seconds:
        ex.spin_once(timeout_sec=0.1)
    prof.disable()
    wall = time.perf_counter() - t0
    print(f'\nprofile: composed lockstep in one process, {seconds:.1f} s sim in {wall:.2f} s '
          f'wall (real-time factor {seconds / wall:.2f} under the profiler)')
    pstats.Stats(prof).sort_stats('tottime').print_stats(top)
    _callback_times(ex, nodes, sim, seconds)
    ex.shutdown()
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def _print_rate(label: str, r: dict, rtt_ms: float) -> None:
    print(f'  {label}: {r["ticks"]} ticks published')
    for t in ANSWERS:
        a = r[t]
        print(f'    {t:<24} median {a["median_ms"]:.3f} ms  p99 {a["p99_ms"]:.3f} ms  '
              f'ratio to ping-pong {a["median_ms"] / rtt_ms:.2f}  answers {a["answers"]}  '
              f'unanswered {a["unanswered"]} (none within {ANSWER_WINDOW} ticks)')
    if r['events']:
        print('    matching: ' + ', '.join(f'{k} {v}' for k, v in r['events'].items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0,
                    help='wall-clock seconds of 500 Hz traffic per mode (issue: 60)')
    ap.add_argument('--lockstep-seconds', type=float, default=4.0,
                    help='sim seconds of each lockstep run')
    ap.add_argument('--profile', action='store_true', help='profile the composed lockstep loop')
    ap.add_argument('--profile-only', action='store_true',
                    help='only that profile (and the callback times per tick)')
    ap.add_argument('--lockstep-only', action='store_true',
                    help='only the lockstep runs (e.g. under taskset, to see what one core '
                         'gives)')
    ap.add_argument('--out', default=None, help='log directory (default: a temporary one)')
    args = ap.parse_args(argv)
    out = Path(args.out or tempfile.mkdtemp(prefix='bench_graph_'))
    with reserved_domain() as did:
        if not args.profile_only:
            _run(args, out, did)
        if args.profile or args.profile_only:
            profile_composed(seconds=args.lockstep_seconds, domain_id=did)
    print(f'logs: {out}')
    return 0


def _at_rate(ctx, args, out: Path) -> None:
    """The ping-pong baseline, then the graph at 500 Hz, processes and composed."""
    pp = bench_pingpong.measure(seconds=min(args.seconds, 10.0), context=ctx)
    rtt = pp['median_s'] * 1e3
    print(f'ping-pong (2 processes, 500 Hz): round trip median {rtt:.3f} ms, '
          f'p99 {pp["p99_s"] * 1e3:.3f} ms, lost {pp["lost"]} of {pp["n"]}')
    print(f'graph at 500 Hz, real time, {args.seconds:.0f} s each:')
    for composed in (False, True):
        label = 'composed (1 process)' if composed else 'separate processes'
        r = graph_at_rate(ctx, composed=composed, seconds=args.seconds,
                          log_dir=out / f'rate_{int(composed)}')
        _print_rate(label, r, rtt)


def _run(args, out: Path, did: int) -> None:
    ctx = Context()
    apply_dds_defaults()
    rclpy.init(context=ctx, domain_id=did)
    try:
        if not args.lockstep_only:
            _at_rate(ctx, args, out)
        print(f'lockstep, {BENCH_CONFIG.name}, {args.lockstep_seconds:.0f} s of sim time:')
        for composed in (False, True):
            label = 'composed' if composed else 'separate processes'
            target = 5.0 if composed else 2.0
            alone, cpu = lockstep_rtf_alone(ctx, composed=composed,
                                            seconds=args.lockstep_seconds,
                                            log_dir=out / f'lockstep_alone_{int(composed)}')
            tapped = lockstep_rtf(ctx, composed=composed, seconds=args.lockstep_seconds,
                                  out_dir=out / f'lockstep_{int(composed)}')
            print(f'  {label}: real-time factor {alone:.2f} (target >= {target:.0f}); '
                  f'{tapped:.2f} with the flight recorder\'s tap')
            if cpu:
                print('    CPU per tick, graph alone: ' + ', '.join(
                    f'{n} {ms:.2f} ms' for n, ms in cpu.items())
                      + f' (sum {sum(cpu.values()):.2f} ms; {1e3 / CONTROL_RATE_HZ:g} ms a tick '
                        'is real time)')
        for kind in ("single", "lean", "events"):
            r = fly_in_process(BENCH_CONFIG, context=ctx,
                               duration_s=max(4.0, args.lockstep_seconds),
                               stop_s=args.lockstep_seconds, mission='hover', payload_kg=0.0,
                               executor=kind)
            print(f'  composed in this process, {kind} executor: real-time factor '
                  f'{r.real_time_factor:.2f}')
    finally:
        rclpy.shutdown(context=ctx)


if __name__ == '__main__':
    raise SystemExit(main())

"""Soak: a long lockstep flight through the ROS graph — memory, CPU and dropped messages.

Starts ``mocap_node``, ``accel_estimator_node``, ``feedforward_node``, ``l1_node`` and
``sim_node`` (``real_time_factor`` 0, ``hover`` mission) as separate processes on a private
DDS domain (LOCALHOST discovery), flies ``--minutes`` of simulated time, and every
``--interval-s`` of sim time prints, per process, its resident memory (VmRSS, MB) and CPU use
over the interval (% of one core, from ``/proc/<pid>/stat``), and the control-path counters.

Dropped messages on the control path. Published: ``sim_node`` publishes ``imu``,
``control/moment`` and the integrator/reference topics once per tick (``ticks_published``);
``feedforward_node`` and ``l1_node`` answer each tick once. Received: every node's
``/diagnostics`` count per input topic (``<topic>.received``) and ``sim_node``'s
``answers.<topic>``. Counts are snapshots taken at different instants of the same sim
second, so a few messages may be in flight (``in flight ≤`` column); the decisive figures
are the counters of waits that did not end with the message: ``lockstep.timeouts`` (a tick
without an answer), and the nodes' ``event.timeout.*`` / ``event.held.*`` /
``event.accel_fallback`` (a sample processed without a companion that never came). All zero
means nothing on the control path was lost.

With ``--wall-limit-s`` the run stops early at that wall time (the machine may not reach 30
simulated minutes); the report says how far it got and at which rate. The summary goes to
``--out`` (``soak.md``; the summary in docs/soak.md).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

NS = '/cf1'
NODES = ('mocap_node', 'accel_estimator_node', 'feedforward_node', 'l1_node')
#: (topic, publisher, subscribers) of the control path, relative to the namespace.
CONTROL_PATH = (('imu', 'sim_node', ('accel_estimator_node', 'feedforward_node', 'l1_node')),
                ('control/moment', 'sim_node', ('accel_estimator_node',)),
                ('control/attitude_reference', 'sim_node', ('l1_node',)),
                ('control/rate_integral', 'sim_node', ('l1_node',)),
                ('control/attitude_integral', 'sim_node', ('l1_node',)),
                ('angular_acceleration', 'accel_estimator_node', ('feedforward_node',)),
                ('control/feedforward', 'feedforward_node', ('sim_node', 'accel_estimator_node')),
                ('control/l1', 'l1_node', ('sim_node',)))
LOSS_EVENTS = ('event.timeout.', 'event.held.', 'event.accel_fallback', 'event.match_overflow')
_TICK_S = os.sysconf('SC_CLK_TCK')


class ProcStat:
    """RSS (MB) and CPU (% of one core since the previous sample) of one process id."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self._last = (time.monotonic(), self._cpu_s())

    def _cpu_s(self) -> float:
        with open(f'/proc/{self.pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK_S   # utime + stime

    def rss_mb(self) -> float:
        with open(f'/proc/{self.pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
        return float('nan')

    def sample(self) -> tuple[float, float]:
        now, cpu = time.monotonic(), self._cpu_s()
        t0, c0 = self._last
        self._last = (now, cpu)
        return self.rss_mb(), 100.0 * (cpu - c0) / max(now - t0, 1e-9)


def _node_key(name: str) -> str:
    return name.rsplit('/', 1)[-1]


def drop_rows(diag: dict[str, dict[str, str]]) -> list[tuple]:
    """(topic, publisher, subscriber, published, received) from the latest diagnostics
    (node name → key → value); a ground node publishes one answer per imu sample received."""
    ticks = int(diag.get('sim_node', {}).get('value.ticks_published', 0))
    rows = []
    for topic, pub, subs in CONTROL_PATH:
        published = ticks if pub == 'sim_node' else \
            int(diag.get(pub, {}).get('imu.received', 0))
        for sub in subs:
            key = f'value.answers.{NS}/{topic}' if sub == 'sim_node' else f'{topic}.received'
            rows.append((topic, pub, sub, published, int(diag.get(sub, {}).get(key, 0))))
    return rows


def loss_counters(diag: dict[str, dict[str, str]]) -> dict[str, int]:
    """Every counter that means a message on the control path did not arrive in time."""
    sim = diag.get('sim_node', {})
    out = {'sim_node lockstep.timeouts': int(sim.get('value.lockstep.timeouts', 0))}
    for node, kv in diag.items():
        for k, v in kv.items():
            if k.startswith(LOSS_EVENTS):
                out[f'{node} {k}'] = int(v)
    return out


class Monitor:
    """Keeps the latest /diagnostics key/values of each node (by its base name)."""

    def __init__(self, node) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.latest: dict[str, dict[str, str]] = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.latest[_node_key(st.name)] = {kv.key: kv.value for kv in st.values}

    @property
    def sim_time_s(self) -> float:
        return float(self.latest.get('sim_node', {}).get('value.sim_time_s', 0.0))


def _start(group, node, spin, *, minutes: float, lockstep_timeout_s: float) -> dict:
    from aerial_manipulator.harness.graph_run import Configuration, node_params, sim_params
    from aerial_manipulator.harness.procs import graph_ready, wait_until
    params = node_params(Configuration('soak', FF_MODE, True),
                         lockstep_timeout_s=lockstep_timeout_s)
    procs = {exe: group.start(exe, namespace=NS, params=p) for exe, p in params.items()}
    wait_until(lambda: graph_ready(node, publishers={'control/feedforward': 1, 'control/l1': 1,
                                                     'angular_acceleration': 1},
                                   subscribers={'imu': 3}),
               spin=spin, timeout_s=120.0, what='the ground nodes', group=group)
    sp = sim_params(duration_s=min(max(60.0 * minutes, 4.0), 3600.0), seed=0, payload_kg=0.0,
                    expect=['control/feedforward', 'control/l1'],
                    lockstep_timeout_s=lockstep_timeout_s, mission='hover')
    procs['sim_node'] = group.start('sim_node', namespace=NS, params=sp)
    return {name: ProcStat(p.popen.pid) for name, p in procs.items()}


#: feedforward_node's mode in the soak.
FF_MODE = 'full'


def _line(sim_s: float, wall_s: float, procs: dict) -> str:
    cells = ' | '.join(f'{n} {rss:.0f} MB {cpu:.0f} %' for n, (rss, cpu) in procs.items())
    return f'sim {sim_s:7.1f} s  wall {wall_s:7.1f} s  ({sim_s / max(wall_s, 1e-9):.2f}x) | {cells}'


def soak(minutes: float, *, interval_s: float = 30.0, wall_limit_s: float = float('inf'),
         out_dir: Path = Path('out/soak'), lockstep_timeout_s: float = 1.0,
         echo=print) -> dict:
    """Fly ``minutes`` of sim time (or until ``wall_limit_s``); return and write the summary."""
    import rclpy
    from domain_coordinator import domain_id
    from rclpy.context import Context
    from rclpy.node import Node

    from aerial_manipulator.harness.procs import ProcessGroup
    out_dir = Path(out_dir)
    with domain_id() as did:
        os.environ['ROS_DOMAIN_ID'] = str(did)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        ctx = Context()
        from aerial_manipulator.dds import apply_dds_defaults
        apply_dds_defaults()
        rclpy.init(context=ctx, domain_id=did)
        node = Node('soak_monitor', namespace=NS, context=ctx)
        from aerial_manipulator.runtime.executor import LeanExecutor
        ex = LeanExecutor(context=ctx)
        ex.add_node(node)
        monitor = Monitor(node)
        group = ProcessGroup(out_dir / 'logs')
        try:
            stats = _start(group, node, lambda dt: ex.spin_once(timeout_sec=dt),
                           minutes=minutes, lockstep_timeout_s=lockstep_timeout_s)
            samples = _fly(group, ex, monitor, stats, minutes=minutes, interval_s=interval_s,
                           wall_limit_s=wall_limit_s, echo=echo)
        finally:
            group.stop()
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    summary = {'minutes_asked': minutes, 'samples': samples, 'diag': monitor.latest}
    _write(summary, out_dir / 'soak.md')
    return summary


def _fly(group, ex, monitor: Monitor, stats: dict, *, minutes: float, interval_s: float,
         wall_limit_s: float, echo) -> list:
    t0 = time.monotonic()
    samples, next_at = [], interval_s
    while monitor.sim_time_s < 60.0 * minutes - 1e-6:
        group.check_alive()
        ex.spin_once(timeout_sec=0.1)
        wall = time.monotonic() - t0
        if monitor.sim_time_s >= next_at or wall > wall_limit_s:
            procs = {n: s.sample() for n, s in stats.items()}
            samples.append((monitor.sim_time_s, wall, procs))
            echo(_line(monitor.sim_time_s, wall, procs))
            rows = drop_rows(monitor.latest)
            lost = loss_counters(monitor.latest)
            echo(f'    control path: largest published − received {_max_gap(rows)}; '
                 f'loss counters {sum(lost.values())} ({len(lost)} checked)')
            next_at = monitor.sim_time_s + interval_s
            if wall > wall_limit_s:
                echo(f'wall limit {wall_limit_s:.0f} s reached')
                break
    return samples


def _max_gap(rows) -> int:
    return max((p - r for *_, p, r in rows), default=0)


def summary_markdown(summary: dict) -> str:
    """The soak's figures as Markdown (processes, control path, loss counters)."""
    import numpy as np
    samples, diag = summary['samples'], summary['diag']
    if not samples:
        return 'Soak: no sample taken.\n'
    sim_s, wall_s, _ = samples[-1]
    out = [f'Flown {sim_s:.0f} s of simulated time ({summary["minutes_asked"]:g} min asked) in '
           f'{wall_s:.0f} s of wall time ({sim_s / wall_s:.2f}× real time), lockstep, five '
           f'processes, hover, feedforward_node mode `{FF_MODE}` + l1_node.', '',
           '| process | RSS first (MB) | RSS last (MB) | RSS slope (MB per sim min) | '
           'CPU first (% core) | CPU last (% core) |', '|---|---:|---:|---:|---:|---:|']
    t = np.array([s[0] for s in samples]) / 60.0
    for name in samples[0][2]:
        rss = np.array([s[2][name][0] for s in samples])
        cpu = [s[2][name][1] for s in samples]
        slope = np.polyfit(t[1:], rss[1:], 1)[0] if len(t) > 2 else float('nan')
        out.append(f'| {name} | {rss[0]:.1f} | {rss[-1]:.1f} | {slope:+.2f} | {cpu[0]:.0f} | '
                   f'{cpu[-1]:.0f} |')
    out += ['', '| control topic | publisher | subscriber | published | received |',
            '|---|---|---|---:|---:|']
    out += [f'| `{t}` | {p} | {s} | {n} | {r} |' for t, p, s, n, r in drop_rows(diag)]
    lost = loss_counters(diag)
    bad = {k: v for k, v in lost.items() if v}
    out += ['', f'Loss counters checked: {len(lost)}; non-zero: '
            + (', '.join(f'{k} = {v}' for k, v in bad.items()) if bad else 'none') + '.']
    return '\n'.join(out) + '\n'


def _write(summary: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(summary_markdown(summary))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=30.0, help='simulated minutes to fly')
    ap.add_argument('--interval-s', type=float, default=30.0,
                    help='print every this many simulated seconds')
    ap.add_argument('--wall-limit-s', type=float, default=float('inf'),
                    help='stop after this much wall time even if short of --minutes')
    ap.add_argument('--out', type=Path, default=Path('out/soak'), help='output directory')
    args = ap.parse_args(argv)
    summary = soak(args.minutes, interval_s=args.interval_s, wall_limit_s=args.wall_limit_s,
                   out_dir=args.out, echo=lambda s: print(s, flush=True))
    print(summary_markdown(summary))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

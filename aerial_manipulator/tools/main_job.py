"""Main job (``flight``, the README's first command): the thesis' flight programme over ROS 2.

By default it flies chapter 5 as a programme (:mod:`aerial_manipulator.tools.flight_programme`):
take-off from the ground to a hover 1 m above the origin, the six trials of 5.2 (geometric
baseline; no compensation, static, full; without and with a 25 g modelled payload; both
links on one command, 24 s each, the last faster), the unknown-payload L1 trial of 5.1.3,
landing and disarm — each segment through the ROS graph in lockstep (one ``composed``
process unless ``--processes``), recorded to a bag, beside the same scenario headless; a
progress line per segment, ``OUT/programme.md`` and a three-panel figure per segment.

``--swing`` flies the earlier flight test instead: for each configuration — baseline,
+ feedforward, + feedforward + L1 — it starts the graph
launch-free (:mod:`aerial_manipulator.harness.graph_run`): ``mocap_node``,
``accel_estimator_node``, ``feedforward_node`` (``mode:=off`` for the baseline, ``full``
otherwise) and, with L1, ``l1_node``, each its own process from its console script, then
``sim_node`` in lockstep flying the swing test (hover 1 m above the origin, both links
swinging on the same command, a 25 g payload the controllers do not know). Each run is
recorded to a rosbag2 bag (mcap). Then it prints the comparison table (peak / RMS pitch and
position error, peak torque — :func:`aerial_manipulator.sim.scenarios.markdown_table`),
writes it to ``OUT/table.md`` beside the headless reference table of the same scenario,
and draws the runs overlaid (``OUT/flight.png`` from the bags with
:func:`aerial_manipulator.tools.bag_figures.plot_runs`).

    flight [--out DIR] [--processes] [--no-bag] [--seed N]      # the programme
    flight --segments takeoff,trial6,land                      # some of its segments
    flight --swing [--duration S] [--out DIR] [--composed] [--no-bag] [--seed N]
    flight --vehicles N            # a fleet /cf1 … /cfN, one shared /clock, lockstep
    flight --demo feedforward      # the arm's feedforward torque over a 1 s swing, no ROS
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.sim.mission import flight_test_scenario
from aerial_manipulator.sim.programme import MISSIONS as PROGRAMME_MISSIONS
from aerial_manipulator.sim.scenarios import markdown_table, metrics, run_scenario

MISSION = 'flight_test'


def _print(text: str) -> None:
    print(text, flush=True)


def run_flights(args) -> list:
    """Fly every configuration (processes or composed); return the RunResults."""
    import rclpy
    from rclpy.context import Context

    from aerial_manipulator.harness.graph_run import CONFIGURATIONS, fly
    from aerial_manipulator.harness.procs import reserved_domain
    with reserved_domain(args.domain_id) as did, _live(args):
        ctx = Context()
        apply_dds_defaults()
        rclpy.init(context=ctx, domain_id=did)
        _print(f'    (DDS domain {did}, discovery {os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]})')
        try:
            return _fly_all(args, ctx, CONFIGURATIONS, fly)
        finally:
            rclpy.shutdown(context=ctx)


def _live(args):
    """``--live``: live_view of /cf1 for the job's flights (a child on the job's domain)."""
    import contextlib
    if not getattr(args, 'live', False):
        return contextlib.nullcontext()
    from aerial_manipulator.tools.live_view import in_background

    @contextlib.contextmanager
    def serving():
        with in_background('/cf1', args.live_port, args.out / 'live_view.log') as url:
            _print(f'    live view: {url} (each configuration flies on /cf1 in turn)')
            yield
    return serving()


def _fly_all(args, ctx, configurations, fly) -> list:
    results = []
    for i, cfg in enumerate(configurations, 1):
        _print(f'[{i}/{len(configurations)}] {cfg.name}: starting the graph '
               f'({"one composed process" if args.composed else "separate processes"})')
        r = fly(cfg, context=ctx, out_dir=args.out / _slug(cfg.name),
                duration_s=args.duration, seed=args.seed, composed=args.composed,
                bag=not args.no_bag, progress=lambda s: _print('    ' + s), mission=MISSION)
        state = f'CRASHED at {r.sim_s:.2f} s' if r.crashed else 'done'
        _print(f'    {state}: {r.sim_s:.2f} s of sim time in {r.wall_s:.1f} s '
               f'(real-time factor {r.real_time_factor:.2f}); logs {r.log_dir}')
        results.append(r)
    return results


def headless_rows(duration_s: float, seed: int) -> list:
    """The same scenario flown headless with the in-process graph (the reference)."""
    from aerial_manipulator.sim.config import load_sim_config
    from aerial_manipulator.harness.graph_run import CONFIGURATIONS
    from aerial_manipulator.vehicle_config import load_vehicle_config
    v, s = load_vehicle_config(), load_sim_config()
    rows = []
    for cfg in CONFIGURATIONS:
        sc = flight_test_scenario(duration_s=duration_s, feedforward=cfg.feedforward,
                                  l1=cfg.l1, seed=seed)
        rows.append((cfg.name, metrics(run_scenario(v, s, sc))))
    return rows


def _slug(name: str) -> str:
    return name.replace(' + ', '_').replace(' ', '_')


def write_figures(results, out: Path) -> Path | None:
    """Runs overlaid from their bags (bag_figures), else from the recorded trajectories."""
    bags = [r.bag_dir for r in results if r.bag_dir is not None]
    png = out / 'flight.png'
    if len(bags) == len(results):
        from aerial_manipulator.tools.bag_figures import plot_runs
        plot_runs(bags, [r.config.name for r in results], png, namespace='/cf1')
        return png
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for r in results:
        tr = r.trajectory
        axes[0].plot(tr.t, [math.degrees(a) for a in tr.arm_command[:, 0]], label=r.config.name)
        axes[1].plot(tr.t, [math.degrees(a) for a in tr.rpy[:, 1]], label=r.config.name)
        axes[2].plot(tr.t, tr.position[:, 2], label=r.config.name)
    for ax, label in zip(axes, ('arm command (deg)', 'pitch θ (deg)', 'z (m)')):
        ax.set_ylabel(label)
        ax.grid(True)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel('sim time (s)')
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def flight(args) -> int:
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    _print(f'flight test: hover 1 m above the origin, arm swing, 25 g unmodelled payload, '
           f'{args.duration:.1f} s of sim time per configuration, lockstep'
           + (' (messages in-process)' if args.composed else ' over DDS'))
    results = run_flights(args)
    rows = [(r.config.name, metrics(r.trajectory)) for r in results]
    table = markdown_table(rows)
    reference = markdown_table(headless_rows(args.duration, args.seed))
    _print('\nROS 2 graph (' + ('one composed process' if args.composed
                               else 'separate processes') + '):\n' + table)
    _print('headless reference (same scenario, in-process graph):\n' + reference)
    (args.out / 'table.md').write_text('## Flight test over ROS 2 (lockstep)\n\n' + table
                                       + '\n## Headless reference\n\n' + reference)
    png = write_figures(results, args.out)
    _print(f'wrote {args.out / "table.md"} and {png}; bags under {args.out}/*/bag '
           f'({time.perf_counter() - t0:.0f} s in all)')
    return 0


def programme_job(args) -> int:
    """The flight programme (module doc) in a reserved DDS domain."""
    import rclpy
    from rclpy.context import Context

    from aerial_manipulator.tools import flight_programme
    from aerial_manipulator.harness.procs import reserved_domain
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    _print('flight programme (thesis ch. 5): take-off, six 5.2 trials, the 5.1.3 L1 trial, '
           'landing; lockstep, ' + ('one composed process' if args.composed
                                    else 'separate processes'))
    with reserved_domain(args.domain_id) as did:
        ctx = Context()
        apply_dds_defaults()
        rclpy.init(context=ctx, domain_id=did)
        try:
            rc = flight_programme.run(args, ctx, _print)
        finally:
            rclpy.shutdown(context=ctx)
    _print(f'({time.perf_counter() - t0:.0f} s in all)')
    return rc


def fly_fleet_job(args) -> int:
    """``--vehicles N``: N vehicles at once, each with its own ground nodes (feedforward +
    L1) under its namespace, the thesis' flight test with the 25 g payload on every one."""
    import rclpy
    from rclpy.context import Context

    from aerial_manipulator.tools import fleet
    from aerial_manipulator.harness.procs import reserved_domain
    args.out.mkdir(parents=True, exist_ok=True)
    sc = flight_test_scenario(duration_s=args.duration)
    vehicles = fleet.fleet_of(args.vehicles, mission=MISSION, payload_kg=sc.payload_kg,
                              feedforward='full', l1=True)
    _print(f'fleet of {args.vehicles}: {", ".join(v.namespace for v in vehicles)}; flight test, '
           f'{args.duration:.1f} s of sim time, one /clock, lockstep over DDS')
    with reserved_domain(args.domain_id) as did:
        ctx = Context()
        apply_dds_defaults()
        rclpy.init(context=ctx, domain_id=did)
        try:
            res = fleet.fly_fleet(vehicles, context=ctx, out_dir=args.out / 'fleet',
                                  duration_s=args.duration)
        finally:
            rclpy.shutdown(context=ctx)
    rows = [(f'{ns} ff + L1' + (' (lost control)' if res.crashed[ns] else ''), metrics(tr))
            for ns, tr in res.trajectories.items()]
    table = markdown_table(rows)
    _print(table + f'\n/clock publishers: {res.clock_publishers}; {res.wall_s:.0f} s wall')
    (args.out / 'fleet_table.md').write_text('## Fleet flight test (lockstep)\n\n' + table)
    return 0


def _min_jerk(t: float, T: float, a0: float, a1: float) -> tuple[float, float, float]:
    s = min(max(t / T, 0.0), 1.0)
    d = a1 - a0
    return (a0 + d * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5),
            d * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T,
            d * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2)


def demo_feedforward(args) -> int:
    """The foundation's demo: both links from fully forward to fully backward in 1 s
    (minimum jerk, body level); u_ff = −τ_m (N·m) from the arm model, static and full."""
    from aerial_manipulator.model.manipulator import ArmModel, ArmParams
    from aerial_manipulator.vehicle_config import load_vehicle_config
    cfg = load_vehicle_config()
    arm = ArmModel(ArmParams.from_config(cfg), cfg.manipulator.modelled_payload_kg)
    lo, hi = cfg.manipulator.joint1_limits_rad
    _print(f'{"t [s]":>6} {"angle [deg]":>12} {"u_ff static [N·m]":>18} {"u_ff full [N·m]":>16}')
    for i in range(11):
        t = 0.1 * i
        a, ad, add = _min_jerk(t, 1.0, lo, hi)
        static = -arm.reaction_torque(a, a, ad, ad, add, add, gravity_only=True)
        full = -arm.reaction_torque(a, a, ad, ad, add, add)
        _print(f'{t:6.2f} {math.degrees(a):12.1f} {static:18.5f} {full:16.5f}')
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='flight', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=4.0,
                    help='sim seconds per configuration (>= 4)')
    ap.add_argument('--out', type=Path, default=Path('out/flight'))
    ap.add_argument('--composed', action='store_true',
                    help='--swing: run the whole graph in one process (the composed executable)')
    ap.add_argument('--processes', action='store_true',
                    help='programme: every node its own process (default one composed process)')
    ap.add_argument('--swing', action='store_true',
                    help='fly the swing flight test (three configurations) instead')
    ap.add_argument('--segments', default=None,
                    help='programme: fly only these segments, comma-separated, in programme '
                         'order (' + ', '.join(PROGRAMME_MISSIONS) + ')')
    ap.add_argument('--no-bag', action='store_true', help='do not record bags')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--domain-id', type=int, default=None,
                    help='DDS domain (default: ROS_DOMAIN_ID, else a free one)')
    ap.add_argument('--vehicles', type=int, default=1,
                    help='fly a fleet of N vehicles /cf1 … /cfN (feedforward + L1 each)')
    ap.add_argument('--live', action='store_true',
                    help='watch the flights in the browser (live_view, http://127.0.0.1:8080)')
    ap.add_argument('--live-port', type=int, default=8080, help='port of --live')
    ap.add_argument('--demo', choices=('feedforward',), default=None,
                    help='run a demo instead of the flight')
    args = ap.parse_args(argv)
    if args.duration < 4.0:
        ap.error('--duration must be >= 4 s')
    if args.segments is not None:
        args.segments = tuple(s.strip() for s in args.segments.split(',') if s.strip())
        unknown = [s for s in args.segments if s not in PROGRAMME_MISSIONS]
        if unknown or not args.segments:
            ap.error(f'--segments: unknown segment(s) {unknown}, choose from '
                     f'{", ".join(PROGRAMME_MISSIONS)}')
    if not 1 <= args.vehicles <= 16:
        ap.error('--vehicles must be 1 to 16')
    if args.demo == 'feedforward':
        return demo_feedforward(args)
    if args.vehicles > 1:
        return fly_fleet_job(args)
    if args.swing:
        return flight(args)
    if args.out == Path('out/flight'):
        args.out = Path('out/programme')
    args.composed = not args.processes
    return programme_job(args)


if __name__ == '__main__':
    sys.exit(main())

"""The table and figure of docs/l1_geometric.md: the flight test under the geometric baseline
with 25 g unmodelled, headless (:mod:`aerial_manipulator.sim.l1_geometric_flight`).

    .venv/bin/python -m aerial_manipulator.tools.l1_geometric_report [--duration 12] \\
        [--figure docs/figures/l1_geometric_flight.png]

Prints the metrics table (Markdown, :func:`aerial_manipulator.sim.scenarios.markdown_table`)
of baseline, + L1, + feedforward + L1 and + feedforward following the payload estimate + L1,
and the payload estimate at the end of each arm hold; writes the figure (pitch error,
position error, payload estimate over time).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.l1_geometric_flight import (geometric_flight_scenario,
                                                        run_geometric_flight)
from aerial_manipulator.sim.scenarios import markdown_table, metrics
from aerial_manipulator.vehicle_config import load_vehicle_config

RUNS = (('geometric baseline', 'off', False, False), ('+ L1', 'off', True, False),
        ('+ ff + L1', 'full', True, False), ('+ ff following the estimate + L1', 'full', True,
                                             True))


def _figure(results, path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name, traj, graph in results:
        line, = ax[0].plot(traj.t, np.degrees(traj.rpy[:, 1] - traj.rpy_ref[:, 1]),
                           label=name)
        c = line.get_color()
        ax[1].plot(traj.t, np.linalg.norm(traj.position - traj.position_ref, axis=1), color=c)
        est = [(t, m) for t, m, _ in graph.estimates if m is not None]
        if est:
            t, m = np.array(est).T
            ax[2].plot(t, m * 1e3, '.', ms=1, color=c)
    ax[0].set_ylabel('pitch error (deg)')
    ax[0].set_ylim(-40, 40)
    ax[1].set_ylabel('position error (m)')
    ax[1].set_ylim(0, 1.0)
    ax[2].axhline(25.0, color='k', lw=0.5)
    ax[2].set_ylabel('payload estimate (g)')
    ax[2].set_ylim(0, 40)
    ax[2].set_xlabel('t (s)')
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=12.0)
    ap.add_argument('--figure', type=Path, default=None)
    args = ap.parse_args(argv)
    vcfg, scfg = load_vehicle_config(), load_sim_config()
    results, rows = [], []
    for name, ff, l1, follow in RUNS:
        sc = geometric_flight_scenario(duration_s=args.duration, feedforward=ff)
        traj, graph = run_geometric_flight(vcfg, scfg, sc, l1=l1, follow_payload=follow)
        results.append((name, traj, graph))
        rows.append((name, metrics(traj)))
        last = [e for e in graph.estimates if e[1] is not None]
        if last:
            t, m, s = last[-1]
            print(f'{name}: last payload estimate {m * 1e3:.2f} g ± {s * 1e3:.2f} g at {t:.2f} s')
    print(markdown_table(rows))
    if args.figure is not None:
        _figure(results, args.figure)
        print(f'figure: {args.figure}')


if __name__ == '__main__':
    main()

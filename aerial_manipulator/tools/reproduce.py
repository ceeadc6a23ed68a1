"""``reproduce``: the thesis' chapter 5, headless, as PNG figures and a Markdown table.

    reproduce [-o OUT_DIR] [--only 5.1 5.2 5.3 flight envelope] [--seed N]

Writes to ``OUT_DIR`` (default ``out/reproduce/``): ``fig5_01.png`` (PI step responses),
``fig5_02.png`` (1 s swing: baseline vs + feedforward), ``fig5_03.png`` (25 g unmodelled
payload: baseline, + ff, + ff + L1, two scenarios), ``fig5_04.png`` … ``fig5_21.png`` (the
flight tests in simulation: command, pitch, translation for each of six runs) and
``table.md`` (peak / RMS pitch error, peak / RMS position error, peak torque per run; see
:func:`aerial_manipulator.sim.scenarios.metrics`). ``--only envelope`` (not in the default
set: 90 flights) writes the flight-envelope map to ``OUT_DIR/envelope/``
(:mod:`aerial_manipulator.tools.batch_flights`). Scenario definitions:
:mod:`aerial_manipulator.sim.scenarios`.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from aerial_manipulator.sim import scenarios as sc  # noqa: E402
from aerial_manipulator.sim.config import load_sim_config  # noqa: E402
from aerial_manipulator.sim.step_response import baseline_step_responses  # noqa: E402
from aerial_manipulator.vehicle_config import load_vehicle_config  # noqa: E402

PARTS = ('5.1', '5.2', '5.3', 'flight')


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig51(vcfg, scfg, out: Path, seed: int) -> None:
    """PI baseline step responses (rate loop, attitude loop)."""
    r = baseline_step_responses(vcfg, scfg, seed=seed)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.plot(r.t_rate, r.rate_ref, 'k--', label='q_c')
    a.plot(r.t_rate, r.rate, label='q')
    a.set(xlabel='time from step (s)', ylabel='pitch rate (rad/s)', title='rate CAS')
    b.plot(r.t, np.degrees(r.attitude_ref), 'k--', label='θ_c')
    b.plot(r.t, np.degrees(r.attitude), label='θ')
    b.set(xlabel='time from step (s)', ylabel='pitch (deg)', title='attitude CAS')
    for ax in (a, b):
        ax.grid(True)
        ax.legend()
    fig.suptitle('Fig. 5.1 — step response of the PI baseline (simulated vehicle)')
    _save(fig, out / 'fig5_01.png')


def _pitch_and_moment(trajs, title: str, path: Path) -> None:
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for tr in trajs:
        a.plot(tr.t, np.degrees(tr.rpy[:, 1]), label=tr.name)
        b.plot(tr.t, tr.pitch_moment, label=tr.name)
    a.set(ylabel='pitch θ (deg)', title=title)
    b.set(xlabel='time (s)', ylabel='commanded pitch moment (N·m)')
    lo = min(tr.window[0] for tr in trajs)
    for ax in (a, b):
        ax.axvline(lo, color='0.6', lw=0.8)
        ax.grid(True)
        ax.legend(fontsize=8)
    _save(fig, path)


def _run_all(vcfg, scfg, runs, seed: int):
    return [sc.run_scenario(vcfg, scfg, dataclasses.replace(s, seed=seed)) for s in runs]


def fig52(vcfg, scfg, out: Path, seed: int) -> list:
    trajs = _run_all(vcfg, scfg, sc.fig52_scenarios(), seed)
    _pitch_and_moment(trajs, 'Fig. 5.2 — zero pitch reference, 1 s swing (no payload)',
                      out / 'fig5_02.png')
    return trajs


def fig53(vcfg, scfg, out: Path, seed: int) -> list:
    trajs = _run_all(vcfg, scfg, sc.fig53_scenarios(), seed)
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex='col')
    for col, key in enumerate(('5.3a', '5.3b')):
        for tr in (t for t in trajs if t.name.startswith(key)):
            axes[0, col].plot(tr.t, np.degrees(tr.rpy[:, 1]), label=tr.name.split(', ')[1])
            axes[1, col].plot(tr.t, tr.pitch_moment, label=tr.name.split(', ')[1])
        axes[0, col].set(title=key + (' pick-up at 4 s' if col == 0 else ' swing with payload'),
                         ylabel='pitch θ (deg)')
        axes[1, col].set(xlabel='time (s)', ylabel='pitch moment (N·m)')
    for ax in axes.flat:
        ax.grid(True)
        ax.legend(fontsize=8)
    fig.suptitle('Fig. 5.3 — 25 g unmodelled payload at the end effector')
    _save(fig, out / 'fig5_03.png')
    return trajs


def flight(vcfg, scfg, out: Path, seed: int) -> list:
    """Figs 5.4–5.21: for each run, manipulator command, pitch response, translation."""
    trajs = _run_all(vcfg, scfg, sc.flight_test_scenarios(), seed)
    number = 4
    for tr in trajs:
        fig, ax = plt.subplots(figsize=(8, 3.2))
        ax.plot(tr.t, np.degrees(tr.arm_command[:, 0]), 'k--', label='command (both links)')
        ax.plot(tr.t, np.degrees(tr.arm_angles[:, 0]), label='link 1')
        ax.plot(tr.t, np.degrees(tr.arm_angles[:, 1]), label='link 2')
        ax.set(title=f'Fig. 5.{number} — manipulator command, {tr.name}', xlabel='time (s)',
               ylabel='body-relative angle (deg)')
        _finish(fig, ax, out / f'fig5_{number:02d}.png')
        fig, ax = plt.subplots(figsize=(8, 3.2))
        ax.plot(tr.t, np.degrees(tr.rpy_ref[:, 1]), 'k--', label='θ_d (geometric)')
        ax.plot(tr.t, np.degrees(tr.rpy[:, 1]), label='θ')
        ax.set(title=f'Fig. 5.{number + 1} — pitch response, {tr.name}', xlabel='time (s)',
               ylabel='pitch (deg)')
        _finish(fig, ax, out / f'fig5_{number + 1:02d}.png')
        fig, ax = plt.subplots(figsize=(8, 3.2))
        for i, axis in enumerate('xyz'):
            ax.plot(tr.t, tr.position[:, i] - tr.position_ref[:, i], label=f'{axis} error')
        ax.set(title=f'Fig. 5.{number + 2} — translation response, {tr.name}',
               xlabel='time (s)', ylabel='position error (m)')
        _finish(fig, ax, out / f'fig5_{number + 2:02d}.png')
        number += 3
    return trajs


def _finish(fig, ax, path: Path) -> None:
    ax.grid(True)
    ax.legend(fontsize=8)
    _save(fig, path)


def _model_check_md(vcfg, scfg) -> str:
    """The model check (sim/model_check.py) as a short Markdown section."""
    from aerial_manipulator.sim.model_check import check_fixed_airframe, coupling_report
    fixed = check_fixed_airframe(vcfg, scfg)
    rep = dataclasses.asdict(coupling_report(vcfg, scfg))
    lines = ['## Model check', '',
             f'Airframe fixed: MuJoCo inverse dynamics vs the thesis arm model (eq. 2.1), '
             f'max relative error {fixed.max_relative_error:.1e} over {fixed.samples} '
             'random states.', '',
             'Airframe free, flown 1 s swing — what the planar model leaves out (peaks, '
             'N·m / N / rad):', '', '| term | peak |', '|---|---:|']
    lines += [f'| {k} | {v:.2e} |' for k, v in rep.items()]
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Console entry point (see the module docstring)."""
    p = argparse.ArgumentParser(prog='reproduce', description=__doc__.split('\n')[0])
    p.add_argument('-o', '--output', default='out/reproduce', help='output directory')
    p.add_argument('--only', nargs='+', choices=PARTS + ('envelope',), default=list(PARTS),
                   help="parts to run (default all of chapter 5); 'envelope' adds the "
                        'flight-envelope map (batch_flights envelope: 90 flights, all cores)')
    p.add_argument('--seed', type=int, default=0)
    args = p.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    vcfg, scfg = load_vehicle_config(), load_sim_config()
    rows = []
    if '5.1' in args.only:
        fig51(vcfg, scfg, out, args.seed)
    for part, fn in (('5.2', fig52), ('5.3', fig53), ('flight', flight)):
        if part in args.only:
            rows += [(tr.name, sc.metrics(tr)) for tr in fn(vcfg, scfg, out, args.seed)]
    if 'envelope' in args.only:
        from aerial_manipulator.tools import batch_flights
        if batch_flights.main(['envelope', '--out', str(out / 'envelope'),
                               '--seed', str(args.seed)]) != 0:
            return 2
    table = sc.markdown_table(rows)
    (out / 'table.md').write_text(
        '# Chapter 5 reproduced in simulation\n\nMetric windows: from the manoeuvre (or '
        'pick-up) to the end of each run. Errors: truth − reference. The 5.2 and 5.3 runs '
        '(the thesis\' simulations) hold attitude and altitude only, so their position error '
        'is the horizontal drift.\n\n' + table
        + '\n' + _model_check_md(vcfg, scfg))
    sys.stdout.write(table)
    sys.stdout.write(f'figures and table.md written to {out}/\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

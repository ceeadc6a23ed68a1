"""``design``: workspace, payload map, thrust and flight-time budget of a build (thesis ch. 4).

    design workspace   [--config PATH] [--out DIR]
    design payload-map [--config PATH] [--out DIR] [--grid-mm MM]
    design budget      [--config PATH] [--out DIR] [--payload-kg KG]
    design all         (all three)

Each writes its PNG / Markdown to ``--out`` (default ``out/design/``), a ``summary.md`` with
the headline numbers, and prints the summary. The docs' figures are
``design all --out docs/figures``.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from aerial_manipulator.design.budget import budget_markdown, compute_budget
from aerial_manipulator.design.payload_map import (
    PayloadModel, compute_payload_map, headline_payloads)
from aerial_manipulator.design.workspace import JointLimits, grid_check, workspace_from_config
from aerial_manipulator.model.manipulator import ArmParams
from aerial_manipulator.errors import AerialManipulatorError
from aerial_manipulator.vehicle_config import load_vehicle_config

#: Half the rotor span along x for the figures: rotor centre at L/√2 plus a 5-inch prop radius.
PROP_RADIUS_M = 0.0635


def _half_span(cfg) -> float:
    return cfg.quadrotor.arm_length_m / math.sqrt(2.0) + PROP_RADIUS_M


def run_workspace(cfg, out: Path) -> list[str]:
    """Workspace outline figure; returns the summary lines."""
    from aerial_manipulator.design.figures import plot_workspace
    ws = workspace_from_config(cfg)
    checked, outside, worst = grid_check(ws, ArmParams.from_config(cfg),
                                         JointLimits.from_config(cfg))
    png = plot_workspace(ws, out / 'workspace.png', airframe_half_span_m=_half_span(cfg))
    xz = ws.outline_xz_m
    return ['## Workspace', '',
            f'- area {ws.area_m2 * 1e4:.1f} cm², reach {ws.reach_m[0] * 100:.2f}–'
            f'{ws.reach_m[1] * 100:.2f} cm from A, x {xz[:, 0].min() * 100:.1f}…'
            f'{xz[:, 0].max() * 100:.1f} cm, z {xz[:, 1].min() * 100:.1f}…'
            f'{xz[:, 1].max() * 100:.1f} cm',
            f'- outline: {len(ws.loops_xz_m)} loop(s), {sum(map(len, ws.loops_xz_m))} vertices, '
            f'chords within {ws.max_chord_error_m * 1e6:.0f} µm of the limit sweeps',
            f'- dense-grid check: {outside} of {checked} joint-limited configurations put the tip '
            f'outside the outline (by at most {worst * 1e6:.1f} µm, on its curved edges)',
            f'- figure: {_shown(png)}', '']


def run_payload_map(cfg, out: Path, *, grid_step_m: float) -> tuple[list[str], float]:
    """Payload heatmap; returns the summary lines and the payload holdable anywhere (kg)."""
    from aerial_manipulator.design.figures import plot_payload_map
    model = PayloadModel.from_config(cfg)
    pmap = compute_payload_map(cfg, grid_step_m=grid_step_m, model=model)
    png = plot_payload_map(pmap, out / 'workspace_payload_map.png',
                           airframe_half_span_m=_half_span(cfg))
    s = pmap.summary()
    lines = ['## Payload map (level hover)', '',
             f'- anywhere in the workspace: {s["min_payload_kg"] * 1e3:.1f} g (worst at x '
             f'{s["min_at_x_m"] * 100:.1f} cm, z {s["min_at_z_m"] * 100:.1f} cm); best '
             f'{s["max_payload_kg"] * 1e3:.1f} g at x {s["max_at_x_m"] * 100:.1f} cm, '
             f'z {s["max_at_z_m"] * 100:.1f} cm']
    for name, (kg, binding) in headline_payloads(model, JointLimits.from_config(cfg)).items():
        lines.append(f'- {name}: {kg * 1e3:.1f} g ({binding} binds)')
    lines += [f'- grid {grid_step_m * 1e3:.1f} mm; figure: {_shown(png)}', '']
    return lines, s['min_payload_kg']


def run_budget(cfg, out: Path, *, payload_kg: float) -> list[str]:
    """Budget table (budget.md); returns the summary lines."""
    text = budget_markdown(compute_budget(cfg, payload_kg=payload_kg))
    path = out / 'budget.md'
    path.write_text('# Thrust and flight-time budget\n\n' + text)
    return ['## Budget', '', text, f'- table: {_shown(path)}', '']


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when inside it (no machine paths in docs)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='design', description=__doc__.split('\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    for name in ('workspace', 'payload-map', 'budget', 'all'):
        s = sub.add_parser(name)
        s.add_argument('--config', type=Path, default=None,
                       help="vehicle YAML (default: the package's config/vehicle.yaml)")
        s.add_argument('--out', type=Path, default=Path('out/design'), help='output directory')
        if name in ('payload-map', 'all'):
            s.add_argument('--grid-mm', type=float, default=2.0, help='map grid step, mm')
        if name in ('budget', 'all'):
            s.add_argument('--payload-kg', type=float, default=None,
                           help='payload of the third budget row (default: the payload the '
                                'map allows anywhere in the workspace)')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``design`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        cfg = load_vehicle_config(args.config)
        args.out.mkdir(parents=True, exist_ok=True)
        lines = [f'# Design summary: {_shown(Path(cfg.source))}', '',
                 f'`design {" ".join(argv if argv is not None else sys.argv[1:])}`', '']
        if args.command in ('workspace', 'all'):
            lines += run_workspace(cfg, args.out)
        anywhere = None
        if args.command in ('payload-map', 'all'):
            part, anywhere = run_payload_map(cfg, args.out, grid_step_m=args.grid_mm / 1e3)
            lines += part
        if args.command in ('budget', 'all'):
            payload = args.payload_kg
            if payload is None:
                payload = anywhere if anywhere is not None else compute_payload_map(
                    cfg, grid_step_m=0.002).summary()['min_payload_kg']
            lines += run_budget(cfg, args.out, payload_kg=payload)
    except AerialManipulatorError as exc:
        print(f'design: {exc}', file=sys.stderr)
        return 2
    text = '\n'.join(lines)
    (args.out / 'summary.md').write_text(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Main job (placeholder until the simulated flight lands): the arm's torque over a 1 s swing.

Swings both links together from fully forward to fully backward in 1 s (minimum-jerk
profile, body level) and prints, every 0.1 s, the gravity-only ("static") and the full
feedforward torque u_ff = −τ_m from the thesis' manipulator model, and writes a PNG.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.vehicle_config import load_vehicle_config


def _min_jerk(t: float, T: float, a0: float, a1: float) -> tuple[float, float, float]:
    s = min(max(t / T, 0.0), 1.0)
    d = a1 - a0
    pos = a0 + d * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    vel = d * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    acc = d * (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
    return pos, vel, acc


def swing_table(cfg, *, duration_s: float = 1.0, dt: float = 0.001):
    """Rows (t, angle, u_ff static, u_ff full) over the swing; angles rad, torques N·m."""
    arm = ArmModel(ArmParams.from_config(cfg), cfg.manipulator.modelled_payload_kg)
    lo, hi = cfg.manipulator.joint1_limits_rad
    rows = []
    n = int(round(duration_s / dt))
    for i in range(n + 1):
        t = i * dt
        a, ad, add = _min_jerk(t, duration_s, lo, hi)
        static = -arm.reaction_torque(a, a, ad, ad, add, add, gravity_only=True)
        full = -arm.reaction_torque(a, a, ad, ad, add, add)
        rows.append((t, a, static, full))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default=None, help='vehicle YAML (default: the package one)')
    ap.add_argument('--out', default='out/main_job', help='output directory for the PNG')
    args = ap.parse_args(argv)
    cfg = load_vehicle_config(args.config)
    rows = swing_table(cfg)
    print(f'{"t [s]":>6} {"angle [deg]":>12} {"u_ff static [N·m]":>18} {"u_ff full [N·m]":>16}')
    for t, a, s, f in rows[::100]:
        print(f'{t:6.2f} {math.degrees(a):12.1f} {s:18.5f} {f:16.5f}')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot([r[0] for r in rows], [r[2] for r in rows], label='static (gravity only)')
    ax.plot([r[0] for r in rows], [r[3] for r in rows], label='full (M q̈ + C q̇ + G)')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('u_ff [N·m]')
    ax.legend()
    ax.grid(True)
    fig.tight_layout()
    fig.savefig(out / 'feedforward_swing.png', dpi=120)
    print(f'wrote {out / "feedforward_swing.png"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

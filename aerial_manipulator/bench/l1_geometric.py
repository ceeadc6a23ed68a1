"""Benchmark: µs per update of the geometric L1 (control.l1_geometric) at several sample
periods, against the PI form (control.l1.L1Augmentation) measured in the same run.

    .venv/bin/python -m aerial_manipulator.bench.l1_geometric [--updates N]

Each case feeds N samples with stamps every ``dt`` (the 1 kHz imu, the 500 Hz control tick,
the 100 Hz logs and an irregular 3.7 ms spacing) and times every call with perf_counter_ns;
it prints median and p99 of the calls that adapted, their median's ratio to the PI form's
at 2 ms, and the median of the calls that fell in an adapted cell (no work).
Target: ≤ 50 µs median, independent of dt.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.control.l1_geometric import GeometricL1
from aerial_manipulator.vehicle_config import load_vehicle_config


def _geometric(cfg, dt_s: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    l1 = GeometricL1.from_config(cfg)
    rng = np.random.default_rng(0)
    w = rng.normal(0.0, 0.1, (n, 3))
    m = rng.normal(0.0, 0.01, (n, 3))
    times = np.empty(n)
    adapted = np.zeros(n, dtype=bool)
    step_ns = int(round(dt_s * 1e9))
    for k in range(n):
        before = l1.adaptations
        t0 = time.perf_counter_ns()
        l1.update((k + 1) * step_ns, w[k], m[k])
        times[k] = (time.perf_counter_ns() - t0) * 1e-3
        adapted[k] = l1.adaptations != before
    return times, adapted


def _pi(cfg, n: int) -> np.ndarray:
    l1 = L1Augmentation.from_config(cfg)
    rng = np.random.default_rng(0)
    states = rng.normal(0.0, 0.01, (n, 3, 4))
    refs = np.zeros(3)
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        l1.update(states[k], refs, 0.002)
        times[k] = (time.perf_counter_ns() - t0) * 1e-3
    return times


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--updates', type=int, default=20000)
    args = ap.parse_args(argv)
    cfg = load_vehicle_config()
    pi = _pi(cfg, args.updates)
    pi_med = float(np.median(pi))
    print(f'PI form (l1.axes {list(cfg.l1.axes)}), dt 2 ms: median {pi_med:.1f} µs, '
          f'p99 {np.percentile(pi, 99):.1f} µs')
    print('| dt (ms) | adapting calls | median (µs) | p99 (µs) | median / PI form | '
          'other calls median (µs) |')
    print('|---:|---:|---:|---:|---:|---:|')
    for dt in (0.001, 0.002, 0.0037, 0.01):
        times, adapted = _geometric(cfg, dt, args.updates)
        a, rest = times[adapted], times[~adapted]
        other = f'{np.median(rest):.1f}' if rest.size > 0.1 * times.size else '—'
        print(f'| {dt * 1e3:g} | {adapted.mean() * 100:.0f} % | {np.median(a):.1f} | '
              f'{np.percentile(a, 99):.1f} | {np.median(a) / pi_med:.2f} | {other} |')


if __name__ == '__main__':
    main()

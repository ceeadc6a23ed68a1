"""Benchmark: µs per update of the L1 step and the geometric controller.

Run ``python -m aerial_manipulator.bench.control [-n N]``. Each case is timed call by
call with ``time.perf_counter_ns`` (after a warm-up), in interleaved rounds so that load on the
shared machine hits all cases alike. The baseline measured in the same run is one
:class:`~aerial_manipulator.control.pi_baseline.PIBaseline` update (the 500 Hz firmware loop on
three axes); each case prints median, p99 and its median as a multiple of the baseline's.
Targets: L1 step (predictor + adaptation + filter, input checks included) and the geometric
controller ≤ 50 µs each.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from aerial_manipulator.control.geometric import (GeometricController, GeometricSetpoint,
                                                  VehicleState)
from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.control.pi_baseline import PIBaseline
from aerial_manipulator.model.rotation import euler_zyx_to_matrix
from aerial_manipulator.vehicle_config import load_vehicle_config

TARGET_US = 50.0


def _cases(cfg):
    """name → zero-argument callable doing one update on varying, realistic inputs."""
    rng = np.random.default_rng(0)
    pi = PIBaseline.from_config(cfg)
    l1 = L1Augmentation.from_config(cfg)
    l1_all = L1Augmentation.from_config(load_vehicle_config(
        overrides={'l1': {'axes': ['roll', 'pitch', 'yaw']}}))
    geo = GeometricController.from_config(cfg)
    states = rng.normal(0.0, 0.05, (64, 3, 4))
    att = rng.normal(0.0, 0.1, (64, 3))
    vs = [VehicleState(rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3),
                       euler_zyx_to_matrix(*rng.normal(0, 0.2, 3)), rng.normal(0, 0.5, 3))
          for _ in range(64)]
    sp = GeometricSetpoint(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3), 0.0)
    k = [0]

    def nxt():
        k[0] = (k[0] + 1) & 63
        return k[0]

    return {
        'PI baseline (3 axes)': lambda: pi.update(np.zeros(3), att[nxt()], att[k[0]], 0.002),
        'L1 step, pitch (dict in)': lambda: l1.update({'pitch': states[nxt(), 1]},
                                                       {'pitch': 0.0}, 0.002),
        'L1 step, 3 axes (array in)': lambda: l1_all.update(states[nxt()], np.zeros(3), 0.002),
        'geometric controller': lambda: geo.update(sp, vs[nxt()]),
    }


def _time(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', type=int, default=20000, help='timed calls per case (default 20000)')
    ap.add_argument('--rounds', type=int, default=4, help='interleaved rounds (default 4)')
    args = ap.parse_args(argv)
    cases = _cases(load_vehicle_config())
    for fn in cases.values():
        _time(fn, 2000)                                   # warm-up (caches, branch predictors)
    samples = {name: [] for name in cases}
    for _ in range(args.rounds):
        for name, fn in cases.items():
            samples[name].append(_time(fn, max(1, args.n // args.rounds)))
    data = {name: np.concatenate(v) for name, v in samples.items()}
    base = float(np.median(data['PI baseline (3 axes)']))
    print(f'{"case":30s} {"median µs":>10s} {"p99 µs":>9s} {"x baseline":>10s}  target')
    for name, d in data.items():
        med, p99 = float(np.median(d)), float(np.percentile(d, 99))
        verdict = '' if name.startswith('PI') else ('ok' if med <= TARGET_US else 'MISSED')
        print(f'{name:30s} {med:10.1f} {p99:9.1f} {med / base:10.2f}  {verdict}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""Benchmark: µs per update of the feedforward chain and of the angular-acceleration filter.

Prints median and p99 over N updates (default 100 000) for

* servo estimator + torque feedforward (:class:`~aerial_manipulator.control.feedforward.
  TorqueFeedforward`, mode ``full``) at 500 Hz;
* the complementary angular-acceleration filter at a fixed 500 Hz and with a jittered dt
  (discretisation recomputed every update);

each beside baselines measured in the same run: an empty Python call with the same
arguments (the floor of any Python update) and a straightforward numpy-matrix implementation
of the same update (checked to give the same numbers). Run::

    python -m aerial_manipulator.bench.core [--updates N]
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.linalg import expm

from aerial_manipulator.control.feedforward import TorqueFeedforward
from aerial_manipulator.estimation.angular_acceleration import (AngularAccelerationFilter,
                                                                observer_matrices)
from aerial_manipulator.vehicle_config import load_vehicle_config

DT_S = 0.002


class NumpyFeedforward:
    """Baseline: the same servo RK4 + eq. 2.1 chain written with numpy arrays and matrices."""

    def __init__(self, ff: TorqueFeedforward) -> None:
        p = ff.servos.params
        self.kv, self.kp = p.k_vis_1_s, p.k_p_1_s2
        self.tc, self.ta = p.control_saturation_rad_s2, p.torque_saturation_rad_s2
        self.lo = np.array([lim[0] for lim in ff.servos.limits])
        self.hi = np.array([lim[1] for lim in ff.servos.limits])
        self.h_max = ff.servos.max_substep_s
        self.arm = ff.arm
        self.a, self.v = np.zeros(2), np.zeros(2)

    def _acc(self, a, v, c):
        return np.clip(-self.kv * v + np.clip(self.kp * (c - a), -self.tc, self.tc),
                       -self.ta, self.ta)

    def update(self, command, pitch, pitch_rate, pitch_accel, dt):
        c = np.clip(np.asarray(command, dtype=float), self.lo, self.hi)
        n = max(1, math.ceil(dt / self.h_max - 1e-9))
        h, a, v = dt / n, self.a, self.v
        for _ in range(n):
            k1 = self._acc(a, v, c)
            k2 = self._acc(a + 0.5 * h * v, v + 0.5 * h * k1, c)
            k3 = self._acc(a + 0.5 * h * (v + 0.5 * h * k1), v + 0.5 * h * k2, c)
            k4 = self._acc(a + h * (v + 0.5 * h * k2), v + h * k3, c)
            a = a + h / 6.0 * (v + 2 * (v + 0.5 * h * k1) + 2 * (v + 0.5 * h * k2) + v + h * k3)
            v = v + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            a, v = np.clip(a, self.lo, self.hi), v
        self.a, self.v = a, v
        q = a + pitch
        qd = v + pitch_rate
        qdd = self._acc(a, v, c) + pitch_accel
        tau = (self.arm.mass_matrix(*q) @ qdd + self.arm.coriolis_matrix(*q, *qd) @ qd
               + self.arm.gravity_vector(*q))
        return float(tau.sum())


class NumpyFilter:
    """Baseline: the same observer with numpy arrays, discretised by scipy expm per dt."""

    def __init__(self, filt: AngularAccelerationFilter) -> None:
        self.I, self.Iinv = filt.inertia, np.linalg.inv(filt.inertia)
        self.A, self.B, self.C, self.D = observer_matrices(filt.k_p, filt.k_i)
        self.x = np.zeros((2, 3))
        self.u_prev = None
        self._dt, self._e = None, None

    def update(self, gyro, moment, dt):
        gyro = np.asarray(gyro, dtype=float)
        pred = self.Iinv @ (np.asarray(moment, dtype=float) - np.cross(gyro, self.I @ gyro))
        u = np.vstack([pred, gyro])
        if dt != self._dt:
            big = np.zeros((6, 6))
            big[:2, :2], big[:2, 2:4], big[2:4, 4:] = self.A, self.B, np.eye(2)
            self._e, self._dt = expm(big * dt), dt
        e = self._e
        u0 = u if self.u_prev is None else self.u_prev
        self.x = e[:2, :2] @ self.x + e[:2, 2:4] @ u0 + e[:2, 4:] @ (u - u0) / dt
        self.u_prev = u
        return (self.C @ self.x + self.D @ u).ravel()


def _time(fn, args_list) -> np.ndarray:
    """µs per call of fn(*args) for each args tuple, timed one by one."""
    out = np.empty(len(args_list))
    clock = time.perf_counter_ns
    for i, args in enumerate(args_list):
        t0 = clock()
        fn(*args)
        out[i] = clock() - t0
    return out * 1e-3


def _empty(*args):
    return None


def _row(name: str, us: np.ndarray, reference: float | None) -> str:
    med, p99 = np.median(us), np.percentile(us, 99)
    ratio = '' if reference is None else f'{med / reference:8.2f}'
    return f'  {name:<44s} {med:8.2f} {p99:8.2f} {ratio}'


def bench_feedforward(cfg, n: int) -> list[str]:
    t = np.arange(n) * DT_S
    args = [((0.9 * math.sin(5 * tk), -0.7 * math.sin(7 * tk)), 0.1 * math.sin(2 * tk),
             0.2 * math.cos(2 * tk), -0.4 * math.sin(2 * tk), DT_S) for tk in t.tolist()]
    ours, base = TorqueFeedforward(cfg, mode='full'), None
    base = NumpyFeedforward(ours)
    check = max(abs(ours.update(*a).torque_nm - base.update(*a)) for a in args[:2000])
    ours.reset()
    base.a, base.v = np.zeros(2), np.zeros(2)
    t_ours = _time(ours.update, args)
    t_base = _time(base.update, args[: max(1, n // 5)])
    t_empty = _time(_empty, args)
    ref = float(np.median(t_base))
    return [f'servo estimator + feedforward (full), dt = {DT_S * 1e3:.0f} ms '
            f'(numpy baseline agrees to {check:.1e} N·m)',
            _row('TorqueFeedforward.update', t_ours, ref),
            _row('baseline: numpy-matrix implementation', t_base, ref),
            _row('baseline: empty Python call, same arguments', t_empty, ref)]


def bench_filter(cfg, n: int, *, jitter: bool) -> list[str]:
    rng = np.random.default_rng(0)
    dts = DT_S + (rng.uniform(-5e-5, 5e-5, n) if jitter else np.zeros(n))
    gyro = 0.3 * np.sin(np.outer(np.arange(n) * DT_S, [3.0, 4.0, 5.0])) \
        + rng.normal(0, 0.005, (n, 3))
    moment = 1e-3 * np.cos(np.outer(np.arange(n) * DT_S, [3.0, 4.0, 5.0]))
    args = [(tuple(g), tuple(m), float(d)) for g, m, d in zip(gyro.tolist(), moment.tolist(),
                                                              dts.tolist())]
    ours = AngularAccelerationFilter.from_config(cfg)
    base = NumpyFilter(ours)
    ours.reset(args[0][0])
    base.x[0] = args[0][0]
    check = max(np.abs(ours.update(*a) - base.update(*a)).max() for a in args[:2000])
    ours.reset(args[0][0])
    t_ours = _time(ours.update, args)
    t_base = _time(base.update, args[: max(1, n // 10)])
    t_empty = _time(_empty, args)
    ref = float(np.median(t_base))
    label = 'jittered dt (±50 µs)' if jitter else f'fixed dt = {DT_S * 1e3:.0f} ms'
    return [f'angular-acceleration filter, {label} (numpy baseline agrees to '
            f'{check:.1e} rad/s²)',
            _row('AngularAccelerationFilter.update', t_ours, ref),
            _row('baseline: numpy + scipy expm implementation', t_base, ref),
            _row('baseline: empty Python call, same arguments', t_empty, ref)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--updates', type=int, default=100_000, help='updates per benchmark')
    args = parser.parse_args(argv)
    cfg = load_vehicle_config()
    n = max(100, args.updates)
    print(f'µs per update over {n} updates (numpy baselines over a subset); target ≤ 20 µs')
    print(f'  {"":<44s} {"median":>8s} {"p99":>8s} {"÷ numpy":>8s}')
    for lines in (bench_feedforward(cfg, n), bench_filter(cfg, n, jitter=False),
                  bench_filter(cfg, n, jitter=True)):
        print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

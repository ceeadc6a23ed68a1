"""Complementary angular-acceleration filter (thesis 3.5.1) against python-control and noise."""
import math

import control
import numpy as np
import pytest
from scipy.linalg import expm

from aerial_manipulator.errors import InputError
from aerial_manipulator.estimation.angular_acceleration import (AngularAccelerationFilter,
                                                                BackwardDifference,
                                                                observer_matrices)
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def designed(k_p, k_i):
    """The thesis' two transfer functions: ω̇₁ → ω̂̇ and ω_gyro → ω̂̇ (= H2(s)·s)."""
    den = [1.0, k_p, k_i]
    return control.tf([1.0, 0.0, 0.0], den), control.tf([k_p, k_i, 0.0], den)


def impulse_response(filt, channel, axis, dt, n):
    """Output on `axis` for a unit sample on the model (ω̇₁ via the moment) or gyro input."""
    inertia = filt.inertia
    filt.reset()
    filt.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dt)   # at rest before the impulse
    out = []
    for k in range(n):
        e = np.zeros(3)
        if k == 0:
            e[axis] = 1.0
        gyro, moment = (e, np.zeros(3)) if channel == 'gyro' else (np.zeros(3), inertia @ e)
        out.append(filt.update(gyro, moment, dt)[axis])
    return np.array(out)


@pytest.mark.parametrize('rate_hz', [100.0, 500.0, 1000.0, 4000.0])
def test_frequency_response_equals_design(cfg, rate_hz):
    k_p, k_i = cfg.estimator.k_p_1_s, cfg.estimator.k_i_1_s2
    dt = 1.0 / rate_hz
    n = int(3.0 / dt)
    tf_model, tf_gyro = designed(k_p, k_i)
    # a diagonal inertia keeps the gyroscopic term out of the impulse responses on every axis
    filt = AngularAccelerationFilter(np.diag(np.diag(cfg.quadrotor.inertia_kg_m2.matrix())),
                                     k_p, k_i)
    w = 2 * math.pi * np.array([0.1, 0.5, 1.0, 3.0, 10.0, 0.2 * rate_hz, 0.4 * rate_hz])
    z = np.exp(1j * w * dt)
    for channel, tf in (('model', tf_model), ('gyro', tf_gyro)):
        reference = control.c2d(tf, dt, 'foh')(z)
        for axis in range(3):
            h = impulse_response(filt, channel, axis, dt, n)
            measured = np.array([np.sum(h * zk ** -np.arange(n)) for zk in z])
            np.testing.assert_allclose(measured, reference, rtol=1e-7, atol=1e-9)
        # and the triangle-hold equivalent is the continuous design well below Nyquist,
        # to second order in the sample interval
        low = w < 0.05 * 2 * math.pi * rate_hz
        continuous = tf(1j * w[low])
        rel = np.abs(measured[low] - continuous) / np.maximum(np.abs(continuous), 1.0)
        print(f'{rate_hz} Hz {channel}: worst relative deviation from continuous '
              f'{rel.max():.2e}')
        assert np.all(rel <= ((w[low] + k_p) * dt) ** 2)


def test_continuous_design_is_the_observer():
    """Eliminating the observer's state gives exactly the thesis' transfer functions."""
    k_p, k_i = 35.0, 250.0
    A, B, C, D = observer_matrices(k_p, k_i)
    tf_obs = control.ss2tf(control.ss(A, B, C, D))
    for i, tf in enumerate(designed(k_p, k_i)):
        s = 1j * np.array([0.3, 3.0, 30.0, 300.0])
        np.testing.assert_allclose(tf_obs[0, i](s), tf(s), rtol=1e-10)


def test_observer_weights_are_complementary():
    """The observer's two paths sum to one: H_model(s) + H_gyro(s)/s = 1 at every s, i.e. a
    model acceleration that agrees with the gyro's derivative passes unchanged (thesis 3.5.1:
    s²/(s² + K_P s + K_I) + (K_P s + K_I)/(s² + K_P s + K_I) = 1). Evaluated on the
    project's (A, B, C, D) at frequencies over four decades; bound 1e-12 (round-off)."""
    k_p, k_i = 35.0, 250.0
    A, B, C, D = observer_matrices(k_p, k_i)
    for w in (0.3, 3.0, 7.0, 30.0, 300.0):
        s = 1j * w
        h = C @ np.linalg.solve(s * np.eye(2) - A, B) + D              # (1, 2)
        assert abs(h[0, 0] + h[0, 1] / s - 1.0) < 1e-12, w


def test_filter_passes_a_consistent_acceleration(cfg):
    """Gyro ω(t) = sin(2πft) on pitch and the moment J ω̇(t) of the same motion (single-axis,
    no gyroscopic term): after the transient (5 time constants of K_P) the filter's estimate is
    ω̇(t) to 1e-3 of its amplitude at 500 Hz (the first-order hold's error at f = 2 Hz is
    ~(2πf dt)²/12 ≈ 1e-5; the bound leaves room, a wrong weight on either path misses by
    tens of %)."""
    k_p, k_i = cfg.estimator.k_p_1_s, cfg.estimator.k_i_1_s2
    inertia = np.diag([2e-4, 3e-4, 5e-4])
    filt = AngularAccelerationFilter(inertia, k_p, k_i)
    dt, f = 0.002, 2.0
    w = 2 * math.pi * f
    filt.reset(np.zeros(3))
    worst = 0.0
    for k in range(1, 2000):
        t = k * dt
        gyro = np.array([0.0, math.sin(w * t), 0.0])
        accel = w * math.cos(w * t)
        got = filt.update(gyro, inertia @ np.array([0.0, accel, 0.0]), dt)
        if t > 5.0 / k_p + 1.0:
            worst = max(worst, abs(got[1] - accel))
    assert worst < 1e-3 * w, worst / w


@pytest.mark.parametrize('gains', [(40.0, 400.0), (40.0, 100.0), (10.0, 900.0),
                                   (1500.0, 400.0)])
def test_jittered_steps_match_matrix_exponential(gains):
    """Series / closed-form triangle hold (critically, over- and under-damped) against
    scipy expm of the augmented system, random dt from 0.1 ms to 50 ms."""
    k_p, k_i = gains
    A, B, C, D = observer_matrices(k_p, k_i)
    inertia = np.diag([2e-4, 3e-4, 5e-4])
    filt = AngularAccelerationFilter(inertia, k_p, k_i)
    rng = np.random.default_rng(11)
    x = np.zeros((3, 2))
    filt.reset()
    u_prev = None
    for _ in range(300):
        dt = math.exp(rng.uniform(math.log(1e-4), math.log(5e-2)))
        gyro = rng.normal(0.0, 1.0, 3)
        moment = rng.normal(0.0, 1e-3, 3)
        got = filt.update(gyro, moment, dt)
        pred = filt.prediction
        if u_prev is None:
            u_prev = (pred, np.zeros(3))
        big = np.zeros((6, 6))                 # d/dt [x; u; u̇] with u̇ constant
        big[:2, :2], big[:2, 2:4], big[2:4, 4:] = A, B, np.eye(2)
        e = expm(big * dt)
        for k in range(3):
            u0 = np.array([u_prev[0][k], u_prev[1][k]])
            u1 = np.array([pred[k], gyro[k]])
            x[k] = e[:2, :2] @ x[k] + e[:2, 2:4] @ u0 + e[:2, 4:] @ (u1 - u0) / dt
        expected = (C @ x.T).ravel() + D[0, 0] * pred + D[0, 1] * gyro
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
        u_prev = (pred, gyro)


def test_pitch_prediction_is_the_printed_formula(cfg):
    inertia = cfg.quadrotor.inertia_kg_m2
    filt = AngularAccelerationFilter.from_config(cfg)
    rng = np.random.default_rng(5)
    for p, q, r, mq in rng.normal(0, 3, (20, 4)) * [1, 1, 1, 1e-3]:
        printed = ((inertia.zz - inertia.xx) * p * r + inertia.xz * (r * r - p * p) + mq) \
            / inertia.yy
        assert filt.predict((p, q, r), (0.0, mq, 0.0))[1] == pytest.approx(printed, rel=1e-12)
        full = np.linalg.solve(inertia.matrix(), [0.0, mq, 0.0] - np.cross(
            [p, q, r], inertia.matrix() @ [p, q, r]))
        np.testing.assert_allclose(filt.predict((p, q, r), (0.0, mq, 0.0)), full, rtol=1e-10)


def test_noisy_gyro_beats_backward_difference(cfg):
    """Truth on all axes, gyro noise 0.005 rad/s at 500 Hz, moment estimate 10 % off + bias."""
    inertia = cfg.quadrotor.inertia_kg_m2.matrix()
    filt, bd = AngularAccelerationFilter.from_config(cfg), BackwardDifference()
    rng = np.random.default_rng(2)
    dt, n = 2e-3, 5000
    t = np.arange(n) * dt
    amp, f, ph = np.array([0.4, 0.5, 0.2]), np.array([1.1, 1.3, 0.7]), np.array([0.0, 1.0, 2.0])
    omega = amp * np.sin(2 * np.pi * np.outer(t, f) + ph)
    omega_dot = amp * 2 * np.pi * f * np.cos(2 * np.pi * np.outer(t, f) + ph)
    errs_f, errs_b = [], []
    filt.reset(omega[0])
    bd.reset(omega[0])
    for k in range(1, n):
        true_moment = inertia @ omega_dot[k] + np.cross(omega[k], inertia @ omega[k])
        moment = 1.1 * true_moment + np.array([1e-4, -1e-4, 5e-5])
        gyro = omega[k] + rng.normal(0.0, 0.005, 3)
        est, back = filt.update(gyro, moment, dt), bd.update(gyro, dt)
        if t[k] > 0.5:                       # after the filter's start-up transient
            errs_f.append(est - omega_dot[k])
            errs_b.append(back - omega_dot[k])
    rms_f = np.sqrt(np.mean(np.square(errs_f), axis=0))
    rms_b = np.sqrt(np.mean(np.square(errs_b), axis=0))
    factor = rms_b / rms_f
    print(f'RMS error rad/s^2: complementary {rms_f}, backward difference {rms_b}, '
          f'factor {factor}')
    assert np.all(factor > 12.0)
    assert np.all(rms_b == pytest.approx(0.005 * math.sqrt(2) / dt, rel=0.1))  # noise theory


def test_bad_inputs(cfg):
    filt = AngularAccelerationFilter.from_config(cfg)
    with pytest.raises(InputError, match='gyro'):
        filt.update((0.0, math.nan, 0.0), (0.0, 0.0, 0.0), 2e-3)
    with pytest.raises(InputError, match='moment'):
        filt.update((0.0, 0.0, 0.0), (0.0, 0.0), 2e-3)
    with pytest.raises(InputError, match='dt'):
        filt.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(InputError, match='positive definite'):
        AngularAccelerationFilter(-np.eye(3), 40.0, 400.0)
    with pytest.raises(InputError, match='k_i'):
        AngularAccelerationFilter(np.eye(3), 40.0, -1.0)
    with pytest.raises(InputError, match='dt'):
        BackwardDifference().update((0.0, 0.0, 0.0), math.nan)
    assert np.all(np.isfinite(filt.update((1.0, 2.0, 3.0), (1e-3, 0.0, 0.0), 2e-3)))


def test_total_moment_subtracts_the_feedforward_inside_the_moment():
    """û_c = u_m − u_ff with the applied u_ff, else the graph's, else an applied one held at
    most HELD_APPLIED_S, else none (the moment alone)."""
    from aerial_manipulator.estimation.angular_acceleration import HELD_APPLIED_S, total_moment
    m = np.array([0.001, 0.03, -0.002])
    a, f, h = np.array([0.0, 0.01, 0.0]), np.array([0.0, 0.02, 0.0]), np.array([0.0, 0.04, 0.0])
    got, which = total_moment(m, applied=a, feedforward=f, held_applied=(0.0, h))
    np.testing.assert_array_equal(got, m - a)
    assert which == 'applied'
    got, which = total_moment(m, feedforward=f, held_applied=(0.0, h))
    np.testing.assert_array_equal(got, m - f)
    assert which == 'feedforward'
    got, which = total_moment(m, held_applied=(HELD_APPLIED_S, h))
    np.testing.assert_array_equal(got, m - h)
    assert which == 'held'
    got, which = total_moment(m, held_applied=(HELD_APPLIED_S + 1e-6, h))
    np.testing.assert_array_equal(got, m)
    assert which == 'none'
    assert total_moment(m)[1] == 'none'

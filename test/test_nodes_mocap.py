"""Mocap pose checks and constant-velocity Kalman filter (ROS-free)."""
import math

import numpy as np
import pytest

from aerial_manipulator.estimation.mocap import MocapEstimate, MocapFilter, MocapFilterParams, \
    MocapRejection

RATE_HZ = 240.0
Q_LEVEL = np.array([0.0, 0.0, 0.0, 1.0])


def _track(v, n, *, sigma=5e-4, seed=0, jitter_s=0.0):
    rng = np.random.default_rng(seed)
    t = 1.0 + np.arange(n) / RATE_HZ + rng.uniform(-jitter_s, jitter_s, n)
    p = np.array([0.2, -0.1, 1.0]) + np.outer(t - 1.0, v) + rng.normal(0.0, sigma, (n, 3))
    return t, p


def test_constant_velocity_track_within_5cm_s_rms():
    """0.5 mm noise, ±0.5 ms stamp jitter: steady-state velocity error < 5 cm/s RMS (3.5 cm/s
    predicted; a finite difference gives ~17 cm/s), and the reported σ_v matches the error."""
    v = np.array([0.5, -0.3, 0.2])
    t, p = _track(v, 1200, jitter_s=5e-4)
    f = MocapFilter()
    est = [f.update(ti, pi, Q_LEVEL) for ti, pi in zip(t, p)]
    assert all(isinstance(e, MocapEstimate) for e in est)
    err = np.array([e.velocity - v for e in est[240:]])
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert rms < 0.05
    fd = np.diff(p, axis=0) / np.diff(t)[:, None]
    assert float(np.sqrt(np.mean((fd - v) ** 2))) > 3 * rms
    sigma_v = math.sqrt(est[-1].velocity_var)
    assert 0.5 * rms < sigma_v < 2.0 * rms


def test_quaternion_small_error_normalised_large_rejected():
    f = MocapFilter()
    e = f.update(1.0, [0, 0, 1], [0.0, 0.0, 0.0, 1.02])
    assert isinstance(e, MocapEstimate)
    assert np.linalg.norm(e.quaternion) == pytest.approx(1.0, abs=1e-12)
    r = f.update(1.01, [0, 0, 1], [0.0, 0.0, 0.0, 1.2])
    assert r == MocapRejection('quat_not_unit', r.detail)
    assert f.update(1.02, [0, 0, 1], [0.0, 0.0, 0.0, 0.0]).reason == 'quat_zero'
    assert f.update(1.03, [math.nan, 0, 1], Q_LEVEL).reason == 'non_finite'


def test_stamps_duplicate_and_backwards_rejected_filter_unchanged():
    f = MocapFilter()
    f.update(1.0, [0, 0, 1], Q_LEVEL)
    before = f.predict(1.0)
    assert f.update(1.0, [0, 0, 1.001], Q_LEVEL).reason == 'stamp_duplicate'
    assert f.update(0.9, [0, 0, 1.001], Q_LEVEL).reason == 'stamp_backwards'
    after = f.predict(1.0)
    np.testing.assert_array_equal(before.position, after.position)


def test_outlier_jump_rejected_track_unaffected():
    """A 1 m marker-swap jump mid-track is rejected; the velocity stays on the true value."""
    v = np.array([0.4, 0.0, 0.0])
    t, p = _track(v, 480, seed=1)
    p[300] += [1.0, 0.0, 0.0]
    f = MocapFilter()
    out = [f.update(ti, pi, Q_LEVEL) for ti, pi in zip(t, p)]
    assert isinstance(out[300], MocapRejection) and out[300].reason == 'outlier_jump'
    assert sum(isinstance(o, MocapRejection) for o in out) == 1
    assert out[301].velocity == pytest.approx(v, abs=0.12)
    spin = f.update(t[-1] + 1 / RATE_HZ, p[-1] + v / RATE_HZ, [1.0, 0.0, 0.0, 0.0])
    assert spin.reason == 'outlier_jump'  # 180 deg in 4 ms


def test_dropout_stale_covariance_grows_and_filter_recovers():
    v = np.array([0.3, 0.0, 0.0])
    t, p = _track(v, 240)
    f = MocapFilter(MocapFilterParams(stale_after_s=0.1, reset_after_s=1.0))
    for ti, pi in zip(t, p):
        last = f.update(ti, pi, Q_LEVEL)
    assert not last.stale
    at_50ms, at_2s = f.predict(t[-1] + 0.05), f.predict(t[-1] + 2.0)
    assert not at_50ms.stale and at_2s.stale
    q = f.params.accel_noise_density_m2_s3
    # position variance grows at least as q dt^3 / 3 (plus the initial one)
    assert at_2s.position_var >= q * 2.0 ** 3 / 3.0
    assert at_2s.velocity_var >= last.velocity_var + q * 2.0 * 0.999
    assert at_2s.orientation_var > 100 * last.orientation_var
    # after the 2 s gap (> reset_after_s) the next pose restarts the filter, even 0.6 m away
    t2 = t[-1] + 2.0
    e = f.update(t2, p[-1] + [0.6, 0, 0], Q_LEVEL)
    assert isinstance(e, MocapEstimate) and not e.stale
    assert e.position[0] == pytest.approx(p[-1][0] + 0.6, abs=1e-3)
    for k in range(1, 480):
        e = f.update(t2 + k / RATE_HZ, p[-1] + [0.6, 0, 0] + v * k / RATE_HZ, Q_LEVEL)
    assert e.velocity == pytest.approx(v, abs=0.02)


def _matrix_kalman(x, P, z, dt, prm):
    """The textbook step (F, Q, H = [1 0], R = σ_p²) on one axis, in numpy matrices."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = prm.accel_noise_density_m2_s3 * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    H = np.array([[1.0, 0.0]])
    x, P = F @ x, F @ P @ F.T + Q
    S = H @ P @ H.T + prm.position_noise_m ** 2
    K = P @ H.T / S
    return x + (K * (z - H @ x)).ravel(), (np.eye(2) - K @ H) @ P


def test_each_step_is_the_textbook_kalman_step_on_every_axis():
    """The filter's scalar form against F, Q, H, R in matrices, irregular dt, three axes."""
    prm = MocapFilterParams()
    f = MocapFilter(prm)
    rng = np.random.default_rng(5)
    t, p = 1.0, np.array([0.2, -0.1, 1.0])
    f.update(t, p, Q_LEVEL)
    xs = [np.array([p[i], 0.0]) for i in range(3)]
    P = np.diag([prm.position_noise_m ** 2, prm.max_speed_m_s ** 2])
    for _ in range(200):
        dt = float(rng.uniform(0.5, 3.0)) / RATE_HZ
        t += dt
        p = p + rng.normal(0.0, 1e-3, 3)
        est = f.update(t, p, Q_LEVEL)
        steps = [_matrix_kalman(xs[i], P, p[i], dt, prm) for i in range(3)]
        xs, P = [s[0] for s in steps], steps[0][1]
        np.testing.assert_allclose(est.position, [x[0] for x in xs], rtol=0, atol=1e-12)
        np.testing.assert_allclose(est.velocity, [x[1] for x in xs], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose([est.position_var, est.cross_var, est.velocity_var],
                                   [P[0, 0], P[0, 1], P[1, 1]], rtol=1e-9)


def test_steady_state_velocity_sigma_is_the_riccati_solution():
    """At 240 Hz the covariance settles on the discrete Riccati solution; σ_v ≈ 3.5 cm/s
    (module doc), against √2 σ_p / dt ≈ 17 cm/s for a finite difference."""
    from scipy.linalg import solve_discrete_are
    prm = MocapFilterParams()
    dt = 1.0 / RATE_HZ
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = prm.accel_noise_density_m2_s3 * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    H = np.array([[1.0, 0.0]])
    R = np.array([[prm.position_noise_m ** 2]])
    prior = solve_discrete_are(F.T, H.T, Q, R)
    post = prior - prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R) @ H @ prior
    f = MocapFilter(prm)
    for k in range(3000):
        est = f.update(1.0 + k * dt, (0.0, 0.0, 1.0), Q_LEVEL)
    assert est.velocity_var == pytest.approx(post[1, 1], rel=1e-6)
    assert est.position_var == pytest.approx(post[0, 0], rel=1e-6)
    assert 0.03 < math.sqrt(est.velocity_var) < 0.04


def test_a_pose_of_the_wrong_shape_is_refused_naming_it():
    f = MocapFilter()
    r = f.update(1.0, (0.0, 0.0), Q_LEVEL)
    assert isinstance(r, MocapRejection) and r.reason == 'invalid' and 'position' in r.detail
    r = f.update(1.0, (0.0, 0.0, 1.0), ('a', 0.0, 0.0, 1.0))
    assert isinstance(r, MocapRejection) and r.reason == 'invalid'
    assert not f.initialised

"""The simulated firmware's onboard estimate (sim/onboard.py) against closed forms: the Mahony
filter's gyro integration, accelerometer correction, bias integral and Vicon aiding; the
constant-velocity Kalman filter against the matrix Kalman equations."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aerial_manipulator.model.rotation import quat_to_euler_zyx, quat_to_matrix
from aerial_manipulator.sim.onboard import CVKalman, MahonyFilter

G = 9.81


def _angle_between(q1_xyzw, q2_xyzw) -> float:
    """Rotation angle of q1⁻¹ q2, rad."""
    return (Rotation.from_quat(q1_xyzw).inv() * Rotation.from_quat(q2_xyzw)).magnitude()


def _tilt(q_xyzw) -> float:
    """Angle between the body z axis and world up, rad."""
    return math.acos(min(1.0, quat_to_matrix(q_xyzw)[2, 2]))


def test_gyro_integration_is_the_exponential_map():
    """Zero gains: a constant body rate ω for T gives q(T) = q0 ⊗ exp(ωT/2). Over 1 s at 1 kHz
    with |ω| ≈ 1.7 rad/s the first-order step plus normalisation errs by O(|ω|³dt²T) ≈ 5e-6
    rad; bound 2e-5 rad (a sign error in any quaternion term misses by radians)."""
    f = MahonyFilter(0.0, 0.0)
    q0 = Rotation.from_euler('ZYX', [0.3, -0.2, 0.1]).as_quat()
    f.reset(tuple(q0))
    omega = np.array([0.4, -1.2, 1.1])
    dt, n = 1e-3, 1000
    for _ in range(n):
        f.update(omega, (0.0, 0.0, 0.0), dt)
    want = (Rotation.from_quat(q0) * Rotation.from_rotvec(omega * dt * n)).as_quat()
    assert _angle_between(f.quaternion, want) < 2e-5


def test_accelerometer_pulls_a_tilted_estimate_level_at_rate_kp():
    """K_i = 0, gyro 0, the accelerometer reading +g on body z (level vehicle), the estimate
    5° off in pitch: e = â × ẑ_B makes the error decay as exp(−K_p t) for small angles, so
    after t = 2/K_p the tilt is e⁻² of the start; bound ±5 % (sin e ≈ e at 5°)."""
    kp = 2.0
    f = MahonyFilter(kp, 0.0)
    f.reset(tuple(Rotation.from_euler('y', 5.0, degrees=True).as_quat()))
    tilt0 = _tilt(f.quaternion)
    dt = 1e-3
    for _ in range(int(round(2.0 / kp / dt))):
        f.update((0.0, 0.0, 0.0), (0.0, 0.0, G), dt)
    assert _tilt(f.quaternion) / tilt0 == pytest.approx(math.exp(-2.0), rel=0.05)


def test_integral_takes_out_a_gyro_bias():
    """A constant gyro bias b on x with the vehicle level and still: the PI correction's
    integral settles at −b and the tilt error at zero (within 1e-4 rad after 60 s at
    K_p 1, K_i 0.5: the slowest pole of s² + K_p s + K_i decays as e^{−0.5 t})."""
    b = 0.02
    f = MahonyFilter(1.0, 0.5)
    dt = 2e-3
    for _ in range(int(60.0 / dt)):
        f.update((b, 0.0, 0.0), (0.0, 0.0, G), dt)
    assert _tilt(f.quaternion) < 1e-4
    assert f._i[0] == pytest.approx(-b, rel=1e-3)


@pytest.mark.parametrize('angle_deg, fraction', [(2.0, 0.1), (30.0, 0.5), (120.0, 1.0)])
def test_vicon_aiding_rotates_by_the_stated_fraction(angle_deg, fraction):
    """``correct_attitude`` turns the estimate about the error's axis by 2·atan(f·sin(θ/2))
    (q ⊗ (1, f·vec(e)) normalised), toward the measurement; −q_m (the same rotation) gives
    the same result. Bound 1e-12 rad."""
    q_est = Rotation.from_euler('ZYX', [0.5, 0.1, -0.2])
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    err = Rotation.from_rotvec(axis * math.radians(angle_deg))
    q_meas = (q_est * err).as_quat()
    theta = math.radians(angle_deg)
    want = (q_est * Rotation.from_rotvec(axis * 2.0 * math.atan(fraction * math.sin(theta / 2))))
    for q_m in (q_meas, -q_meas):
        f = MahonyFilter(0.0, 0.0)
        f.reset(tuple(q_est.as_quat()))
        f.correct_attitude(tuple(q_m), fraction)
        assert _angle_between(f.quaternion, want.as_quat()) < 1e-12


def test_euler_and_rotation_match_the_model_conventions():
    """``euler`` and ``rotate_to_world`` are model.rotation's ZYX angles and R (x, y, z, w
    order) of the estimate, to 1e-12, over random attitudes."""
    rng = np.random.default_rng(3)
    f = MahonyFilter(0.0, 0.0)
    for q in Rotation.random(50, random_state=4).as_quat():
        f.reset(tuple(q))
        np.testing.assert_allclose(f.euler(), quat_to_euler_zyx(q), atol=1e-12)
        v = rng.normal(size=3)
        np.testing.assert_allclose(f.rotate_to_world(v), quat_to_matrix(q) @ v, atol=1e-12)


def _matrix_kalman(p, v, P, steps, qa, rp):
    """The textbook filter per axis: F = [[1, dt], [0, 1]], B = [dt²/2, dt], Q = qa·B Bᵀ
    (white acceleration, piecewise constant), H = [1, 0], R = rp."""
    x = np.array([p, v], dtype=float)
    P = np.array(P, dtype=float)
    for kind, val, dt in steps:
        if kind == 'predict':
            F = np.array([[1.0, dt], [0.0, 1.0]])
            B = np.array([0.5 * dt * dt, dt])
            x = F @ x + B * val
            P = F @ P @ F.T + qa * np.outer(B, B)
        else:
            H = np.array([1.0, 0.0])
            K = P @ H / (H @ P @ H + rp)
            x = x + K * (val - x[0])
            P = (np.eye(2) - np.outer(K, H)) @ P
    return x, P


def test_cv_kalman_is_the_matrix_kalman_filter():
    """Per axis, predict/correct equal the matrix Kalman equations (state, covariance) over a
    random sequence of steps of varying dt; bound 1e-9 relative (round-off)."""
    rng = np.random.default_rng(8)
    qa, rp = 2.0, 0.002
    kf = CVKalman(qa, rp)
    kf.reset((0.1, -0.2, 1.0), (0.0, 0.3, 0.0))
    steps = []
    for _ in range(300):
        if rng.random() < 0.7:
            dt = float(rng.choice([1e-3, 1e-3, 2e-3, 1e-2]))
            a = rng.normal(0.0, 1.0, 3)
            kf.predict(a, dt)
            steps.append(('predict', a, dt))
        else:
            z = rng.normal(0.0, 0.5, 3)
            kf.correct(z)
            steps.append(('correct', z, None))
    for i, (p0, v0) in enumerate(((0.1, 0.0), (-0.2, 0.3), (1.0, 0.0))):
        axis_steps = [(k, val[i], dt) for k, val, dt in steps]
        x, P = _matrix_kalman(p0, v0, [[1e-4, 0.0], [0.0, 1e-4]], axis_steps, qa ** 2, rp ** 2)
        assert kf.p[i] == pytest.approx(x[0], rel=1e-9, abs=1e-12)
        assert kf.v[i] == pytest.approx(x[1], rel=1e-9, abs=1e-12)
        ppp, ppv, pvv = kf.P[i]
        np.testing.assert_allclose([ppp, ppv, pvv], [P[0, 0], P[0, 1], P[1, 1]], rtol=1e-9,
                                   atol=1e-15)


def test_cv_kalman_finds_the_velocity_from_positions_alone():
    """A vehicle moving at 0.5 m/s on x, Vicon positions at 100 Hz without noise, no
    acceleration: the velocity estimate (started at 0) is within 1 mm/s of 0.5 after 3 s
    (the filter's gain settles within a few hundred ms at these noises)."""
    kf = CVKalman(2.0, 0.002)
    dt = 1e-3
    for k in range(1, 3001):
        kf.predict((0.0, 0.0, 0.0), dt)
        if k % 10 == 0:
            kf.correct((0.5 * k * dt, 0.0, 0.0))
    assert kf.v[0] == pytest.approx(0.5, abs=1e-3)
    assert abs(kf.v[1]) < 1e-12 and abs(kf.v[2]) < 1e-12

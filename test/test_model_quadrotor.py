"""Rigid-body equations of motion (thesis 2.1.2, 2.1.3) and the SO(3) integrator step."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.quadrotor import RigidBody, RigidBodyState, exp_so3
from aerial_manipulator.model.rotation import euler_zyx_to_matrix, rot_y
from aerial_manipulator.vehicle_config import load_vehicle_config

G = 9.80665


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def body(cfg):
    return RigidBody.from_config(cfg)


def test_hover_and_tilted_thrust(cfg, body):
    assert body.mass_kg == pytest.approx(cfg.total_mass_kg)
    np.testing.assert_allclose(body.translational_acceleration(body.mass_kg * G, np.eye(3)),
                               0.0, atol=1e-12)
    R = euler_zyx_to_matrix(0.0, 0.3, 0.0)           # nose down 0.3 rad: thrust tips forward
    a = body.translational_acceleration(2.0 * body.mass_kg * G, R)
    np.testing.assert_allclose(a, [2 * G * math.sin(0.3), 0.0, 2 * G * math.cos(0.3) - G],
                               rtol=1e-12)


def test_angular_acceleration_diagonal_matches_printed_form():
    I = np.diag([2e-4, 3e-4, 5e-4])
    body = RigidBody(0.3, I)
    p, q, r, u = 1.0, -2.0, 0.5, np.array([1e-3, -2e-3, 5e-4])
    printed = [((I[1, 1] - I[2, 2]) * q * r + u[0]) / I[0, 0],
               ((I[2, 2] - I[0, 0]) * p * r + u[1]) / I[1, 1],
               ((I[0, 0] - I[1, 1]) * p * q + u[2]) / I[2, 2]]
    np.testing.assert_allclose(body.angular_acceleration((p, q, r), u), printed, rtol=1e-12)


def test_angular_acceleration_full_inertia(cfg, body):
    inertia = cfg.quadrotor.inertia_kg_m2
    p, q, r, mq = 0.7, 0.2, -1.3, 4e-4
    printed_pitch = ((inertia.zz - inertia.xx) * p * r + inertia.xz * (r * r - p * p) + mq) \
        / inertia.yy
    assert body.angular_acceleration((p, q, r), (0.0, mq, 0.0))[1] == \
        pytest.approx(printed_pitch, rel=1e-12)


def test_exp_map_matches_scipy():
    rng = np.random.default_rng(4)
    for phi in list(rng.normal(0, 1.5, (10, 3))) + [np.array([1e-6, -2e-6, 3e-7])]:
        np.testing.assert_allclose(exp_so3(phi), Rotation.from_rotvec(phi).as_matrix(),
                                   atol=1e-14)


def test_step_constant_rate_is_exact(body):
    """About the principal y axis with no moment, Ω is constant and R(t) = Ry(q t)."""
    state = RigidBodyState(np.zeros(3), np.zeros(3), np.eye(3), np.array([0.0, 1.5, 0.0]))
    for _ in range(1000):
        state = body.step(state, 0.0, np.zeros(3), 1e-3)
    np.testing.assert_allclose(state.rotation, rot_y(1.5), atol=1e-12)
    np.testing.assert_allclose(state.position, [0.0, 0.0, -0.5 * G], rtol=1e-12)  # free fall


def test_step_torque_free_tumble_against_solve_ivp(cfg, body):
    """Full inertia, tumbling: attitude and rates match a tight scipy solution; R ∈ SO(3);
    angular momentum in the world frame and kinetic energy are conserved."""
    w0 = np.array([3.0, -1.0, 2.0])
    I, Iinv = body.inertia, body.inertia_inv

    def rhs(t, y):
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate([(R @ np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]],
                                              [-w[1], w[0], 0]])).ravel(),
                               Iinv @ (-np.cross(w, I @ w))])
    sol = solve_ivp(rhs, (0, 1.0), np.concatenate([np.eye(3).ravel(), w0]), rtol=1e-12,
                    atol=1e-12)
    state = RigidBodyState(np.zeros(3), np.zeros(3), np.eye(3), w0)
    for _ in range(1000):
        state = body.step(state, 0.0, np.zeros(3), 1e-3)
    np.testing.assert_allclose(state.rotation, sol.y[:9, -1].reshape(3, 3), atol=1e-4)
    np.testing.assert_allclose(state.omega, sol.y[9:, -1], atol=1e-4)
    np.testing.assert_allclose(state.rotation.T @ state.rotation, np.eye(3), atol=1e-13)
    h0, h1 = I @ w0, state.rotation @ I @ state.omega
    np.testing.assert_allclose(h1, h0, rtol=1e-5)
    assert state.omega @ I @ state.omega == pytest.approx(w0 @ I @ w0, rel=1e-5)


def test_step_rejects_bad_input(body):
    state = RigidBodyState.at_rest()
    with pytest.raises(InputError, match='thrust'):
        body.step(state, math.nan, np.zeros(3), 1e-3)
    with pytest.raises(InputError, match='moment'):
        body.step(state, 1.0, np.zeros(2), 1e-3)
    with pytest.raises(InputError, match='dt'):
        body.step(state, 1.0, np.zeros(3), 0.0)
    with pytest.raises(InputError, match='positive definite'):
        RigidBody(0.3, np.diag([1.0, -1.0, 1.0]))
    np.testing.assert_allclose(state.quaternion, [0, 0, 0, 1])

"""Geometric SE(3) controller (thesis 3.2.2): error definitions, the derived feed-forward term,
recovery from 170°, and a 1 m / 1 rad/s circle on the nonlinear rigid body."""
import math

import numpy as np
import pytest

from aerial_manipulator.control.geometric import (GeometricController, GeometricSetpoint,
                                                  VehicleState, desired_rotation)
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.quadrotor import RigidBody, RigidBodyState, exp_so3
from aerial_manipulator.model.rotation import hat, rot_x, rot_y, rot_z
from aerial_manipulator.vehicle_config import load_vehicle_config

DT = 0.002          # geometric.rate_hz = 500
SUB = 2


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def hover(p):
    return GeometricSetpoint(np.asarray(p, float), np.zeros(3), np.zeros(3), 0.0)


def as_state(s: RigidBodyState) -> VehicleState:
    return VehicleState(s.position, s.velocity, s.rotation, s.omega)


def fly(cfg, state, setpoint_at, t_end):
    """Controller at 500 Hz on the rigid body; returns (t, positions, attitude error angles,
    tilt angles) sampled at every control step."""
    body = RigidBody.from_config(cfg)
    ctl = GeometricController.from_config(cfg, body.mass_kg, body.inertia)
    ts, ps, errs, tilts = [], [], [], []
    for k in range(int(round(t_end / DT))):
        sp = setpoint_at(k * DT)
        thrust, moment = ctl.update(sp, as_state(state))
        ts.append(k * DT)
        ps.append(state.position - sp.position)
        rel = ctl.R_d.T @ state.rotation
        errs.append(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0))))
        tilts.append(math.acos(max(-1.0, min(1.0, state.rotation[2, 2]))))
        for _ in range(SUB):
            state = body.step(state, thrust, moment, DT / SUB)
    return np.array(ts), np.array(ps), np.array(errs), np.array(tilts)


def test_hover_thrust_and_zero_errors(cfg):
    ctl = GeometricController.from_config(cfg)
    thrust, m = ctl.update(hover([0.0, 0.0, 1.0]), VehicleState(
        np.array([0.0, 0.0, 1.0]), np.zeros(3), np.eye(3), np.zeros(3)))
    assert thrust == pytest.approx(cfg.total_mass_kg * 9.80665, rel=1e-12)
    np.testing.assert_allclose(m, 0.0, atol=1e-15)


def test_attitude_error_sign_and_size(cfg):
    """R = R_d Ry(ε) gives e_R = sin ε e_y: actual relative to desired, so u_θ = −K_R sin ε."""
    ctl = GeometricController.from_config(cfg)
    eps = 0.3
    _, m = ctl.update(hover([0.0, 0.0, 0.0]), VehicleState(
        np.zeros(3), np.zeros(3), rot_y(eps), np.zeros(3)))
    np.testing.assert_allclose(ctl.e_r, [0.0, math.sin(eps), 0.0], atol=1e-12)
    assert m[1] == pytest.approx(-cfg.geometric.k_r_nm_per_rad[1] * math.sin(eps), rel=1e-12)


def test_desired_rotation_follows_force_and_yaw():
    R_d = desired_rotation(np.array([1.0, 0.0, 9.81]), 0.4)
    np.testing.assert_allclose(R_d.T @ R_d, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R_d[:, 2], np.array([1.0, 0.0, 9.81]) / math.hypot(1.0, 9.81))
    # x_C = (cos ψ_d, sin ψ_d, 0) lies in the plane of x_Bd and z_Bd, on the x_Bd side
    x_c = np.array([math.cos(0.4), math.sin(0.4), 0.0])
    assert R_d[:, 1] @ x_c == pytest.approx(0.0, abs=1e-12)
    assert R_d[:, 0] @ x_c > 0.9
    with pytest.raises(InputError, match='F_d is zero'):
        desired_rotation(np.zeros(3), 0.0)


def test_feedforward_term_gives_lee_error_dynamics(cfg):
    """With Ω_d, Ω̇_d ≠ 0, the moment makes 𝓘 ė_Ω = −K_R e_R − K_Ω e_Ω (finite difference of
    e_Ω = Ω − RᵀR_dΩ_d along the motion): checks the term the thesis prints garbled."""
    body = RigidBody.from_config(cfg)
    ctl = GeometricController.from_config(cfg, body.mass_kg, body.inertia)
    R = rot_z(0.3) @ rot_y(0.2) @ rot_x(-0.1)
    w = np.array([0.4, -0.7, 0.9])
    w_d, wdot_d = np.array([1.1, 0.5, -0.8]), np.array([-3.0, 2.0, 4.0])
    sp = GeometricSetpoint(np.array([0.1, -0.2, 1.0]), np.zeros(3), np.zeros(3), 0.5,
                           omega_d=w_d, omega_dot_d=wdot_d)
    _, m = ctl.update(sp, VehicleState(np.array([0.0, 0.0, 1.0]), np.zeros(3), R, w))
    R_d = ctl.R_d
    w_dot = body.angular_acceleration(w, m)

    def e_omega(h):
        Rh = R @ exp_so3(w * h + 0.5 * w_dot * h * h)
        Rdh = R_d @ exp_so3(w_d * h + 0.5 * wdot_d * h * h)
        return (w + w_dot * h) - Rh.T @ Rdh @ (w_d + wdot_d * h)

    h = 1e-6
    e_dot = (e_omega(h) - e_omega(-h)) / (2 * h)
    g = ctl.gains
    expected = -g.k_r * ctl.e_r - g.k_omega * ctl.e_omega
    np.testing.assert_allclose(body.inertia @ e_dot, expected, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize('axis', ['x', 'y'])
def test_recovers_from_170_degree_attitude_error(cfg, axis):
    """Near-inverted start at a hover setpoint: the attitude error falls monotonically while
    the vehicle flips (first 0.7 s), is < 0.03 rad from 5 s on, and the position is back
    within 2 cm of the setpoint from 5 s on (it falls ~3.4 m and drifts while upside down).
    With the x/y position loop at ω = 3 rad/s (vehicle.yaml) the return is faster — 0.6 cm
    at 5 s, where the former 2 rad/s loop was allowed 5 cm — and still braking at 4 s, when
    the attitude error to the moving R_d is 0.068 rad (measured; 0.012 rad from 5 s)."""
    R0 = rot_x(math.radians(170.0)) if axis == 'x' else rot_y(math.radians(170.0))
    state = RigidBodyState(np.array([0.0, 0.0, 2.0]), np.zeros(3), R0, np.zeros(3))
    t, p, err, tilt = fly(cfg, state, lambda _t: hover([0.0, 0.0, 2.0]), 6.0)
    t_level = t[np.argmax(tilt < 0.05)]
    print(f'170 deg about {axis}: first level after {t_level:.2f} s, '
          f'height lost {-np.min(p[:, 2]):.2f} m, largest drift {np.max(np.abs(p)):.2f} m')
    assert err[0] == pytest.approx(math.radians(170.0), abs=1e-6)
    assert np.all(np.diff(err[t < 0.7]) < 0.0)
    assert np.all(err[t >= 5.0] < 0.03)
    assert np.all(np.linalg.norm(p[t >= 5.0], axis=1) < 0.02)


def test_tracks_a_one_metre_circle_at_one_rad_s(cfg):
    """x_d = (cos t, sin t, 1), with v_d and ẍ_d; started on the circle: after 2 s the
    position error stays below 6 cm (stated bound; ~4.6 cm measured, printed)."""
    def circle(t):
        c, s = math.cos(t), math.sin(t)
        return GeometricSetpoint(np.array([c, s, 1.0]), np.array([-s, c, 0.0]),
                                 np.array([-c, -s, 0.0]), 0.0)
    state = RigidBodyState(np.array([1.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.eye(3),
                           np.zeros(3))
    t, p, _, _ = fly(cfg, state, circle, 2 * math.pi + 2.0)
    err = np.linalg.norm(p, axis=1)
    worst = float(np.max(err[t >= 2.0]))
    print(f'circle: max position error after 2 s = {worst * 100:.2f} cm')
    assert worst < 0.06
    assert float(np.max(err)) < 0.15


def test_bad_inputs_are_named(cfg):
    ctl = GeometricController.from_config(cfg)
    good = VehicleState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3))
    with pytest.raises(InputError, match='setpoint.velocity must have shape'):
        ctl.update(GeometricSetpoint(np.zeros(3), np.zeros(2), np.zeros(3), 0.0), good)
    with pytest.raises(InputError, match='state.R must be finite'):
        ctl.update(hover([0.0, 0.0, 0.0]), VehicleState(np.zeros(3), np.zeros(3),
                                                         np.full((3, 3), np.nan), np.zeros(3)))
    with pytest.raises(InputError, match='setpoint.yaw must be finite'):
        ctl.update(GeometricSetpoint(np.zeros(3), np.zeros(3), np.zeros(3), math.inf), good)
    assert np.allclose(hat([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))

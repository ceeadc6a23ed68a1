"""PI baseline (thesis 3.2.1, eq. 3.1): closed-loop step response, anti-windup, reset."""
import math

import numpy as np
import pytest
import scipy.linalg

from aerial_manipulator.control.l1_design import closed_loop_matrices
from aerial_manipulator.control.pi_baseline import PIBaseline, PIGains, wrap_angle
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.quadrotor import RigidBody, RigidBodyState
from aerial_manipulator.model.rotation import euler_zyx_to_matrix, matrix_to_euler_zyx
from aerial_manipulator.vehicle_config import load_vehicle_config

DT = 0.002          # the 500 Hz loop
SUB = 4             # rigid-body sub-steps per control step (moment held, ZOH)


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def fly_attitude_step(cfg, step_rad, axis, t_end):
    """PIBaseline at 500 Hz on the rigid body (hover thrust, no gravity torque); returns
    (t, angle of ``axis``, rate of ``axis``)."""
    body = RigidBody.from_config(cfg)
    pi = PIBaseline.from_config(cfg)
    state = RigidBodyState.at_rest()
    ref = np.zeros(3)
    ref[axis] = step_rad
    thrust = body.mass_kg * body.gravity_m_s2
    ts, ang, rate = [], [], []
    for k in range(int(round(t_end / DT))):
        att = np.array(matrix_to_euler_zyx(state.rotation))
        ts.append(k * DT)
        ang.append(att[axis])
        rate.append(state.omega[axis])
        m = pi.update(ref, att, state.omega, DT)
        for _ in range(SUB):
            state = body.step(state, thrust, m, DT / SUB)
    return np.array(ts), np.array(ang), np.array(rate)


def linear_step(a_m, b_r, step_rad, t):
    """θ(t) of ẋ = A_m x + B_r r for r = step (exact, matrix exponential)."""
    x_inf = -np.linalg.solve(a_m, b_r[:, 0] * step_rad)
    return np.array([x_inf[0] - (scipy.linalg.expm(a_m * tk) @ x_inf)[0] for tk in t])


@pytest.mark.parametrize('axis, j_name, t_end', [(1, 'yy', 3.0), (0, 'xx', 3.0), (2, 'zz', 8.0)])
def test_step_response_matches_linear_closed_loop(cfg, axis, j_name, t_end):
    """Thesis fig. 5.1: the implemented discrete cascade on the nonlinear rigid body follows
    the continuous closed loop ẋ = A_m x + B_r r within 1 % of the step (measured ~0.5 %:
    the 500 Hz sampling and the small I_xz coupling are the difference)."""
    step = 0.2
    t, ang, _ = fly_attitude_step(cfg, step, axis, t_end)
    g = PIGains.from_config(cfg).axis(axis)
    j0 = getattr(cfg.quadrotor.inertia_kg_m2, j_name)
    a_m, b_r, _ = closed_loop_matrices(j0, **g)
    pred = linear_step(a_m, b_r, step, t)
    err = np.max(np.abs(ang - pred))
    print(f'axis {axis}: max |angle - linear prediction| = {err / step:.2%} of the step')
    assert err < 0.01 * step
    assert ang[-1] == pytest.approx(step, rel=0.05)      # integrators remove the error
    assert np.max(ang) > 1.0 * step                       # the prediction overshoots; so do we


def test_printed_am22_would_not_match(cfg):
    """The flown step response tells the derived A_m(2,2) = k_P1 (k_D − 1)/J0 from the thesis'
    printed k_P1 k_D / J0: the derived form predicts the flight within 1 % of the step, the
    printed one misses it by more than 10 % (bound: 10× the derived form's bound; a printed
    form that is unstable diverges from the flight and misses by far more)."""
    step = 0.2
    t, ang, _ = fly_attitude_step(cfg, step, 1, 1.5)
    g = PIGains.from_config(cfg).axis(1)
    j0 = cfg.quadrotor.inertia_kg_m2.yy
    a_m, b_r, _ = closed_loop_matrices(j0, **g)
    a_bad = a_m.copy()
    a_bad[1, 1] = g['k_p1'] * g['k_d'] / j0
    assert a_bad[1, 1] != pytest.approx(a_m[1, 1], rel=0.1)     # the two forms differ here
    assert np.max(np.abs(ang - linear_step(a_m, b_r, step, t))) < 0.01 * step
    assert np.max(np.abs(ang - linear_step(a_bad, b_r, step, t))) > 0.1 * step


def test_anti_windup_clamps_integrators(cfg):
    """A held error drives each integrator to its clamp, not past it, and it unwinds."""
    pi = PIBaseline.from_config(cfg)
    g = pi.gains
    ref = np.array([0.3, -0.3, 0.3])
    for _ in range(5000):                                 # 10 s stuck against the error
        m = pi.update(ref, np.zeros(3), np.zeros(3), DT)
    np.testing.assert_allclose(pi.attitude_integral, np.sign(ref) * g.attitude_integral_limit)
    np.testing.assert_allclose(pi.rate_integral, np.sign(ref) * g.rate_integral_limit)
    q_c = g.k_p2 * ref + g.k_i2 * pi.attitude_integral
    np.testing.assert_allclose(pi.rate_command, q_c)
    np.testing.assert_allclose(m, g.k_p1 * q_c + g.k_i1 * pi.rate_integral)
    for _ in range(50):                                   # reversed error: leaves the clamp
        pi.update(-ref, np.zeros(3), np.zeros(3), DT)
    assert np.all(np.abs(pi.attitude_integral) < g.attitude_integral_limit)
    assert np.all(np.abs(pi.attitude_integral) > 0.5 * g.attitude_integral_limit)


def test_discrete_law_one_step(cfg):
    """One update is backward-Euler eq. 3.1 (module doc), checked by hand on pitch."""
    pi = PIBaseline.from_config(cfg)
    g = pi.gains.axis(1)
    m = pi.update([0.0, 0.1, 0.0], [0.0, 0.02, 0.0], [0.0, 0.5, 0.0], DT)
    x2 = 0.08 * DT
    q_c = g['k_p2'] * 0.08 + g['k_i2'] * x2 + g['k_d'] * 0.5
    x1 = (q_c - 0.5) * DT
    assert m[1] == pytest.approx(g['k_p1'] * (q_c - 0.5) + g['k_i1'] * x1, rel=1e-12)
    assert pi.rate_integral[1] == pytest.approx(x1, rel=1e-12)
    assert pi.attitude_integral[1] == pytest.approx(x2, rel=1e-12)
    assert m[0] == 0.0 and m[2] == 0.0


def test_reset_and_preset(cfg):
    pi = PIBaseline.from_config(cfg)
    for _ in range(100):
        pi.update([0.1, 0.1, 0.1], np.zeros(3), np.zeros(3), DT)
    assert np.all(pi.rate_integral != 0) and np.all(pi.attitude_integral != 0)
    pi.reset()
    assert np.all(pi.rate_integral == 0) and np.all(pi.attitude_integral == 0)
    assert np.all(pi.rate_command == 0)
    pi.reset(rate_integral=[0.1, 9.0, -9.0], attitude_integral=[0.0, 0.2, -5.0])
    lim1, lim2 = pi.gains.rate_integral_limit, pi.gains.attitude_integral_limit
    np.testing.assert_allclose(pi.rate_integral, [0.1, lim1[1], -lim1[2]])
    np.testing.assert_allclose(pi.attitude_integral, [0.0, 0.2, -lim2[2]])


def test_yaw_error_wraps_the_short_way(cfg):
    pi = PIBaseline.from_config(cfg)
    m = pi.update([0.0, 0.0, math.pi - 0.1], [0.0, 0.0, -math.pi + 0.1], np.zeros(3), DT)
    assert m[2] < 0.0                                     # -0.2 rad the short way, not +6.08
    assert wrap_angle(2 * math.pi - 0.2) == pytest.approx(-0.2)


@pytest.mark.parametrize('kwargs, match', [
    (dict(attitude_ref=[0.0, 0.0]), 'attitude_ref must have shape'),
    (dict(attitude=[0.0, math.nan, 0.0]), 'attitude must be finite'),
    (dict(rates=[[0.0, 0.0, 0.0]]), 'rates must have shape'),
    (dict(dt=0.0), 'dt must be > 0'),
    (dict(dt=2.0), 'dt must be <= 1 s'),
])
def test_bad_inputs_are_named(cfg, kwargs, match):
    pi = PIBaseline.from_config(cfg)
    args = dict(attitude_ref=np.zeros(3), attitude=np.zeros(3), rates=np.zeros(3), dt=DT)
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        pi.update(**args)


def test_rotation_convention_used_by_the_test():
    """The rigid-body test reads back ZYX angles from R = Rz Ry Rx (sanity of the harness)."""
    R = euler_zyx_to_matrix(0.1, -0.2, 0.3)
    assert matrix_to_euler_zyx(R) == pytest.approx((0.1, -0.2, 0.3))

"""Position loop (100 Hz) over the PI baseline (500 Hz) on the rigid body: hover, 1 m steps,
and the sign of the tilt against the demanded acceleration."""
import math

import numpy as np
import pytest

from aerial_manipulator.control.pi_baseline import PIBaseline
from aerial_manipulator.control.position import PositionPI
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.quadrotor import RigidBody, RigidBodyState
from aerial_manipulator.model.rotation import euler_zyx_to_matrix, matrix_to_euler_zyx
from aerial_manipulator.vehicle_config import load_vehicle_config

DT_ATT = 0.002      # 500 Hz attitude loops
DIV_POS = 5         # position loop every 5th attitude step: 100 Hz
SUB = 2             # rigid-body sub-steps per attitude step


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def fly(cfg, start, target, t_end, yaw_ref=0.0):
    """Cascade on the rigid body from rest at ``start``, heading ``yaw_ref``; returns
    (t, positions, max tilt)."""
    body = RigidBody.from_config(cfg)
    pos_loop = PositionPI.from_config(cfg, body.mass_kg)
    att_loop = PIBaseline.from_config(cfg)
    state = RigidBodyState(np.asarray(start, dtype=float), np.zeros(3),
                           euler_zyx_to_matrix(0.0, 0.0, yaw_ref), np.zeros(3))
    thrust, att_ref = body.mass_kg * body.gravity_m_s2, np.zeros(3)
    ts, ps, tilt = [], [], 0.0
    for k in range(int(round(t_end / DT_ATT))):
        att = np.array(matrix_to_euler_zyx(state.rotation))
        if k % DIV_POS == 0:
            thrust, att_ref = pos_loop.update(target, state.position, state.velocity, yaw_ref,
                                              att[2], DT_ATT * DIV_POS)
            ts.append(k * DT_ATT)
            ps.append(state.position.copy())
        m = att_loop.update(att_ref, att, state.omega, DT_ATT)
        for _ in range(SUB):
            state = body.step(state, thrust, m, DT_ATT / SUB)
        tilt = max(tilt, math.acos(min(1.0, state.rotation[2, 2])))
    return np.array(ts), np.array(ps), tilt


def test_hover_holds_position(cfg):
    t, p, tilt = fly(cfg, [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 3.0)
    assert np.max(np.abs(p - [0.0, 0.0, 1.0])) < 1e-6
    assert tilt < 1e-6


@pytest.mark.parametrize('axis, yaw', [(0, 0.0), (1, 0.0), (2, 0.0), (0, 1.2)])
def test_one_metre_step(cfg, axis, yaw):
    """A 1 m step settles within 3 cm in 6 s, overshoots < 25 %, keeps the tilt limit, and
    the other axes stay within 3 cm (also with the vehicle yawed 1.2 rad)."""
    start = np.array([0.0, 0.0, 1.0])
    target = start.copy()
    target[axis] += 1.0
    t, p, tilt = fly(cfg, start, target, 8.0, yaw_ref=yaw)
    after = t >= 6.0
    print(f'axis {axis} yaw {yaw}: overshoot {np.max(p[:, axis]) - target[axis]:.3f} m, '
          f'error at 6-8 s {np.max(np.abs(p[after] - target)):.4f} m, max tilt {tilt:.3f} rad')
    assert np.max(np.abs(p[after] - target)) < 0.03
    assert np.max(p[:, axis]) - target[axis] < 0.25
    assert tilt <= cfg.position_pi.tilt_limit_rad + 0.05
    others = [i for i in range(3) if i != axis]
    assert np.max(np.abs(p[:, others] - start[others])) < 0.03


@pytest.mark.parametrize('yaw', [0.0, 0.7, -2.5])
def test_tilt_points_the_thrust_along_the_demanded_acceleration(cfg, yaw):
    """z_B = R e_z of the returned (φ_c, θ_c, ψ) is parallel to a_d, and +x (heading)
    acceleration needs θ_c > 0 (nose down)."""
    loop = PositionPI.from_config(cfg)
    for err in ([0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.1, -0.15, 0.05]):
        loop.reset()
        probe = PositionPI.from_config(cfg)
        a_d = probe.desired_acceleration(err, np.zeros(3), np.zeros(3), 0.01)
        thrust, ref = loop.update(err, np.zeros(3), np.zeros(3), yaw, yaw, 0.01)
        z_b = euler_zyx_to_matrix(ref[0], ref[1], yaw)[:, 2]
        np.testing.assert_allclose(z_b, a_d / np.linalg.norm(a_d), atol=1e-12)
        assert thrust == pytest.approx(loop.mass_kg * np.linalg.norm(a_d), rel=1e-12)
    loop.reset()
    c, s = math.cos(yaw), math.sin(yaw)
    _, ref = loop.update([0.2 * c, 0.2 * s, 0.0], np.zeros(3), np.zeros(3), yaw, yaw, 0.01)
    # (the per-axis clipped integrand of the first step tilts a' by < 1e-5 rad off-axis)
    assert ref[1] > 0.05 and abs(ref[0]) < 1e-4           # forward: nose down
    loop.reset()
    _, ref = loop.update([-0.2 * s, 0.2 * c, 0.0], np.zeros(3), np.zeros(3), yaw, yaw, 0.01)
    assert ref[0] < -0.05 and abs(ref[1]) < 1e-4          # left: roll negative


def test_tilt_limit_and_integral_clamp(cfg):
    loop = PositionPI.from_config(cfg)
    for _ in range(1000):
        thrust, ref = loop.update([50.0, 0.0, 1.0], [0.0, 0.0, 1.0], np.zeros(3), 0.0, 0.0, 0.01)
    assert ref[1] == pytest.approx(cfg.position_pi.tilt_limit_rad, rel=1e-12)
    assert loop.integral[0] == pytest.approx(cfg.position_pi.integral_limit_m_s[0])
    assert thrust == pytest.approx(loop.mass_kg * 9.80665 / math.cos(ref[1]), rel=1e-12)
    loop.reset()
    assert np.all(loop.integral == 0.0)


def test_bad_inputs_are_named(cfg):
    loop = PositionPI.from_config(cfg)
    with pytest.raises(InputError, match='pos_ref must have shape'):
        loop.update([0.0, 0.0], np.zeros(3), np.zeros(3), 0.0, 0.0, 0.01)
    with pytest.raises(InputError, match='vel must be finite'):
        loop.update(np.zeros(3), np.zeros(3), [0.0, math.inf, 0.0], 0.0, 0.0, 0.01)
    with pytest.raises(InputError, match='yaw must be finite'):
        loop.update(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, math.nan, 0.01)
    with pytest.raises(InputError, match='dt must be > 0'):
        loop.update(np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0, -0.01)


def test_unchecked_path_is_update(cfg):
    """``update_unchecked`` (the path the simulated firmware flies, sim/firmware.py) equals
    ``update`` step for step, integral included, over 2000 random steps that reach every
    branch: errors inside and beyond the integration band, the integral clamp, the tilt
    limit, the 0.1 g thrust floor and the thrust ceiling. Bound 1e-12 relative (the same
    operations in another order of evaluation)."""
    rng = np.random.default_rng(5)
    checked, fast = PositionPI.from_config(cfg), PositionPI.from_config(cfg)
    hit = {'band': 0, 'clamp': 0, 'tilt': 0, 'floor': 0, 'ceiling': 0}
    for k in range(2000):
        scale = 10.0 ** rng.uniform(-3, 1.5)          # errors from 1 mm to 30 m
        pos_ref, pos = rng.normal(0, scale, 3), rng.normal(0, scale, 3)
        vel = rng.normal(0, scale, 3)
        yaw_ref, yaw = rng.uniform(-math.pi, math.pi, 2)
        dt = rng.choice([0.01, 0.01, 0.02, 0.5])
        t1, att1 = checked.update(pos_ref, pos, vel, yaw_ref, yaw, dt)
        t2, att2 = fast.update_unchecked(pos_ref.tolist(), pos.tolist(), vel.tolist(),
                                         float(yaw_ref), float(yaw), float(dt))
        assert t2 == pytest.approx(t1, rel=1e-12, abs=1e-12), k
        np.testing.assert_allclose(att2, att1, rtol=1e-12, atol=1e-12, err_msg=str(k))
        np.testing.assert_allclose(fast.integral, checked.integral, rtol=1e-12, atol=1e-15)
        e = pos_ref - pos
        hit['band'] += bool(np.any(np.abs(e) > checked.integration_band_m))
        hit['clamp'] += bool(np.any(np.abs(checked.integral) >= checked.integral_limit))
        # the thrust's tilt from vertical: cos(tilt) = cos φ cos θ
        hit['tilt'] += math.cos(att1[0]) * math.cos(att1[1]) <= \
            math.cos(checked.tilt_limit_rad) + 1e-9
        hit['floor'] += t1 < 0.2 * checked.mass_kg * checked.gravity
        hit['ceiling'] += t1 == checked.max_thrust_n
    assert all(n > 0 for n in hit.values()), hit

"""Payload map (thesis fig. 4.4): each limit against its closed form, hang-down and full reach."""
import math

import numpy as np
import pytest

from aerial_manipulator.design.payload_map import (
    LIMIT_NAMES, PayloadModel, compute_payload_map, payload_limits, pitch_authority_nm,
    required_pitch_moment_nm, static_joint_torques)
from aerial_manipulator.design.workspace import JointLimits, feasible_mask
from aerial_manipulator.model.manipulator import GRAVITY_M_S2 as G
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.mixing import Mixer
from aerial_manipulator.vehicle_config import load_vehicle_config

CFG = load_vehicle_config()


def _empty_mass(cfg):
    m = cfg.manipulator
    return cfg.quadrotor.mass_kg + m.servo_mass_kg + m.link1.mass_kg + m.link2.mass_kg


def _authority_closed_form(cfg, thrust_n):
    """Front pair and back pair at their limits: A(T) = √2 L min(T/2 − 2 f_min, 2 f_max − T/2)."""
    q = cfg.quadrotor
    f_max = q.max_rotor_thrust_n
    f_min = q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_min_rad_s ** 2
    t = np.asarray(thrust_n)
    return math.sqrt(2.0) * q.arm_length_m * np.minimum(t / 2 - 2 * f_min, 2 * f_max - t / 2)


def _full_reach_closed_form(cfg):
    """Arm straight out horizontally: moment limit (linear regime of A) and both servo limits."""
    q, m, s = cfg.quadrotor, cfg.manipulator, cfg.servo
    la, lb = m.link1.length_m, m.link2.length_m
    arm_moment = (m.link1.mass_kg * m.link1.com_distance_m
                  + m.link2.mass_kg * (la + m.link2.com_distance_m))
    c = q.arm_length_m / math.sqrt(2.0)           # A(T) = (L/√2) T while T ≤ 2 f_max
    moment = (c * _empty_mass(cfg) - arm_moment) / (la + lb - c)
    assert (_empty_mass(cfg) + moment) * G <= 2 * q.max_rotor_thrust_n   # in that regime
    servo1 = (s.torque_limit_nm / G - m.link1.mass_kg * m.link1.com_distance_m
              - m.link2.mass_kg * la) / la
    servo2 = (s.torque_limit_nm / G - m.link2.mass_kg * m.link2.com_distance_m) / lb
    return moment, servo1, servo2


@pytest.fixture(scope='module')
def model():
    return PayloadModel.from_config(CFG)


@pytest.mark.parametrize('speed_min', [0.0, 700.0])
def test_mixer_authority_matches_closed_form(speed_min):
    cfg = load_vehicle_config(overrides={'quadrotor': {'rotor_speed_min_rad_s': speed_min}})
    mixer, model = Mixer.from_config(cfg), PayloadModel.from_config(cfg)
    t_lo = 4 * cfg.quadrotor.thrust_coefficient_n_per_rad2_s2 * speed_min ** 2
    thrust = np.linspace(t_lo, 4 * cfg.quadrotor.max_rotor_thrust_n, 301)
    expected = _authority_closed_form(cfg, thrust)
    direct = [pitch_authority_nm(mixer, t, sign=s) for t in thrust[::10] for s in (1, -1)]
    np.testing.assert_allclose(direct, np.repeat(expected[::10], 2), atol=1e-12)
    # the interpolation table reproduces it between samples, kink included
    for sign in (1.0, -1.0):
        np.testing.assert_allclose(model.authority_nm(thrust, sign), expected, atol=1e-12)
    assert model.authority_nm(4 * cfg.quadrotor.max_rotor_thrust_n * 1.01, 1.0) == -np.inf


def test_static_torques_match_arm_model():
    arm = ArmParams.from_config(CFG)
    rng = np.random.default_rng(5)
    for a, b, mp in zip(*rng.uniform([-1.7, -1.7, 0.0], [1.7, 1.7, 0.3], (40, 3)).T):
        t1, t2 = static_joint_torques(arm, a, b, mp)
        ref = ArmModel(arm, mp)
        assert (t1, t2) == pytest.approx(ref.joint_torques(a, b, 0, 0, 0, 0, gravity_only=True),
                                         rel=1e-12, abs=1e-15)


def test_required_moment_is_minus_reaction_torque(model):
    """A at the rotor centre: the rotors give −τ_m; with A 1 cm ahead, also the weight at A."""
    arm = model.arm
    for a, b, mp in [(-1.2, 0.4, 0.05), (0.7, 1.5, 0.0), (-math.pi / 2, -math.pi / 2, 0.1)]:
        tau_m = ArmModel(arm, mp).reaction_torque(a, b, 0, 0, 0, 0, gravity_only=True)
        assert float(required_pitch_moment_nm(model, a, b, mp)) == pytest.approx(-tau_m, rel=1e-12)
    cfg = load_vehicle_config(overrides={'manipulator': {'base_offset_m': {'x': 0.01, 'z': 0.0}}})
    shifted = PayloadModel.from_config(cfg)
    u = float(required_pitch_moment_nm(shifted, 0.0, 0.0, 0.05))
    assert u == pytest.approx(-0.01 * (shifted.mass_at_a_kg + 0.05) * G, rel=1e-12)


def test_hanging_down_limit_is_thrust_margin_alone(model):
    expected = 4 * CFG.quadrotor.max_rotor_thrust_n / G - _empty_mass(CFG)
    lim = payload_limits(model, 0.0, 0.0)
    assert float(lim.payload_kg) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(1.388, abs=1e-3)
    assert LIMIT_NAMES[int(lim.binding)] == 'thrust'
    assert float(lim.servo1_kg) == np.inf and float(lim.servo2_kg) == np.inf
    # the map's grid point straight below A says the same
    pmap = compute_payload_map(CFG)
    i, j = np.argmin(np.abs(pmap.z_m + 0.22)), np.argmin(np.abs(pmap.x_m))
    assert (pmap.x_m[j], pmap.z_m[i]) == pytest.approx((0.0, -0.22), abs=1e-12)
    assert pmap.payload_kg[i, j] == pytest.approx(expected, rel=1e-12)
    assert LIMIT_NAMES[pmap.binding[i, j]] == 'thrust'
    assert np.nanmax(pmap.payload_kg) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize('torque_limit', [0.2, 0.1])
def test_full_horizontal_reach_limit(torque_limit):
    """Set by the smaller of the rotors' moment authority and the servo limits, closed form.
    At 0.2 N·m (the config) the rotors bind; at 0.1 N·m servo 1 does."""
    cfg = load_vehicle_config(overrides={'servo': {'torque_limit_nm': torque_limit}})
    model = PayloadModel.from_config(cfg)
    moment, servo1, servo2 = _full_reach_closed_form(cfg)
    expected_name = 'pitch moment' if moment < min(servo1, servo2) else \
        ('servo 1' if servo1 < servo2 else 'servo 2')
    assert expected_name == ('pitch moment' if torque_limit == 0.2 else 'servo 1')
    for sign in (-1.0, 1.0):                      # forward and backward
        lim = payload_limits(model, sign * math.pi / 2, sign * math.pi / 2)
        assert float(lim.moment_kg) == pytest.approx(moment, rel=1e-9)
        assert float(lim.servo1_kg) == pytest.approx(servo1, rel=1e-12)
        assert float(lim.servo2_kg) == pytest.approx(servo2, rel=1e-12)
        assert float(lim.payload_kg) == pytest.approx(min(moment, servo1, servo2), rel=1e-9)
        assert LIMIT_NAMES[int(lim.binding)] == expected_name
    if torque_limit == 0.2:
        assert moment == pytest.approx(0.0913, abs=1e-4)


def test_moment_limit_balances_authority(model):
    """At the computed limit the rotors give exactly the moment needed (bisection converged)."""
    rng = np.random.default_rng(11)
    a, b = rng.uniform(-1.7, 1.7, (2, 200))
    lim = payload_limits(model, a, b)
    m = lim.moment_kg
    finite = np.isfinite(m) & (m < lim.thrust_kg - 1e-9)
    u = required_pitch_moment_nm(model, a, b, m)
    thrust = (model.empty_mass_kg + m) * G
    auth = np.where(u >= 0, model.authority_nm(thrust, 1.0), model.authority_nm(thrust, -1.0))
    np.testing.assert_allclose(np.abs(u[finite]), auth[finite], atol=1e-9)


def test_map_takes_the_better_elbow_branch(model):
    pmap = compute_payload_map(CFG, model=model)
    limits = JointLimits.from_config(CFG)
    zz, xx = np.meshgrid(pmap.z_m, pmap.x_m, indexing='ij')
    alpha, beta, ok = feasible_mask(model.arm, limits, xx, zz)
    both = ok.all(axis=0)
    assert both.sum() > 1000                      # many points reached by both branches
    per_branch = np.stack([payload_limits(model, alpha[k], beta[k]).payload_kg for k in (0, 1)])
    best = np.where(ok, per_branch, -np.inf).max(axis=0)
    reach = ok.any(axis=0)
    np.testing.assert_allclose(pmap.payload_kg[reach], best[reach], rtol=1e-12)
    assert np.isnan(pmap.payload_kg[~reach]).all()
    # the branches differ somewhere, so the choice matters
    assert np.abs(per_branch[0] - per_branch[1])[both].max() > 0.01
    # nothing reachable beats the thrust margin, nothing falls below the full-reach limit
    assert np.nanmin(pmap.payload_kg) == pytest.approx(_full_reach_closed_form(CFG)[0], rel=1e-9)
    assert (pmap.binding[reach] >= 0).all()

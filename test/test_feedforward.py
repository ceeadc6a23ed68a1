"""Torque feedforward (thesis 3.3): static vs full, held arm, payload, no NaN."""
import math

import numpy as np
import pytest

from aerial_manipulator.control.feedforward import FeedforwardOutput, TorqueFeedforward
from aerial_manipulator.errors import InputError
from aerial_manipulator.vehicle_config import load_vehicle_config

G = 9.80665


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


def gravity_moment_about_a(cfg, alpha, beta, payload_kg):
    """Moment about +y at A of the weights of link 1, link 2 and the tip payload, from their
    positions (a link at angle a points along (−sin a, −cos a) in x–z): Σ m g x."""
    l1, l2 = cfg.manipulator.link1, cfg.manipulator.link2
    x1 = -l1.com_distance_m * math.sin(alpha)
    xb = -l1.length_m * math.sin(alpha)
    x2 = xb - l2.com_distance_m * math.sin(beta)
    xp = xb - l2.length_m * math.sin(beta)
    return G * (l1.mass_kg * x1 + l2.mass_kg * x2 + payload_kg * xp)


def hold(ff, body_angles, pitch, n=20, dt=2e-3):
    ff.reset(body_angles)
    out = None
    for _ in range(n):
        out = ff.update(body_angles, pitch, 0.0, 0.0, dt)
    return out


@pytest.mark.parametrize('payload', [0.0, 0.03])
def test_held_horizontal_arm_cancels_gravity_moment(cfg, payload):
    """Arm straight forward: the reaction is its gravity moment (nose down, > 0) and
    u_ff is minus that."""
    ff = TorqueFeedforward(cfg, mode='full', payload_kg=payload)
    out = hold(ff, (-math.pi / 2, -math.pi / 2), 0.0)
    moment = gravity_moment_about_a(cfg, -math.pi / 2, -math.pi / 2, payload)
    assert moment > 0.0
    assert out.torque_nm == pytest.approx(-moment, rel=1e-9)
    assert ff.arm.reaction_torque(*out.inertial_angles, 0, 0, 0, 0) == pytest.approx(moment)
    ff.set_mode('static')
    assert ff.update((-math.pi / 2, -math.pi / 2), 0.0, 0.0, 0.0, 2e-3).torque_nm == \
        pytest.approx(-moment, rel=1e-9)


def test_static_and_full_agree_at_rest(cfg):
    for angles, pitch in [((0.3, -0.7), 0.1), ((-1.2, 1.0), -0.2), ((0.0, 0.0), 0.0)]:
        full = hold(TorqueFeedforward(cfg, mode='full'), angles, pitch)
        static = hold(TorqueFeedforward(cfg, mode='static'), angles, pitch)
        expected = -gravity_moment_about_a(cfg, angles[0] + pitch, angles[1] + pitch, 0.0)
        assert full.torque_nm == pytest.approx(static.torque_nm, abs=1e-12)
        assert full.torque_nm == pytest.approx(expected, abs=1e-12)


def inertial_terms(cfg, out):
    """Σ rows of (M q̈ + C q̇), written out from thesis eq. 2.1 independently of the model."""
    l1, l2 = cfg.manipulator.link1, cfg.manipulator.link2
    m2, la, l2c = l2.mass_kg, l1.length_m, l2.com_distance_m
    j2 = l2.inertia_com_kg_m2 + m2 * l2c ** 2      # no payload: J_2c + m2 l2c² = about B
    m11 = l1.mass_kg * l1.com_distance_m ** 2 + m2 * la ** 2 + l1.inertia_com_kg_m2
    a, b = out.inertial_angles
    ad, bd = out.inertial_rates
    add, bdd = out.inertial_accels
    h = m2 * la * l2c
    t1 = m11 * add + h * math.cos(a - b) * bdd + h * math.sin(a - b) * bd * bd
    t2 = h * math.cos(a - b) * add + j2 * bdd - h * math.sin(a - b) * ad * ad
    return t1 + t2


def test_full_minus_static_is_exactly_the_inertial_terms(cfg):
    full, static = TorqueFeedforward(cfg, mode='full'), TorqueFeedforward(cfg, mode='static')
    dt, biggest = 2e-3, 0.0
    for k in range(300):
        t = k * dt
        cmd = (1.0 * math.sin(6.0 * t), -0.8 * math.sin(9.0 * t))
        pitch, rate, accel = 0.1 * math.sin(3 * t), 0.3 * math.cos(3 * t), -0.9 * math.sin(3 * t)
        of = full.update(cmd, pitch, rate, accel, dt)
        os_ = static.update(cmd, pitch, rate, accel, dt)
        assert of.body_angles == os_.body_angles
        diff = of.torque_nm - os_.torque_nm
        assert diff == pytest.approx(inertial_terms(cfg, of), rel=1e-9, abs=1e-15)
        assert of.inertial_accels[0] == pytest.approx(of.body_accels[0] + accel, abs=1e-12)
        assert of.inertial_rates[1] == pytest.approx(of.body_rates[1] + rate, abs=1e-12)
        biggest = max(biggest, abs(diff))
    assert biggest > 1e-3          # the swing's inertial terms are not negligible


def test_payload_adds_its_gravity_moment(cfg):
    angles = (-0.6, -1.1)
    base = hold(TorqueFeedforward(cfg, mode='static', payload_kg=0.0), angles, 0.05)
    ff = TorqueFeedforward(cfg, mode='static', payload_kg=0.0)
    ff.set_payload(0.04)
    loaded = hold(ff, angles, 0.05)
    la, lb = cfg.manipulator.link1.length_m, cfg.manipulator.link2.length_m
    xp = -la * math.sin(angles[0] + 0.05) - lb * math.sin(angles[1] + 0.05)
    assert loaded.torque_nm - base.torque_nm == pytest.approx(-0.04 * G * xp, rel=1e-9)
    assert ff.payload_kg == 0.04


def test_off_mode_is_zero_but_estimates(cfg):
    ff = TorqueFeedforward(cfg, mode='off')
    out = hold(ff, (-1.0, -1.0), 0.0)
    assert out.torque_nm == 0.0
    assert out.joint_torques[0] < 0.0 and isinstance(out, FeedforwardOutput)
    assert out.angles == out.inertial_angles


@pytest.mark.parametrize('bad', ['command', 'pitch', 'pitch_rate', 'pitch_accel', 'dt'])
@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises(cfg, bad, value):
    ff = TorqueFeedforward(cfg)
    args = {'command': (0.1, 0.2), 'pitch': 0.0, 'pitch_rate': 0.0, 'pitch_accel': 0.0,
            'dt': 2e-3}
    args[bad] = (value, 0.2) if bad == 'command' else value
    with pytest.raises(InputError, match=bad):
        ff.update(args['command'], args['pitch'], args['pitch_rate'], args['pitch_accel'],
                  args['dt'])


def test_no_nan_reaches_a_torque(cfg):
    ff = TorqueFeedforward(cfg)
    rng = np.random.default_rng(7)
    with pytest.raises(InputError, match='overflow'):
        ff.update((0.3, -0.2), 0.0, 1e200, 0.0, 2e-3)
    for _ in range(2000):
        cmd = rng.uniform(-10, 10, 2)
        out = ff.update(cmd, rng.uniform(-3, 3), rng.uniform(-50, 50), rng.uniform(-1e3, 1e3),
                        rng.uniform(1e-4, 0.05))
        assert math.isfinite(out.torque_nm)
        assert all(math.isfinite(x) for x in out.joint_torques)


def test_bad_options(cfg):
    with pytest.raises(InputError, match='mode'):
        TorqueFeedforward(cfg, mode='dynamic')
    with pytest.raises(InputError, match='payload_kg'):
        TorqueFeedforward(cfg, payload_kg=-0.1)
    with pytest.raises(InputError, match='command'):
        TorqueFeedforward(cfg).update((0.1, 0.2, 0.3), 0.0, 0.0, 0.0, 2e-3)


def hold_sf(ff, body_angles, pitch, force, n=20, dt=2e-3):
    ff.reset(body_angles)
    out = None
    for _ in range(n):
        out = ff.update(body_angles, pitch, 0.0, 0.0, dt, specific_force=force)
    return out


@pytest.mark.parametrize('theta', [0.2, -0.35])
def test_specific_force_tilted_hover_hanging_arm_has_no_static_torque(cfg, theta):
    """Steady tilted hover: thrust along z_B, so the accelerometer reads f_B = (0, 0, T/m)
    and the apparent down is −z_B: a hanging arm exerts no torque. The thesis' world form
    gives the spurious (m1 l1 + m2c la + m2c l2c) g sin θ (≈ 0.025 N·m/rad × θ)."""
    f = (0.0, 0.0, G / math.cos(theta))
    sf = hold_sf(TorqueFeedforward(cfg, mode='static', gravity_reference='specific_force'),
                 (0.0, 0.0), theta, f)
    world = hold(TorqueFeedforward(cfg, mode='static'), (0.0, 0.0), theta)
    assert sf.gravity_reference == 'specific_force'
    assert abs(sf.torque_nm) < 1e-12
    assert world.torque_nm == pytest.approx(-gravity_moment_about_a(
        cfg, theta, theta, 0.0), rel=1e-9)
    assert abs(world.torque_nm) > 0.02 * abs(math.sin(theta))


@pytest.mark.parametrize('mode', ['static', 'full'])
def test_specific_force_on_a_fixed_pivot_equals_the_thesis_form(cfg, mode):
    """Vehicle at rest pitched by θ: f_B = Rᵀ(0, 0, g) = (−g sin θ, 0, g cos θ), φ = −θ, and
    the gravity term is the thesis' g sin(α_b + θ) exactly, whatever the arm pose."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        th = rng.uniform(-0.6, 0.6)
        arm = tuple(rng.uniform(-1.5, 1.5, 2))
        f = (-G * math.sin(th), 0.01, G * math.cos(th))
        sf = hold_sf(TorqueFeedforward(cfg, mode=mode, payload_kg=0.01,
                                       gravity_reference='specific_force'), arm, th, f)
        world = hold(TorqueFeedforward(cfg, mode=mode, payload_kg=0.01), arm, th)
        assert sf.torque_nm == pytest.approx(world.torque_nm, rel=1e-9, abs=1e-12)
        assert sf.joint_torques == pytest.approx(world.joint_torques, rel=1e-9, abs=1e-12)


def test_specific_force_fallback_to_world_is_reported(cfg):
    """No sample (None) or an implausible one (free fall 0.1 g, a 5 g shock) → the world
    form, counted; a plausible one is used."""
    ff = TorqueFeedforward(cfg, mode='static', gravity_reference='specific_force')
    world = hold(TorqueFeedforward(cfg, mode='static'), (-1.0, -1.0), 0.1)
    for f in (None, (0.0, 0.0, 0.1 * G), (0.0, 0.0, 5.0 * G)):
        out = hold_sf(ff, (-1.0, -1.0), 0.1, f, n=1)
        assert out.gravity_reference == 'world'
        assert out.torque_nm == pytest.approx(world.torque_nm, rel=1e-12)
    assert ff.fallback_count == 3
    out = hold_sf(ff, (-1.0, -1.0), 0.1, (0.0, 0.0, G), n=1)
    assert out.gravity_reference == 'specific_force'
    assert out.torque_nm == pytest.approx(-gravity_moment_about_a(cfg, -1.0, -1.0, 0.0),
                                          rel=1e-9)
    assert ff.fallback_count == 3
    with pytest.raises(InputError, match='gravity_reference'):
        TorqueFeedforward(cfg, gravity_reference='body')
    with pytest.raises(InputError, match='specific_force'):
        ff.update((0.0, 0.0), 0.0, 0.0, 0.0, 2e-3, specific_force=(0.0, float('nan'), G))

"""Motor mixing (thesis 2.1.4): derived forward matrix, printed inverse, saturation policy."""
import math

import numpy as np
import pytest

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.mixing import Mixer, MixerParams
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def mixer(cfg):
    return Mixer.from_config(cfg)


def test_forward_inverse_identity(mixer):
    np.testing.assert_allclose(mixer.forward_matrix @ mixer.inverse_matrix, np.eye(4),
                               atol=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.uniform(1e5, 7e6, 4)
        np.testing.assert_allclose(mixer.inverse(mixer.forward(u)), u, rtol=1e-12)


def test_forward_from_rotor_positions(cfg, mixer):
    """Each rotor's moment r × f from its position on the X, computed independently."""
    q = cfg.quadrotor
    d = q.arm_length_m / math.sqrt(2.0)
    positions = {0: (d, -d), 1: (-d, -d), 2: (-d, d), 3: (d, d)}   # M1 FR, M2 BR, M3 BL, M4 FL
    for i, (x, y) in positions.items():
        u = np.zeros(4)
        u[i] = 1.0e6
        f = q.thrust_coefficient_n_per_rad2_s2 * u[i]
        moment = np.cross([x, y, 0.0], [0.0, 0.0, f])
        w = mixer.forward(u)
        assert w[0] == pytest.approx(f, rel=1e-12)
        assert w[1] == pytest.approx(moment[0], rel=1e-12)
        assert w[2] == pytest.approx(moment[1], rel=1e-12)
        assert abs(w[3]) == pytest.approx(q.torque_coefficient_nm_per_rad2_s2 * u[i], rel=1e-12)


def test_printed_forward_slip_fails(cfg, mixer):
    """The matrix as printed (one k_F dropped, u_θ row repeated in place of u_ψ's slot
    read as the 4×4 that remains) is not the inverse of the printed inverse."""
    q = cfg.quadrotor
    kf, kq, a = (q.thrust_coefficient_n_per_rad2_s2, q.torque_coefficient_nm_per_rad2_s2,
                 q.thrust_coefficient_n_per_rad2_s2 * q.arm_length_m / math.sqrt(2.0))
    printed = np.array([[kf, kf, kf, 0.0], [-a, -a, a, a], [-a, a, a, -a], [-kq, kq, -kq, kq]])
    product = printed @ mixer.inverse_matrix
    assert product[0, 0] == pytest.approx(0.75, rel=1e-12)   # identity needs 1
    assert np.abs(product - np.eye(4)).max() > 0.25
    u = np.full(4, 2.0e6)
    assert (printed @ u)[0] == pytest.approx(0.75 * mixer.forward(u)[0])


def test_allocate_inside_limits_is_exact(mixer):
    w = np.array([3.0, 0.01, -0.02, 0.001])
    u, achieved = mixer.allocate(w)
    np.testing.assert_allclose(achieved, w, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(u, mixer.inverse(w), rtol=1e-12)


def test_allocate_sacrifices_yaw_first(mixer):
    w = np.array([3.0, 0.05, 0.05, 0.5])      # yaw far beyond what the rotors can give
    u, achieved = mixer.allocate(w)
    assert np.all(u >= mixer.u_min - 1e-6) and np.all(u <= mixer.u_max + 1e-6)
    assert achieved[0] == pytest.approx(3.0, rel=1e-10)
    assert achieved[1] == pytest.approx(0.05, rel=1e-10)
    assert achieved[2] == pytest.approx(0.05, rel=1e-10)
    assert 0.0 < achieved[3] < 0.5
    # yaw was scaled to the largest value that fits: one rotor sits at a limit
    assert min(abs(u - mixer.u_min).min(), abs(u - mixer.u_max).min()) < 1e-3


def test_allocate_scales_roll_pitch_keeping_direction(mixer):
    w = np.array([8.0, 2.0, -1.0, 0.01])      # tilt moments far beyond the motors
    u, achieved = mixer.allocate(w)
    assert np.all(u >= mixer.u_min - 1e-6) and np.all(u <= mixer.u_max + 1e-6)
    assert achieved[0] == pytest.approx(8.0, rel=1e-10)
    assert achieved[1] / achieved[2] == pytest.approx(-2.0, rel=1e-10)
    assert 0.0 < achieved[1] < 2.0
    assert 0.0 <= achieved[3] <= 0.01 + 1e-12      # yaw only where room is left
    # roll/pitch were scaled to the largest factor that fits: a rotor sits at a limit
    u_rp_only, _ = mixer.allocate([8.0, 2.0, -1.0, 0.0])
    assert min(abs(u_rp_only - mixer.u_min).min(), abs(u_rp_only - mixer.u_max).min()) < 1e-3


def test_allocate_clips_thrust(mixer):
    u, achieved = mixer.allocate([100.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(u, mixer.u_max)
    assert achieved[0] == pytest.approx(4 * mixer.params.thrust_coefficient * mixer.u_max)
    u, achieved = mixer.allocate([-5.0, 0.1, 0.0, 0.0])
    np.testing.assert_allclose(u, mixer.u_min, atol=1e-9)


def test_bad_inputs(mixer):
    with pytest.raises(InputError, match='wrench'):
        mixer.allocate([1.0, math.nan, 0.0, 0.0])
    with pytest.raises(InputError, match='u_sq'):
        mixer.forward([1.0, 2.0, 3.0])
    with pytest.raises(InputError, match='rotor speed limits'):
        Mixer(MixerParams(1e-7, 1e-9, 0.1, 100.0, 50.0))

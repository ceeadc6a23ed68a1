"""MuJoCo plant vs the thesis' arm model (eq. 2.1), and the coupling terms it ignores."""
import pytest

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.model_check import check_fixed_airframe, coupling_report
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def vcfg():
    return load_vehicle_config()


def test_inverse_dynamics_equals_arm_model(vcfg):
    """mj_inverse of the two hinges = Jᵀ (τ1, τ2) of ArmModel, random states and payloads."""
    res = check_fixed_airframe(vcfg, load_sim_config(), samples=300, seed=1)
    assert res.samples == 300
    assert res.max_relative_error < 1e-6


def test_inverse_dynamics_with_arm_base_moved(vcfg):
    """With the airframe fixed, where A sits on the airframe cannot matter."""
    scfg = load_sim_config(overrides={'physics': {'extra_base_offset_m': {'x': 0.03, 'z': -0.02}}})
    assert check_fixed_airframe(vcfg, scfg, samples=100, seed=2).max_relative_error < 1e-6


def test_coupling_terms_of_a_flown_swing(vcfg):
    """Free airframe, 1 s swing: the planar model misses a few % of the pitch moment, the
    reaction force at A is of the order of the arm's weight, roll/yaw stay ~1e-5 N·m."""
    rep = coupling_report(vcfg, load_sim_config())
    static = 9.80665 * 0.00253  # arm gravity moment at full reach, N·m
    assert rep.pitch_moment_peak == pytest.approx(static, rel=0.1)
    assert 1e-4 < rep.pitch_model_error_peak < 0.15 * rep.pitch_moment_peak
    assert rep.roll_moment_peak < 1e-3 and rep.yaw_moment_peak < 1e-3
    assert 0.01 < rep.force_x_peak < 0.2
    assert rep.servo_tracking_error_peak < 0.03


def test_sim_config_names_bad_keys():
    with pytest.raises(ConfigError, match='imu.rate_hz'):
        load_sim_config(overrides={'imu': {'rate_hz': 300.0}})
    with pytest.raises(ConfigError, match='mocap.bogus'):
        load_sim_config(overrides={'mocap': {'bogus': 1.0}})
    with pytest.raises(ConfigError, match='firmware.controller'):
        load_sim_config(overrides={'firmware': {'controller': 'mpc'}})
    with pytest.raises(ConfigError, match='mocap.dropout_durations_s'):
        load_sim_config(overrides={'mocap': {'dropout_starts_s': [1.0]}})
    with pytest.raises(ConfigError, match='physics.ground_plane'):
        load_sim_config(overrides={'physics': {'ground_plane': 'yes'}})
    with pytest.raises(ConfigError, match='physics.integrator'):
        load_sim_config(overrides={'physics': {'integrator': 'rk4'}})


@pytest.mark.parametrize('axis', [0, 1, 2])
def test_rotor_layout_matches_the_mixer(vcfg, axis):
    """Rotor speeds from Mixer.inverse of hover thrust + a moment about one body axis give
    MuJoCo exactly that thrust and an angular acceleration about that axis only, with its
    sign; about pitch (the hinge axis, so the arm follows only through its servo PD and
    adds nothing at the first instant) I_airframe·Ω̇ equals the moment exactly."""
    import mujoco
    import numpy as np

    from aerial_manipulator.model.mixing import Mixer
    from aerial_manipulator.sim.mjcf import _airframe_inertial
    from aerial_manipulator.sim.physics import Plant
    scfg = load_sim_config(overrides={'physics': {'ground_plane': False}})
    plant = Plant(vcfg, scfg)
    plant.reset(position=(0.0, 0.0, 1.0))
    weight = 9.80665 * float(np.sum(plant.model.body_mass))
    moment = np.zeros(3)
    moment[axis] = 0.01
    u = Mixer.from_config(vcfg).inverse(np.array([weight, *moment]))
    d = plant.data
    d.ctrl[0:4] = vcfg.quadrotor.thrust_coefficient_n_per_rad2_s2 * u
    mujoco.mj_forward(plant.model, d)
    assert float(np.sum(d.ctrl[0:4])) == pytest.approx(weight)
    acc = d.qacc[3:6]
    assert acc[axis] > 0.0
    assert np.max(np.abs(np.delete(acc, axis))) < 0.01 * acc[axis]
    if axis == 1:
        inertia = _airframe_inertial(vcfg, scfg)[2]
        assert (inertia @ acc)[1] == pytest.approx(0.01, rel=1e-9)

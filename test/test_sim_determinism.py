"""Same seed → identical trajectory and sensor streams; another seed → other noise."""
import math

import numpy as np
import pytest

from aerial_manipulator.errors import InputError
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config


def _fly(seed: int, steps: int = 600):
    sim = Simulator(load_vehicle_config(), load_sim_config(), seed=seed)
    sim.reset(airborne=True, position=(0.0, 0.0, 1.0))
    truth, imu, mocap, logs = [], [], [], []
    for k in range(steps):
        t = sim.time_s
        if k % 10 == 0:
            a = 0.8 * math.sin(4.0 * t)
            sim.set_arm_command((a, a), t)
            sim.set_position_setpoint((0.1, 0.0, 1.0), 0.0, t)
        out = sim.step()
        g = sim.ground_truth()
        truth.append((*g.position, *g.quaternion, *g.body_rates, *g.arm_angles))
        imu += [(*s.gyro, *s.accel) for s in out.imu]
        mocap += [(*p.position, *p.quaternion) for p in out.mocap]
        logs += [tuple(l.attitude) + tuple(l.moment) for l in out.logs]
    return tuple(np.array(x) for x in (truth, imu, mocap, logs))


def test_same_seed_identical_trajectory():
    a, b = _fly(7), _fly(7)
    for x, y in zip(a, b):
        assert x.shape == y.shape and x.size > 0
        np.testing.assert_array_equal(x, y)


def test_other_seed_other_noise_same_physics_scale():
    a, b = _fly(7), _fly(8)
    imu_a, imu_b = a[1], b[1]
    assert not np.array_equal(imu_a, imu_b)
    assert not np.array_equal(a[2], b[2])
    # the noise differs, the flight does not (tracking a 10 cm step with the arm waving)
    np.testing.assert_allclose(a[0][:, :3], b[0][:, :3], atol=5e-3)


def test_step_output_rates():
    """1 kHz IMU, 240 Hz Vicon (after 8 ms latency), 100 Hz logs (after 4 ms)."""
    sim = Simulator(load_vehicle_config(), load_sim_config(), seed=0)
    sim.reset(airborne=True)
    out = sim.step(1000)
    assert len(out.imu) == 1000
    assert len(out.mocap) in (238, 239)
    assert len(out.logs) == 100
    gaps = np.diff([p.stamp for p in out.mocap])
    assert gaps.mean() == pytest.approx(1.0 / 240.0, rel=1e-2) and gaps.max() <= 0.005 + 1e-9
    assert sim.time_s == pytest.approx(1.0)


def test_bad_commands_are_named():
    sim = Simulator(load_vehicle_config(), load_sim_config(), seed=0)
    with pytest.raises(InputError, match='position'):
        sim.set_position_setpoint((0.0, float('nan'), 1.0), 0.0, 0.0)
    with pytest.raises(InputError, match='source'):
        sim.set_augmentation((0.0, 0.0, 0.0), 0.0, source='pid')
    with pytest.raises(InputError, match='angles'):
        sim.set_arm_command((0.0,), 0.0)


def test_mocap_latency_and_dropout_window():
    """Poses arrive latency_s after capture; none are captured inside a dropout window."""
    scfg = load_sim_config(overrides={'mocap': {'dropout_starts_s': [0.2],
                                                'dropout_durations_s': [0.1],
                                                'latency_s': 0.012}})
    sim = Simulator(load_vehicle_config(), scfg, seed=0)
    sim.reset(airborne=True)
    arrivals = []
    for _ in range(500):
        out = sim.step()
        arrivals += [(sim.time_s, p.stamp) for p in out.mocap]
    stamps = np.array([s for _, s in arrivals])
    delay = np.array([a - s for a, s in arrivals])
    # delivered on the first physics step at or after capture + latency (the step ends there)
    assert delay.min() >= 0.012 - 1e-9 and delay.max() <= 0.012 + 0.001 + 1e-9
    assert not np.any((stamps >= 0.2) & (stamps < 0.3))
    assert np.sum(stamps < 0.2) >= 47 and np.sum(stamps >= 0.3) >= 40

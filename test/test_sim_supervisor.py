"""The Crazyflie supervisor in the firmware model: landed & disarmed start, take-off on
arm + setpoint, 500 ms without setpoint → level, 2 s → motors off, emergency stop."""
import math

import pytest

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import load_vehicle_config

GEAR_M = 0.05   # physics.landing_gear_height_m


@pytest.fixture
def sim():
    return Simulator(load_vehicle_config(), load_sim_config(), seed=3)


def _fly(sim, seconds, setpoint=None):
    for _ in range(round(seconds / 0.01)):
        if setpoint is not None:
            sim.set_position_setpoint(setpoint, 0.0, sim.time_s)
        sim.step(10)


def test_starts_landed_and_disarmed(sim):
    _fly(sim, 0.5, setpoint=(0.0, 0.0, 1.0))   # setpoints alone do not arm it
    assert sim.firmware.state == 'disarmed'
    assert sim.plant.rotor_speed == [0.0, 0.0, 0.0, 0.0]
    assert sim.ground_truth().position[2] == pytest.approx(GEAR_M, abs=3e-3)


def test_arm_and_setpoint_take_it_up(sim):
    sim.arm(True)
    _fly(sim, 0.3)
    assert sim.firmware.state == 'idle'          # armed, but no setpoint yet
    assert sim.ground_truth().position[2] < GEAR_M + 3e-3
    _fly(sim, 4.0, setpoint=(0.0, 0.0, 0.6))
    assert sim.firmware.state == 'flying'
    assert sim.ground_truth().position[2] == pytest.approx(0.6, abs=0.05)


def test_arming_a_flying_vehicle_keeps_it_flying(sim):
    sim.reset(airborne=True, position=(0.0, 0.0, 1.0))
    _fly(sim, 0.5, setpoint=(0.0, 0.0, 1.0))
    assert sim.firmware.state == 'flying'
    sim.arm(True)                                 # a ground station re-sends "arm"
    _fly(sim, 0.5, setpoint=(0.0, 0.0, 1.0))
    assert sim.firmware.state == 'flying'
    assert sim.ground_truth().position[2] == pytest.approx(1.0, abs=0.05)
    sim.arm(False)
    assert sim.firmware.state == 'disarmed'


def test_timeouts_level_then_stop_motors(sim):
    sim.reset(airborne=True, position=(0.0, 0.0, 1.5))
    sim.set_attitude_setpoint((0.0, math.radians(8.0), 0.0), 1.5, 0.0)
    _fly(sim, 0.3)
    t_last = 0.0 + sim.scfg.radio.latency_s      # delivery time of the last setpoint
    assert quat_to_euler_zyx(sim.ground_truth().quaternion)[1] > math.radians(4.0)
    while sim.time_s < t_last + 0.5 - 1e-9:
        sim.step()
        assert sim.firmware.state == 'flying'
    sim.step(3)
    assert sim.firmware.state == 'levelling'
    assert sim.firmware.attitude_ref[:2] == (0.0, 0.0)
    _fly(sim, 1.0)
    roll, pitch, _ = quat_to_euler_zyx(sim.ground_truth().quaternion)
    assert abs(pitch) < math.radians(1.0) and abs(roll) < math.radians(1.0)
    assert sim.ground_truth().velocity[2] < -0.1        # slow descent
    while sim.time_s < t_last + 2.0 - 1e-9:
        sim.step()
        assert sim.firmware.motors_on()
    sim.step(3)
    assert sim.firmware.state == 'timeout' and not sim.firmware.motors_on()
    _fly(sim, 0.2)
    assert max(sim.plant.rotor_speed) < 0.01 * sim.vcfg.quadrotor.rotor_speed_max_rad_s


def test_emergency_stop_cuts_motors_until_rearmed(sim):
    sim.reset(airborne=True)
    _fly(sim, 0.2, setpoint=(0.0, 0.0, 1.0))
    sim.emergency_stop()
    _fly(sim, 0.2, setpoint=(0.0, 0.0, 1.0))
    assert sim.firmware.state == 'stopped'
    assert max(sim.plant.rotor_speed) < 0.01 * sim.vcfg.quadrotor.rotor_speed_max_rad_s
    sim.arm(True)
    _fly(sim, 0.1, setpoint=(0.0, 0.0, 1.0))
    assert sim.firmware.state == 'flying'


def test_augmentation_sources_time_out_separately(sim):
    sim.reset(airborne=True)
    timeout = sim.scfg.firmware.augmentation_timeout_s
    sim.set_augmentation((0.0, 0.002, 0.0), 0.0, source='ff')
    sim.set_augmentation((0.0, 0.001, 0.0), 0.0, source='l1')
    sim.set_position_setpoint((0.0, 0.0, 1.0), 0.0, 0.0)
    sim.step(20)
    assert sim.firmware.augmentation[1] == pytest.approx(0.003)
    assert sim.firmware.feedforward[1] == pytest.approx(0.002)
    while sim.time_s < timeout - 0.01:
        sim.set_augmentation((0.0, 0.001, 0.0), sim.time_s, source='l1')
        sim.step(10)
    sim.step(20)
    assert sim.firmware.augmentation[1] == pytest.approx(0.001)   # ff expired, l1 fresh
    sim.step(round(timeout / sim.dt) + 10)
    assert sim.firmware.augmentation == (0.0, 0.0, 0.0)

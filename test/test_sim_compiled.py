"""The compiled vehicle loop (``firmware_impl='compiled'``) against the Python loop flying the
same C law (``firmware_impl='c'``, the reference), on the same seed.

Bound: trajectories, logs and metrics equal to 1e-9 (absolute, in m, rad, N·m, N; relative
for the metrics). Why so tight: the loop performs the same IEEE-754 double operations as the
Python models in the same operand order (built with ``-ffp-contract=off``, no fast-math), calls
the same libm and the same libmujoco at run time, draws its noise from the same numpy blocks,
and runs the same float32 C law on the same float32-rounded inputs; so the only admissible
difference is a compiler's different operation order, one ulp (~1e-16) amplified through a
stable closed loop over 10^4 steps — orders of magnitude below 1e-9. Measured: 0.0 (the
runs are identical to the bit). A wrong gain, a rate off by one step or a noise sample out
of order moves these numbers by 1e-4 and more.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.sim import scenarios as S
from aerial_manipulator.sim.compiled import CompiledSimulator, make_simulator
from aerial_manipulator.sim.config import load_sim_config, sim_config_from_mapping
from aerial_manipulator.sim.mission import flight_test_scenario
from aerial_manipulator.vehicle_config import load_vehicle_config, merge

TOL = 1e-9


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config(), load_sim_config()


def _traj_arrays(tr) -> dict:
    return {k: np.asarray(v, dtype=float) for k, v in vars(tr).items()
            if isinstance(v, np.ndarray)}


def _same_trajectory(a, b) -> None:
    ta, tb = _traj_arrays(a), _traj_arrays(b)
    assert ta.keys() == tb.keys()
    for k in ta:
        assert ta[k].shape == tb[k].shape, k
        assert np.max(np.abs(ta[k] - tb[k]), initial=0.0) <= TOL, k
    ma, mb = S.metrics(a), S.metrics(b)
    assert not ma['lost'] and not mb['lost']
    for k, v in ma.items():
        assert mb[k] == pytest.approx(v, rel=TOL, abs=TOL), k


def _short(sc: S.Scenario, duration: float) -> S.Scenario:
    import dataclasses
    return dataclasses.replace(sc, duration_s=duration,
                               metric_window_s=(sc.metric_window_s[0], duration))


@pytest.mark.parametrize('pick', [
    lambda: flight_test_scenario(duration_s=4.0, feedforward='full'),   # PI, position, ff
    lambda: _short(S.fig53_scenarios()[4], 5.0),                        # 5.3a pick-up, ff+L1
    lambda: _short(S.flight_test_scenarios()[2], 4.0),                  # geometric, logs tap
], ids=['flight_test_ff', '5.3a_pickup_ff_l1', '5.2_geometric_logs'])
def test_thesis_scenarios_match_the_python_loop(cfg, pick):
    sc = pick()
    ref = S.run_scenario(*cfg, sc, firmware_impl='c')
    got = S.run_scenario(*cfg, sc, firmware_impl='compiled')
    _same_trajectory(ref, got)


def _script(sim) -> list:
    """Every supervisor path: landed + armed take-off, a 0.5 s radio silence (levelling), 2 s
    more (timeout, motors off), a new setpoint, attitude mode, emergency stop and re-arm,
    arm commands while disarmed, a payload pick-up; one call of 5000 steps (past a noise
    block and the output buffers). Records the firmware state, truth and everything the steps returned."""
    rec = []

    def run(n):
        out = sim.step(n)
        g = sim.ground_truth()
        rec.append((sim.firmware.state, g.position, g.quaternion, g.arm_angles,
                    sim.firmware.moment, sim.firmware.thrust_n, sim.plant.servo_state,
                    list(out.imu), list(out.mocap), list(out.logs)))

    sim.reset(position=(0.2, -0.1, 1.0))
    sim.set_arm_command((0.3, 0.3), 0.0)          # ignored: disarmed
    sim.arm(True)
    for k in range(150):
        t = sim.time_s
        sim.set_position_setpoint((0.2, -0.1, 1.0), 0.1, t)
        sim.set_arm_command((0.5 * math.sin(3 * t), -0.4), t)
        sim.set_augmentation((0.0, 0.002, 0.0), t, source='ff' if k % 2 else 'l1')
        run(7)
    sim.set_payload(0.02)
    run(600)                                     # silence → levelling
    run(2100)                                    # → timeout
    for _ in range(40):
        sim.set_attitude_setpoint((0.02, -0.01, 0.1), 1.0, sim.time_s)
        run(10)
    sim.emergency_stop()
    run(20)
    sim.arm(True)
    sim.set_position_setpoint((0.0, 0.0, 0.5), 0.0, sim.time_s)
    run(5000)
    return rec


def test_every_supervisor_path_and_a_long_call_match(cfg):
    v, s = cfg
    s = sim_config_from_mapping(merge(S._as_mapping(s), {'mocap': {   # 1 kHz: past 2 blocks
        'rate_hz': 1000.0, 'dropout_starts_s': [0.3], 'dropout_durations_s': [0.2]}}))
    ref = _script(make_simulator(v, s, seed=7, firmware_impl='c'))
    got = _script(make_simulator(v, s, seed=7, firmware_impl='compiled'))
    states = [r[0] for r in ref]
    assert {'flying', 'levelling', 'timeout', 'stopped'} <= set(states)
    assert len(got[-1][7]) == 5000 and len(got) == len(ref)
    for a, b in zip(ref, got):
        assert a[0] == b[0]
        fa, fb = _flatten(a[1:]), _flatten(b[1:])
        assert len(fa) == len(fb)
        assert np.max(np.abs(np.array(fa) - np.array(fb)), initial=0.0) <= TOL


def _flatten(x) -> list:
    if isinstance(x, str):
        return []
    if isinstance(x, (int, float)):
        return [float(x)]
    return [y for item in x for y in _flatten(item)]


def test_the_same_seed_gives_the_same_run_and_another_seed_does_not(cfg):
    """Also after a reset in mid-flight with commands, poses and logs still in flight."""
    def fly(sim):
        sim.reset(airborne=True)
        for _ in range(50):
            sim.set_position_setpoint((0.0, 0.0, 1.0), 0.0, sim.time_s)
            sim.set_arm_command((0.2, 0.2), sim.time_s)
            sim.step(7)
        return sim.ground_truth(), sim.firmware.telemetry(sim.time_s)
    reused = CompiledSimulator(*cfg, seed=3)
    first = fly(reused)
    assert fly(reused) == first == fly(CompiledSimulator(*cfg, seed=3))
    assert fly(CompiledSimulator(*cfg, seed=4))[0].position != first[0].position


def test_bad_input_is_refused_with_its_name(cfg):
    sim = CompiledSimulator(*cfg)
    with pytest.raises(InputError, match='position'):
        sim.set_position_setpoint((0.0, math.nan, 1.0), 0.0, 0.0)
    with pytest.raises(InputError, match='angles'):
        sim.set_arm_command((0.0,), 0.0)
    with pytest.raises(InputError, match='source'):
        sim.set_augmentation((0.0, 0.0, 0.0), 0.0, source='xx')
    with pytest.raises(InputError, match='yaw_rad'):
        sim.set_position_setpoint((0.0, 0.0, 1.0), math.inf, 0.0)
    with pytest.raises(InputError, match='stamp'):
        sim.set_arm_command([0.1, 0.1], math.nan)
    with pytest.raises(InputError, match='angles'):
        sim.set_arm_command(np.zeros((2, 1)), 0.0)
    with pytest.raises(InputError, match='torque_nm'):
        sim.set_augmentation((0.0, None, 0.0), 0.0)
    sim.set_arm_command(np.array([0.1, 0.2]), 0.0)             # as the Python Simulator takes
    sim.set_attitude_setpoint(('0.1', 0, 0), 1.0, 0.0)
    assert sim._ctx.up_count == 2                               # the refused ones never queued
    with pytest.raises(InputError, match='uplink'):
        for _ in range(2000):
            sim.set_arm_command((0.0, 0.0), 0.0)
    with pytest.raises(ConfigError, match='step_external'):
        sim.step_external([0.0] * 4, motors_on=False)


def test_a_config_the_loop_cannot_queue_is_refused(cfg):
    v, s = cfg
    s = sim_config_from_mapping(merge(S._as_mapping(s), {'mocap': {
        'dropout_starts_s': [float(i) for i in range(17)], 'dropout_durations_s': [0.1] * 17}}))
    with pytest.raises(ConfigError, match='dropout'):
        CompiledSimulator(v, s)


def test_the_ctypes_calls_fly_as_the_fast_calls(cfg):
    """Without Python's headers the loop is driven through ctypes: the same run."""
    from aerial_manipulator.sim import loop_native

    def fly(fast):
        sim = CompiledSimulator(*cfg, seed=2)
        sim._run, sim._put = loop_native.hot_calls(cfg[0], fast=fast)
        sim.reset(airborne=True)
        logs = []
        for _ in range(30):
            sim.set_position_setpoint((0.1, 0.0, 1.0), 0.0, sim.time_s)
            logs += list(sim.step(10).logs)
        return sim.ground_truth(), logs
    assert fly(False) == fly(True)


def test_a_steps_rows_index_like_a_list(cfg):
    sim = CompiledSimulator(*cfg)
    sim.reset(airborne=True)
    out = sim.step(25)
    imu = list(out.imu)
    assert len(out.imu) == 25 and out.imu[-1] == imu[-1] and out.imu[3:5] == imu[3:5]
    assert [s.stamp for s in imu] == pytest.approx([k * sim.dt for k in range(25)], abs=1e-12)
    with pytest.raises(IndexError):
        out.imu[25]
    # logs taken at 0, 10, 20 ms, delivered 4 ms later: all by the last step's 24 ms
    assert [t.stamp for t in out.logs] == pytest.approx([0.0, 0.01, 0.02], abs=1e-12)
    assert out.logs[0].state == 'flying'

"""Headless fault cases (issue 8.3): each case's pass criterion, asserted check by check.

The cases, their criteria and the reasoning behind them are in
:mod:`aerial_manipulator.sim.faults` (and the mocap-loss policy in
:mod:`aerial_manipulator.sim.failsafe`); each test runs one case (deterministic, seed 0) and
asserts every one of its checks, naming the measured value on failure.
"""

import pytest

from aerial_manipulator.sim import faults
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.failsafe import FailsafeParams, MocapFailsafe
from aerial_manipulator.vehicle_config import load_vehicle_config


@pytest.fixture(scope='module')
def cfgs():
    return load_vehicle_config(), load_sim_config()


def _assert_passes(result) -> None:
    failed = [str(c) for c in result.checks if not c.ok]
    assert not failed, f'{result.name}: {failed} ({result.outcome})'


def test_mocap_dropout_lands(cfgs):
    _assert_passes(faults.case_mocap_dropout_landing(*cfgs))


def test_short_dropout_holds(cfgs):
    _assert_passes(faults.case_mocap_short_dropout(*cfgs))


def test_dead_reckoning_drift_is_the_accelerometer_bias(cfgs):
    _assert_passes(faults.case_mocap_dead_reckoning(*cfgs))


def test_stopping_setpoints_drops_the_vehicle(cfgs):
    _assert_passes(faults.case_mocap_stop_setpoints(*cfgs))


def test_servo_commands_beyond_the_stops_are_clamped(cfgs):
    _assert_passes(faults.case_servo_saturation(*cfgs))


def test_battery_sag_keeps_thrust_margin(cfgs):
    _assert_passes(faults.case_battery_sag(*cfgs))


def test_payload_pick_up_and_release(cfgs):
    _assert_passes(faults.case_payload(*cfgs))


def test_thesis_payload_pick_up(cfgs):
    _assert_passes(faults.case_thesis_payload(*cfgs))


def test_l1_loss_times_out_to_baseline(cfgs):
    _assert_passes(faults.case_l1_loss(*cfgs))


def test_ff_loss_times_out_to_baseline(cfgs):
    _assert_passes(faults.case_ff_loss(*cfgs))


def test_ff_loss_with_arm_extended(cfgs):
    _assert_passes(faults.case_ff_loss_arm_extended(*cfgs))


# ------------------------------------------------------------------- the policy by itself
def test_failsafe_holds_then_lands_from_the_estimate_and_disarms():
    fs = MocapFailsafe(FailsafeParams(hold_s=1.0, land_rate_m_s=0.5, touchdown_confirm_s=0.2))
    fs.on_pose(0.0)
    assert fs.target(0.5, (1.0, 2.0, 3.0), (0, 0, 0), (0, 0, 0)) == (1.0, 2.0, 3.0)
    assert fs.state == 'holding'
    assert fs.target(1.01, (1.0, 2.0, 3.0), (1.1, 2.1, 2.9), (0, 0, 0)) == (1.1, 2.1, 2.9)
    assert fs.state == 'landing'
    fs.on_pose(1.5)                       # a returning feed does not resume the mission
    x, y, z = fs.target(2.01, (1.0, 2.0, 3.0), (9, 9, 9), (0, 0, -0.5))
    assert (x, y) == (1.1, 2.1) and z == pytest.approx(2.4)
    assert fs.target(2.5, (1, 2, 3), (0, 0, 0), (0, 0, -0.1)) is not None   # stalled 0 s
    assert fs.target(2.71, (1, 2, 3), (0, 0, 0), (0, 0, 0.05)) is None      # stalled 0.21 s
    assert fs.state == 'landed' and fs.landed_s == 2.71


def test_failsafe_disarms_at_the_floor_when_touchdown_is_not_seen():
    fs = MocapFailsafe(FailsafeParams(hold_s=0.1, land_rate_m_s=1.0, touchdown_confirm_s=0.5,
                                      floor_m=-0.5))
    fs.on_pose(0.0)
    fs.target(0.2, (0, 0, 1), (0, 0, 1.0), (0, 0, 0))   # landing from z = 1 at t = 0.2
    t = 0.2
    while fs.target(t, (0, 0, 1), (0, 0, 0), (0, 0, -1.0)) is not None:
        t = round(t + 0.01, 2)
        assert t < 5.0
    # the target reaches the floor 1.5 s into the landing; 0.5 s more, then disarm
    assert t == pytest.approx(0.2 + 1.5 + 0.5, abs=0.011)


def test_failsafe_floor_fallback_waits_for_a_lagging_descent_to_come_down():
    """The floor timer alone disarmed a vehicle whose descent lagged the ramp, in the air
    (a CI run of the bridge failsafe test: 0.1-0.2 m up). It now waits for the estimate to be
    low, and disarms regardless ``floor_backstop_s`` later."""
    p = FailsafeParams(hold_s=0.1, land_rate_m_s=1.0, touchdown_confirm_s=0.5, floor_m=-0.5,
                       floor_disarm_below_m=0.25, floor_backstop_s=2.0)
    fs = MocapFailsafe(p)
    fs.on_pose(0.0)
    fs.target(0.2, (0, 0, 1), (0, 0, 1.0), (0, 0, 0))   # landing from z = 1 at t = 0.2
    t = 0.2
    # still descending (v_z -1 m/s: no touchdown seen), 0.6 m up, past the floor timer (2.2 s)
    while t < 3.0:
        assert fs.target(t, (0, 0, 1), (0, 0, 0.6), (0, 0, -1.0)) is not None, t
        t = round(t + 0.01, 2)
    # low from 3.0 s: disarmed touchdown_confirm_s later
    while fs.target(t, (0, 0, 1), (0, 0, 0.1), (0, 0, -1.0)) is not None:
        t = round(t + 0.01, 2)
        assert t < 5.0
    assert t == pytest.approx(3.5, abs=0.011)
    # an estimate stuck high: the backstop, floor time (2.2 s) + 2 s
    fs = MocapFailsafe(p)
    fs.on_pose(0.0)
    fs.target(0.2, (0, 0, 1), (0, 0, 1.0), (0, 0, 0))
    t = 0.2
    while fs.target(t, (0, 0, 1), (0, 0, 0.6), (0, 0, -1.0)) is not None:
        t = round(t + 0.01, 2)
        assert t < 6.0
    assert t == pytest.approx(0.2 + 1.5 + 0.5 + 2.0, abs=0.011)


def test_failsafe_without_an_estimate_lands_from_the_target_on_the_floor_timer():
    p = FailsafeParams(hold_s=0.1, land_rate_m_s=1.0, touchdown_confirm_s=0.5, floor_m=-0.5)
    fs = MocapFailsafe(p)
    fs.on_pose(0.0)
    assert fs.target(0.2, (0, 0, 1), None, None) == (0, 0, 1)   # landing from the target
    t = 0.2
    while fs.target(t, (0, 0, 1), None, None) is not None:
        t = round(t + 0.01, 2)
        assert t < 5.0
    assert t == pytest.approx(0.2 + 1.5 + 0.5, abs=0.011)   # no backstop wait


def test_failsafe_refuses_a_non_positive_rate():
    with pytest.raises(ValueError, match='land_rate_m_s'):
        FailsafeParams(land_rate_m_s=0.0)
    with pytest.raises(ValueError, match='floor_disarm_below_m'):
        FailsafeParams(floor_disarm_below_m=float('nan'))


# ------------------------------------------------------------- the soak's accounting
def test_soak_counts_published_against_received_and_flags_lost_waits():
    from aerial_manipulator.bench import soak
    diag = {'sim_node': {'value.ticks_published': '100', 'value.lockstep.timeouts': '0',
                         'value.answers./cf1/control/feedforward': '99',
                         'value.answers./cf1/control/l1': '100'},
            'feedforward_node': {'imu.received': '99', 'angular_acceleration.received': '98',
                                 'event.timeout.angular_acceleration': '2'},
            'l1_node': {'imu.received': '100'}}
    rows = {(t, s): (p, r) for t, _, s, p, r in soak.drop_rows(diag)}
    assert rows[('imu', 'feedforward_node')] == (100, 99)
    assert rows[('control/feedforward', 'sim_node')] == (99, 99)
    assert rows[('control/l1', 'sim_node')] == (100, 100)
    assert rows[('imu', 'accel_estimator_node')] == (100, 0)      # no diagnostics: 0 seen
    lost = soak.loss_counters(diag)
    assert lost == {'sim_node lockstep.timeouts': 0,
                    'feedforward_node event.timeout.angular_acceleration': 2}

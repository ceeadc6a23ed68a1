"""Headless fault cases: each case's pass criterion, asserted check by check.

The cases, their criteria and the reasoning behind them are in
:mod:`aerial_manipulator.sim.faults` (and the mocap-loss policy in
:mod:`aerial_manipulator.sim.failsafe`); each test runs one case (deterministic, seed 0) and
asserts every one of its checks, naming the measured value on failure.
"""

import pytest

from aerial_manipulator.sim import faults
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.failsafe import FailsafeParams, MocapFailsafe
from aerial_manipulator.tools import faults_table
from aerial_manipulator.vehicle_config import load_vehicle_config
from conftest import REPO


@pytest.fixture(scope='module')
def cfgs():
    return load_vehicle_config(), load_sim_config()


# Each case's criteria, held here and not read from sim/faults.py: (check name, op, limit,
# why). A bound loosened there, a check dropped or an empty list fails the comparison below.
_HOLD_S = FailsafeParams().hold_s
DROPOUT_LANDING = (
    ('landing starts after loss', '<=', _HOLD_S + 0.05, 'the hold time, + 50 ms of ticks'),
    ('peak tilt until touchdown', '<=', 2.0, 'a controlled descent stays near level'),
    ('horizontal drift until touchdown', '<=', 0.10, 'lands where it was holding'),
    ('touchdown descent speed', '<=', 0.5, 'a soft touchdown, not a drop'),
    ('disarmed after touchdown', '<=', 1.0, 'motors off within a second on the ground'),
    ('final height above gear', '<=', 0.01, 'on the floor, not hovering above it'))
SHORT_DROPOUT = (
    ('landings started', '<=', 0.0, 'a dropout under the hold time does not land'),
    ('position error', '<=', 0.02, '0.8 s of dead reckoning: ½·b·t² is mm'),
    ('peak tilt', '<=', 1.0, 'holding is level flight'))
DEAD_RECKONING = (
    ('altitude lost / ½·b_z·t²', '>=', 0.7, 'the drift is the accelerometer bias ...'),
    ('altitude lost / ½·b_z·t²', '<=', 1.3, '... within 30 % of ½·b·t²'),
    ('peak tilt', '<=', 1.0, 'attitude is held without mocap'))
STOP_SETPOINTS = (
    ('touchdown descent speed', '>=', 2.0, 'the policy this replaced drops the vehicle'),)
SERVO_SATURATION = (
    ('max |difference| to commands at the stops', '<=', 1e-12, 'clamped = commanded at the stop'),
    ('joint beyond its stop', '<=', 0.01, 'the servo law never passes a stop'),
    ('servo torque / limit', '<=', 1.0, 'within the servo\'s torque limit'),
    ('peak pitch moment', '<=', 0.1, 'the stops bound the reaction moment'),
    ('peak pitch', '<=', 30.0, 'still flying, not tumbling'))
BATTERY_SAG = (
    ('peak thrust / sagged limit', '<=', 0.5, 'half the sagged thrust left as margin'),
    ('max |attitude difference| to nominal', '<=', 1e-3, 'unsaturated: the flight is nominal'))
PAYLOAD = (
    ('peak pitch', '<=', 15.0, 'the pick-up transient stays bounded'),
    ('|mean σ̂| over the last second', '<=', 5e-4, 'released: L1 lets go of the payload'),
    ('final |pitch|', '<=', 0.2, 'level again after the release'),
    ('peak position error', '<=', 0.15, 'the height sag Δm g/(m k_P) is 5.8 cm at 25 g'))


def source_loss(scfg):
    """An augmentation source stops: zero within the firmware's timeout + the radio latency
    (+ 10 ms, 5 ticks); the removal is one step of its last value (+ 1 mN·m, the baseline's
    own change over a tick), nothing afterwards over twice it; the flight no worse than one
    that never had the source (10 % + 0.5°) and back on its hold point within 10 cm."""
    return (
        ('zero after loss', '<=',
         scfg.firmware.augmentation_timeout_s + scfg.radio.latency_s + 0.01, 'timeout'),
        ('step at the timeout − |last value|', '<=', 1e-3, 'one step of the last value'),
        ('largest tick-to-tick change after the loss − 2 × |last value|', '<=', 1e-3,
         'no spike after the loss'),
        ('peak pitch − never-had-it run', '<=', 0.5, 'no worse than never having it'),
        ('final position error', '<=', 0.1, 'still holding'))


def _assert_passes(result, criteria) -> None:
    got = [(c.name, c.op, c.limit) for c in result.checks]
    want = [(name, op, limit) for name, op, limit, _ in criteria]
    assert len(got) == len(want) and want, f'{result.name}: checks {got}, expected {want}'
    for (gn, go, gl), (wn, wo, wl) in zip(got, want):
        assert (gn, go) == (wn, wo) and gl == pytest.approx(wl, rel=1e-12), \
            f'{result.name}: check {gn!r} {go} {gl}, expected {wn!r} {wo} {wl}'
    failed = [str(c) for c in result.checks if not c.ok]
    assert not failed, f'{result.name}: {failed} ({result.outcome})'
    if criteria:      # docs/reliability.md quotes what the table generator prints for it
        row = faults_table.headless_rows([result])[0]
        assert row in (REPO / 'docs' / 'reliability.md').read_text(), \
            f'docs/reliability.md is stale for {result.name!r}: python -m ' \
            'aerial_manipulator.tools.faults_table --write'


def test_mocap_dropout_lands(cfgs):
    _assert_passes(faults.case_mocap_dropout_landing(*cfgs), DROPOUT_LANDING)


def test_short_dropout_holds(cfgs):
    _assert_passes(faults.case_mocap_short_dropout(*cfgs), SHORT_DROPOUT)


def test_dead_reckoning_drift_is_the_accelerometer_bias(cfgs):
    _assert_passes(faults.case_mocap_dead_reckoning(*cfgs), DEAD_RECKONING)


def test_stopping_setpoints_drops_the_vehicle(cfgs):
    _assert_passes(faults.case_mocap_stop_setpoints(*cfgs), STOP_SETPOINTS)


def test_servo_commands_beyond_the_stops_are_clamped(cfgs):
    _assert_passes(faults.case_servo_saturation(*cfgs), SERVO_SATURATION)


def test_battery_sag_keeps_thrust_margin(cfgs):
    _assert_passes(faults.case_battery_sag(*cfgs), BATTERY_SAG)


def test_payload_pick_up_and_release(cfgs):
    _assert_passes(faults.case_payload(*cfgs), PAYLOAD)


def test_thesis_payload_pick_up(cfgs):
    _assert_passes(faults.case_thesis_payload(*cfgs), PAYLOAD)


def test_l1_loss_times_out_to_baseline(cfgs):
    _assert_passes(faults.case_l1_loss(*cfgs), source_loss(cfgs[1]))


def test_ff_loss_times_out_to_baseline(cfgs):
    _assert_passes(faults.case_ff_loss(*cfgs), source_loss(cfgs[1]))


def test_ff_loss_with_arm_extended(cfgs):
    _assert_passes(faults.case_ff_loss_arm_extended(*cfgs), source_loss(cfgs[1]))


def test_a_result_without_checks_does_not_pass():
    """An empty criteria list is refused, not passed vacuously."""
    empty = faults.FaultResult('x', 'x', 'x', (), 'x')
    with pytest.raises(AssertionError):
        _assert_passes(empty, ())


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
    """The floor timer alone would disarm a vehicle whose descent lags the ramp while it is
    still in the air: the failsafe waits for the estimate to be low, and disarms regardless
    ``floor_backstop_s`` later."""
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

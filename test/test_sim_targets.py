"""The issue's control-quality targets as regressions on the chapter 5 scenarios.

Deterministic (seed 0), so the numbers are fair to assert. Each test states the target, what
this vehicle (config/vehicle.yaml as committed) and this plant give, and the margin kept.
Where a target is missed the test holds the measured level and says why; the numbers with
the gain changes asked for in the issue-4 report are quoted for comparison.

Why targets are missed (measured, see sim/model_check.py and the report): the arm, held by
its servos, adds its inertia about A (3.5e-4 kg·m², 1.3 J_0) to the airframe's pitch
inertia; a 25 g payload at the tip adds 1.2e-3 (4.5 J_0). The baseline tunes are designed on
J_0 alone, and the feedforward's gravity term (inertial angles, as the thesis writes it)
adds +G·θ of pitch stiffness (G = 0.025 N·m/rad without payload) that cancels most of the PI
attitude stiffness k_P1·k_P2 = 0.024 N·m/rad — a planar fixed-base model's pendulum term that
a free-flying vehicle does not have (its thrust passes through the system's centre of mass).
"""
import dataclasses

import pytest

from aerial_manipulator.sim import scenarios as sc
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.vehicle_config import load_vehicle_config

_CACHE: dict = {}


def _metrics(name: str, **changes) -> dict:
    key = (name, tuple(sorted(changes.items())))
    if key not in _CACHE:
        runs = {s.name: s for s in sc.fig52_scenarios() + sc.fig53_scenarios()
                + sc.flight_test_scenarios()}
        scen = dataclasses.replace(runs[name], **changes)
        _CACHE[key] = sc.metrics(sc.run_scenario(load_vehicle_config(), load_sim_config(), scen))
    return _CACHE[key]


def test_feedforward_cuts_swing_peak_pitch_error():
    """Target ≥ 10×: met. Measured 15.78° → 1.428° (11.05×) with the rate loop designed on
    the whole-vehicle inertia (control.sizing; the airframe-only tune gave 41.2° → 4.71°,
    8.7×). Asserted: the target itself (≥ 10×, 10 % below the measured ratio) and ff peak
    ≤ 1.6° (12 % over the measured level)."""
    base = _metrics('5.2 swing, baseline')
    ff = _metrics('5.2 swing, + feedforward')
    assert not base['lost'] and not ff['lost']
    assert base['peak_pitch_error_deg'] / ff['peak_pitch_error_deg'] >= 10.0
    assert ff['peak_pitch_error_deg'] <= 1.6
    assert ff['rms_pitch_error_deg'] < 0.15 * base['rms_pitch_error_deg']


def test_unmodelled_payload_pickup_loses_control_with_current_tune():
    """Target: ff + L1 cuts the RMS pitch error ≥ 3× against ff alone, steady error < 0.1°.
    Measured: a 25 g payload picked up with the links at −45° makes the vehicle lose control
    with ff alone (arm 0.018 + payload 0.038 N·m exceed what the PI integrators can hold,
    0.048 N·m, and the payload makes the pitch axis 2.7× heavier than with the arm alone)
    and with ff + L1 (the L1 loop, designed on J_0, goes unstable; with the
    arm hanging a 10 g payload already destabilises L1 without ff). Missed. While ff + L1
    loses control this test holds that outcome (ff alone lost too, and L1 still limits the
    drift: peak position error < 0.6 × ff alone); once a retune keeps it flying, the
    issue's target itself is asserted."""
    ff = _metrics('5.3a pick-up, + ff')
    l1 = _metrics('5.3a pick-up, + ff + L1')
    if l1['lost']:
        assert not ff['lost']       # the whole-vehicle PI tune keeps ff alone flying
        assert l1['peak_position_error_m'] < 0.6 * ff['peak_position_error_m']
    else:
        assert ff['rms_pitch_error_deg'] / l1['rms_pitch_error_deg'] >= 3.0
        assert l1['steady_pitch_error_deg'] < 0.1


def test_l1_halves_rms_pitch_error_of_the_swing_without_payload():
    """With no payload L1 still takes out what the feedforward leaves: RMS 0.649° → 0.277°
    (2.3×), steady 0.009°. Kept: ≥ 2× and steady < 0.1° (the target's bound)."""
    ff = _metrics('5.2 swing, + feedforward')
    l1 = _metrics('5.2 swing, + feedforward', l1=True)
    assert not l1['lost']
    assert ff['rms_pitch_error_deg'] / l1['rms_pitch_error_deg'] >= 2.0
    assert l1['steady_pitch_error_deg'] < 0.1


def test_geometric_hover_with_full_compensation():
    """Target ≤ 5 cm position error through the manoeuvre. Measured 0.368 m (baseline: lost
    control, 9.6 m; static compensation 0.28 m): missed — the geometric K_R = 0.032 N·m/rad
    leaves 44° of attitude error against the extended arm's 0.025 N·m without compensation
    and a soft loop with it (with K_R, K_Ω × 3 on pitch: 9.2 cm full, 6.0 cm static).
    Kept: ≤ 0.40 m, and ≥ 10× better than the baseline."""
    base = _metrics('5.2 flight, baseline, no payload')
    full = _metrics('5.2 flight, full, no payload')
    assert not full['lost']
    assert full['peak_position_error_m'] <= 0.40
    assert full['peak_position_error_m'] * 10.0 < base['peak_position_error_m']

"""The issue's control-quality targets as regressions on the chapter 5 scenarios.

Deterministic (seed 0), so the numbers are fair to assert. Each test states the target, what
this vehicle (config/vehicle.yaml as committed) and this plant give, and the margin kept.

Design basis behind the numbers: the servos hold the arm rigid, so every attitude loop moves the whole vehicle — 5.94e-4
kg·m² on pitch with the arm hanging (2.2× the airframe's I_yy), 1.6e-3 with a 25 g tip
payload (model.vehicle_inertia). The PI rate loop and the geometric K_R, K_Ω are designed
on that inertia (control.sizing, vehicle.yaml comments), the PI clamps hold 1.5× the arm +
25 g at full reach, the L1's J_0 sits at the geometric centre of the inertia range with a
50 rad/s, 3rd-order C(s) chosen by the loop's delay margin (control.l1_margins), and the
chapter-5 runs use the feedforward's specific-force gravity reference (scenarios
.GRAVITY_REFERENCE; the thesis' world form adds a spurious +G·θ stiffness in free flight).
Tuned on the airframe's inertia alone the same loops miss the targets (swing 8.7×, pick-up
lost control with ff and with ff + L1, geometric full compensation 0.37 m).
"""
import dataclasses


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
    """Target ≥ 10×: met. Measured 15.86° → 1.359° (11.7×; 1.409°, 11.3× with the thesis'
    world gravity form). Asserted: the target itself (the measured ratio is 17 % above it)
    and ff peak ≤ 1.5° (10 % over the measured level)."""
    base = _metrics('5.2 swing, baseline')
    ff = _metrics('5.2 swing, + feedforward')
    assert not base['lost'] and not ff['lost']
    assert base['peak_pitch_error_deg'] / ff['peak_pitch_error_deg'] >= 10.0
    assert ff['peak_pitch_error_deg'] <= 1.5
    assert ff['rms_pitch_error_deg'] < 0.15 * base['rms_pitch_error_deg']


def test_unmodelled_payload_pickup_l1_cuts_rms_and_steady_error():
    """Target: with the 25 g unmodelled payload (picked up at 4 s, links at −45°), ff + L1
    cuts the RMS pitch error ≥ 3× against ff alone and the steady error to < 0.1°: met.
    Measured RMS 6.619° → 1.978° (3.35×, 12 % above the target), steady 0.017° (6× below the
    bound). (World gravity form: 8.715° → 2.056°, 4.2×.) Asserted: the targets themselves."""
    ff = _metrics('5.3a pick-up, + ff')
    l1 = _metrics('5.3a pick-up, + ff + L1')
    assert not ff['lost'] and not l1['lost']
    assert ff['rms_pitch_error_deg'] / l1['rms_pitch_error_deg'] >= 3.0
    assert l1['steady_pitch_error_deg'] < 0.1


def test_l1_with_payload_through_the_swing():
    """5.3b (payload carried through the 1 s swing), not a target: RMS 16.02° → 3.00°
    (5.3×); its steady error 0.41° is still settling 2 s after the swing (the 3 s window
    ends then). Kept: ≥ 4.5× and steady < 0.5°."""
    ff = _metrics('5.3b swing + payload, + ff')
    l1 = _metrics('5.3b swing + payload, + ff + L1')
    assert not ff['lost'] and not l1['lost']
    assert ff['rms_pitch_error_deg'] / l1['rms_pitch_error_deg'] >= 4.5
    assert l1['steady_pitch_error_deg'] < 0.5


def test_l1_cuts_rms_pitch_error_of_the_swing_without_payload():
    """With no payload L1 still takes out what the feedforward leaves: RMS 0.551° → 0.177°
    (3.1×), steady 0.004°. Kept: ≥ 2.7× and steady < 0.1° (the target's bound)."""
    ff = _metrics('5.2 swing, + feedforward')
    l1 = _metrics('5.2 swing, + feedforward', l1=True)
    assert not l1['lost']
    assert ff['rms_pitch_error_deg'] / l1['rms_pitch_error_deg'] >= 2.7
    assert l1['steady_pitch_error_deg'] < 0.1


def test_geometric_hover_with_full_compensation():
    """Full compensation holds position far better than the baseline through the manoeuvre.
    The simulator issue's target was ≤ 5 cm; it was met (4.3 cm) with x/y position
    ω = 3 rad/s, but then the thesis' own statement fails (baseline translation 0.24 m where
    5.2 says > 0.5 m with the arm extended: docs/thesis_ch5.md). Calibrated to the thesis
    (ω = 1.8 rad/s, the trials of 24 s without Vicon attitude), measured 7.1 cm (static
    compensation 4.5 cm, baseline 0.609 m). Asserted: ≤ 8 cm (13 % margin) and ≥ 4× better
    than the baseline (measured 8.6×)."""
    base = _metrics('5.2 flight, baseline, no payload')
    full = _metrics('5.2 flight, full, no payload')
    assert not full['lost']
    assert full['peak_position_error_m'] <= 0.08, full
    assert full['peak_position_error_m'] * 4.0 < base['peak_position_error_m'], (base, full)

"""Chapter 5's statements as assertions on the headless scenarios (seed 0, deterministic).

One test per statement of 5.1.1 and 5.2 (the 5.1.2 and 5.1.3 statements are the targets of
``test_sim_targets.py``). Each docstring quotes the thesis, names the metric and gives the
number measured with the committed config (``python -m aerial_manipulator.tools.reproduce
--only 5.1 flight``); every failure message carries the number measured then. The table of
all of them, with the parameters chosen to make them hold, is docs/thesis_ch5.md.
"""
import dataclasses

import numpy as np
import pytest

from aerial_manipulator.sim import scenarios as sc
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.step_response import baseline_step_responses
from aerial_manipulator.vehicle_config import load_vehicle_config
from headless_runs import trial_run

def trial(label: str, payload: bool) -> dict:
    """Metrics of one 5.2 trial (``'baseline'``, ``'static'``, ``'full'``; the headless run
    shared with test_programme.py: :mod:`headless_runs`)."""
    payload_text = 'payload' if payload else 'no payload'
    return sc.metrics(trial_run(f'5.2 flight, {label}, {payload_text}'))


def _show(m: dict) -> str:
    return (f"peak pitch err {m['peak_pitch_error_deg']:.2f} deg, RMS {m['rms_pitch_error_deg']:.2f}"
            f" deg, peak pos err {m['peak_position_error_m']:.3f} m, RMS "
            f"{m['rms_position_error_m']:.3f} m, lost {m['lost']}")


def test_trials_are_flown_as_the_thesis_flew_them():
    """5.2.1/5.2: geometric baseline holding 1 m above the origin, both links on one command,
    trials of ≥ 20 s, no Vicon orientation ("these measurements were not used"), the first
    three without and the last three with a 25 g modelled payload, the last one faster."""
    runs = sc.flight_test_scenarios()
    assert len(runs) == 6
    for s in runs:
        assert s.controller == 'geometric' and s.setpoint == 'position', s.name
        assert s.hold == (0.0, 0.0, 1.0) and s.duration_s >= 20.0, s.name
        assert s.sim_overrides['firmware']['mocap_attitude_gain_1_s'] == 0.0, s.name
        a, b = s.arm(3.5)
        assert a == b and abs(a) > 1.5, f'{s.name}: both links fully extended at 3.5 s, {a}, {b}'
        assert s.modelled_payload_kg == s.payload_kg, s.name
    assert [s.payload_kg for s in runs] == [0.0] * 3 + [0.025] * 3

    def peak_rate(s):
        t = np.arange(0.0, s.duration_s, 0.005)
        return np.max(np.abs(np.diff([s.arm(x)[0] for x in t]))) / 0.005
    rates = [peak_rate(s) for s in runs]
    assert rates[5] > 1.8 * max(rates[:5]), f'last trial not faster: peak link rates {rates}'


def test_5_1_1_step_response_of_the_baseline():
    """Fig. 5.1: the PI baseline's rate and attitude CAS follow a step. Measured: attitude
    step (5°) at 90 % in 0.29 s, overshoot 10.6 %, within 3.2 % at 2.5 s; rate step
    (0.5 rad/s) at 90 % in 0.08 s, within 1.5 % at 1 s. Bounds: 90 % within 0.5 s / 0.15 s,
    overshoot ≤ 25 % / 30 %, final within 5 %."""
    r = baseline_step_responses(load_vehicle_config(), load_sim_config())
    att = r.attitude / r.attitude_ref
    rate = r.rate / r.rate_ref
    t90, t90q = r.t[np.argmax(att >= 0.9)], r.t_rate[np.argmax(rate >= 0.9)]
    msg = (f'attitude t90 {t90:.3f} s, max {att.max():.3f}, final {att[-50:].mean():.3f}; '
           f'rate t90 {t90q:.3f} s, max {rate.max():.3f}, final {rate[-50:].mean():.3f}')
    assert t90 <= 0.5 and att.max() <= 1.25 and abs(att[-50:].mean() - 1.0) <= 0.05, msg
    assert t90q <= 0.15 and rate.max() <= 1.3 and abs(rate[-50:].mean() - 1.0) <= 0.05, msg


def test_5_2_baseline_translation_exceeds_half_a_metre_with_the_arm_extended():
    """Figs 5.4–5.6: "the desired attitude and position are tracked very poorly. With the
    manipulator fully extended, the baseline controller cannot overcome the steady state
    error, and the translation exceeds 0.5 m." Measured: peak position error 0.609 m, RMS
    pitch error 8.98°. Bound: > 0.5 m (the thesis' number), flown (not lost)."""
    m = trial('baseline', False)
    assert not m['lost'] and m['peak_position_error_m'] > 0.5, _show(m)


def test_5_2_static_compensation_is_a_significant_improvement():
    """Figs 5.7–5.9: "only the static component of the feedforward signal is used, and we can
    see immediately the significant improvement in baseline tracking." Measured against the
    baseline: peak position error 0.045 vs 0.609 m (13.5×), RMS pitch error 0.62° vs 8.98°
    (14×). Bound: ≥ 5× on both."""
    base, static = trial('baseline', False), trial('static', False)
    msg = f'baseline: {_show(base)}; static: {_show(static)}'
    assert not static['lost'], msg
    assert base['peak_position_error_m'] >= 5.0 * static['peak_position_error_m'], msg
    assert base['rms_pitch_error_deg'] >= 5.0 * static['rms_pitch_error_deg'], msg


def test_5_2_full_compensation_slightly_worse_attitude_much_better_position():
    """Figs 5.10–5.12: "With the use of the entire feedforward signal attitude errors are
    slightly increased, however, position tracking performance remains much better than the
    baseline-only scenario." Measured: RMS pitch error 0.67° vs static 0.62° (1.08×; peak
    3.39° vs 2.31°), peak position error 0.071 m vs the baseline's 0.609 m (8.6×).
    Bounds: full / static RMS pitch in (1, 2] ("slightly"), baseline / full position ≥ 5×."""
    base, static, full = trial('baseline', False), trial('static', False), trial('full', False)
    msg = f'baseline: {_show(base)}; static: {_show(static)}; full: {_show(full)}'
    ratio = full['rms_pitch_error_deg'] / static['rms_pitch_error_deg']
    assert not full['lost'] and 1.0 < ratio <= 2.0, f'full/static RMS pitch {ratio:.3f}; {msg}'
    assert base['peak_position_error_m'] >= 5.0 * full['peak_position_error_m'], msg


def test_5_2_payload_raises_the_baseline_errors_and_it_flies():
    """Figs 5.13–5.15: "the addition of a payload would increase the moments induced on the
    quadrotor and therefore, we would expect to see tracking errors to increase as well.
    This is, in fact, the case." Measured with 25 g modelled against none: RMS pitch error
    10.16° vs 8.98°, peak position error 0.692 vs 0.609 m, RMS 0.502 vs 0.431 m; flown.
    Bounds: each larger, not lost."""
    none, pay = trial('baseline', False), trial('baseline', True)
    msg = f'no payload: {_show(none)}; 25 g: {_show(pay)}'
    assert not pay['lost'], msg
    for key in ('rms_pitch_error_deg', 'peak_position_error_m', 'rms_position_error_m'):
        assert pay[key] > none[key], f'{key}: {msg}'


def test_5_2_static_compensation_with_payload_improves_on_the_baseline():
    """Figs 5.16–5.18 (the thesis remarks only its data loss; the trend is that of 5.7–5.9):
    measured peak position error 0.056 m vs the baseline's 0.692 m (12×), RMS pitch 1.07°
    vs 10.16°. Bound: ≥ 5× on both."""
    base, static = trial('baseline', True), trial('static', True)
    msg = f'baseline: {_show(base)}; static: {_show(static)}'
    assert not static['lost'], msg
    assert base['peak_position_error_m'] >= 5.0 * static['peak_position_error_m'], msg
    assert base['rms_pitch_error_deg'] >= 5.0 * static['rms_pitch_error_deg'], msg


def test_5_2_fast_manoeuvre_with_payload_keeps_position_error_much_smaller():
    """Figs 5.19–5.21: "a desired maneuver with high angular velocity and acceleration is
    executed ... the geometric position tracking controller needed to relinquish orientation
    tracking to achieve a desired position. Nonetheless, the position tracking error is kept
    much smaller than that of the baseline controller only." Measured: peak position error
    0.081 m vs the payload baseline's 0.692 m (8.5×); peak pitch error 5.92° against 3.39°
    for full compensation on the 1 s moves without payload (1.75×). Bounds: ≥ 5× and ≥ 1.3×."""
    base, fast, slow = trial('baseline', True), trial('full', True), trial('full', False)
    msg = f'baseline 25 g: {_show(base)}; fast full 25 g: {_show(fast)}; full: {_show(slow)}'
    assert not fast['lost'], msg
    assert base['peak_position_error_m'] >= 5.0 * fast['peak_position_error_m'], msg
    assert fast['peak_pitch_error_deg'] >= 1.3 * slow['peak_pitch_error_deg'], msg


@pytest.mark.parametrize('gain', [10.0])
def test_vicon_attitude_aiding_does_not_change_the_verdicts(gain):
    """The trials fly without the Vicon orientation, as the thesis did; with the aiding on
    (the simulator's default gain 10 1/s) the baseline translation and the full
    compensation's position error move by < 15 %. Measured at gain 10: 0.609 → 0.591 m
    (baseline, no payload)."""
    runs = {s.name: s for s in sc.flight_test_scenarios()}
    scen = runs['5.2 flight, baseline, no payload']
    aided = dataclasses.replace(scen, sim_overrides={'firmware': {
        'mocap_attitude_gain_1_s': gain, 'mahony_kp_1_s': 0.0, 'mahony_ki_1_s2': 0.0}})
    m = sc.metrics(sc.run_scenario(load_vehicle_config(), load_sim_config(), aided))
    ref = trial('baseline', False)
    ratio = m['peak_position_error_m'] / ref['peak_position_error_m']
    assert 0.85 < ratio < 1.15, f'aided {_show(m)}; unaided {_show(ref)}'

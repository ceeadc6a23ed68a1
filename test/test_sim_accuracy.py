"""The plant's integrator and time step, chosen by accuracy against a fine-step reference.

The committed ``physics`` settings (config/sim.yaml) must give the chapter-5 metrics of
:data:`aerial_manipulator.sim.accuracy.SCENARIO_NAMES` within
:data:`~aerial_manipulator.sim.accuracy.TOLERANCES` of MuJoCo RK4 at 0.25 ms. Measured
(implicitfast, 1 ms): worst metric at 0.89 of its allowance (the geometric flight's peak
position error, 42.9 vs 44.1 mm against 1.3 mm allowed). Explicit Euler at 1 ms is the
faster setting the tolerance must and does refuse: the servo PD's damping is explicit
there and the feedforward swing's position error grows from 7.1 cm to 5.4 m.
"""
from aerial_manipulator.sim import accuracy as acc
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.vehicle_config import load_vehicle_config

_REF: dict = {}


def _failures(checks):
    return [c for c in checks if not c.ok]


def test_committed_settings_match_the_fine_step_reference():
    scfg = load_sim_config()
    ph = scfg.physics
    checks = acc.accuracy_checks(load_vehicle_config(), scfg, ph.integrator, ph.timestep_s,
                                 reference_cache=_REF)
    assert len(checks) == 6 * len(acc.SCENARIO_NAMES)
    assert not _failures(checks), _failures(checks)
    assert acc.worst_fraction(checks) <= 1.0


def test_explicit_euler_at_1ms_is_refused():
    checks = acc.accuracy_checks(load_vehicle_config(), load_sim_config(), 'Euler', 0.001,
                                 names=('5.2 swing, + feedforward',), reference_cache=_REF)
    bad = {c.metric for c in _failures(checks)}
    assert {'peak_position_error_m', 'peak_pitch_error_deg'} <= bad


def test_compare_tolerance_rule():
    """max(rel·|ref|, floor): 3 % of 1.0° is 0.03°; near zero the 0.02° floor holds."""
    ref = {k: 0.0 for k in acc.TOLERANCES} | {'peak_pitch_error_deg': 1.0, 'lost': False}
    ok = dict(ref, peak_pitch_error_deg=1.029, rms_pitch_error_deg=0.019)
    bad = dict(ref, peak_pitch_error_deg=1.031, rms_pitch_error_deg=0.021, lost=True)
    assert all(c.ok for c in acc.compare('x', ref, ok))
    failed = {c.metric for c in acc.compare('x', ref, bad) if not c.ok}
    assert failed == {'peak_pitch_error_deg', 'rms_pitch_error_deg', 'lost'}

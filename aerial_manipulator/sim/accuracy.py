"""Accuracy test of the plant's integrator and time step against a fine-step reference.

The physics settings (``physics.integrator``, ``physics.timestep_s`` of ``config/sim.yaml``)
are chosen by what they do to the numbers users read, not by habit: each candidate flies
chapter-5 scenarios of the thesis (:mod:`aerial_manipulator.sim.scenarios`) and its metrics
(:func:`~aerial_manipulator.sim.scenarios.metrics`) are compared with the same scenarios
flown by MuJoCo's RK4 at a quarter of the step (:data:`REFERENCE`). The noise streams, the
firmware's 500 Hz ticks and the 1 kHz IMU are the same in both (they run on sim time), so
what differs is the integration of the multibody physics, the rotor lag and the servo law.

A metric passes when ``|candidate − reference| ≤ max(rel · |reference|, abs)``
(:data:`TOLERANCES`, units those of the metric); ``lost`` must be equal. The relative part
is the scale of a metric's own meaning (a peak pitch error read to a few per cent); the
absolute floor keeps near-zero metrics from failing on noise-level differences
(0.02° of pitch, 1 mm of position — a tenth of the Vicon noise-driven jitter).
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

from aerial_manipulator.sim import scenarios as sc_mod
from aerial_manipulator.sim.config import INTEGRATORS
from aerial_manipulator.vehicle_config import merge

#: The reference: RK4 at 0.25 ms (4 kHz physics; the IMU's 1 kHz still divides it).
REFERENCE = ('RK4', 0.00025)
#: The candidates the benchmark and the choice consider: each integrator at 1 ms (the IMU's
#: 1 kHz must divide the physics rate, so 1 ms is the longest step the sensors allow).
CANDIDATES = tuple((name, 0.001) for name in INTEGRATORS)
#: metric -> (relative tolerance, absolute floor in the metric's unit).
TOLERANCES = {
    'peak_pitch_error_deg': (0.03, 0.02),
    'rms_pitch_error_deg': (0.03, 0.02),
    'peak_position_error_m': (0.03, 0.001),
    'rms_position_error_m': (0.03, 0.001),
    'peak_torque_nm': (0.03, 2e-4),
}
#: Chapter-5 scenarios the test flies: the swing without and with feedforward (the fastest
#: arm motion), the unmodelled payload through the swing with ff + L1, and the geometric
#: position-hold flight with full compensation (radio in the loop).
SCENARIO_NAMES = ('5.2 swing, baseline', '5.2 swing, + feedforward',
                  '5.3b swing + payload, + ff + L1', '5.2 flight, full, no payload')


class Check(NamedTuple):
    """One metric of one scenario: reference and candidate value, allowed deviation, pass."""

    scenario: str
    metric: str
    reference: float
    candidate: float
    allowed: float
    ok: bool


def scenarios(names=SCENARIO_NAMES) -> list:
    """The named chapter-5 scenarios (:data:`SCENARIO_NAMES` by default)."""
    runs = {s.name: s for s in sc_mod.fig52_scenarios() + sc_mod.fig53_scenarios()
            + sc_mod.flight_test_scenarios()}
    return [runs[n] for n in names]


def with_physics(scenario, integrator: str, timestep_s: float):
    """``scenario`` flown with MuJoCo ``integrator`` at ``timestep_s`` s."""
    over = merge(scenario.sim_overrides,
                 {'physics': {'integrator': integrator, 'timestep_s': timestep_s}})
    return dataclasses.replace(scenario, sim_overrides=over)


def fly_metrics(vcfg, scfg, scenario, integrator: str, timestep_s: float) -> dict:
    """The :func:`~aerial_manipulator.sim.scenarios.metrics` of one flight with these settings."""
    traj = sc_mod.run_scenario(vcfg, scfg, with_physics(scenario, integrator, timestep_s))
    return sc_mod.metrics(traj)


def compare(name: str, reference: dict, candidate: dict) -> list[Check]:
    """Every :data:`TOLERANCES` metric of one scenario, plus ``lost`` (must be equal)."""
    out = []
    for key, (rel, floor) in TOLERANCES.items():
        r, c = reference[key], candidate[key]
        allowed = max(rel * abs(r), floor)
        out.append(Check(name, key, r, c, allowed, abs(c - r) <= allowed))
    lr, lc = float(reference['lost']), float(candidate['lost'])
    out.append(Check(name, 'lost', lr, lc, 0.0, lr == lc))
    return out


def accuracy_checks(vcfg, scfg, integrator: str, timestep_s: float, *,
                    names=SCENARIO_NAMES, reference_cache: dict | None = None) -> list[Check]:
    """All checks of one candidate setting against :data:`REFERENCE` on ``names``.

    ``reference_cache`` (scenario name -> metrics) saves the reference flights between
    candidates of one run."""
    cache = {} if reference_cache is None else reference_cache
    checks = []
    for s in scenarios(names):
        if s.name not in cache:
            cache[s.name] = fly_metrics(vcfg, scfg, s, *REFERENCE)
        checks += compare(s.name, cache[s.name], fly_metrics(vcfg, scfg, s, integrator,
                                                             timestep_s))
    return checks


def worst_fraction(checks: list[Check]) -> float:
    """The largest |candidate − reference| / allowed over ``checks`` (≤ 1 passes; a differing
    ``lost`` counts as infinity)."""
    worst = 0.0
    for c in checks:
        if c.allowed == 0.0:
            worst = max(worst, 0.0 if c.ok else float('inf'))
        else:
            worst = max(worst, abs(c.candidate - c.reference) / c.allowed)
    return worst

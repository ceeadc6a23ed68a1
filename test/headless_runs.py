"""Headless runs of the committed 5.2 trials, flown once per test session and shared.

``test_thesis_ch5.py`` checks chapter 5's statements on the six trials of
:func:`aerial_manipulator.sim.scenarios.flight_test_scenarios` and ``test_programme.py``
compares the programme's trials (the same scenarios) over the ROS graph against them. A run
is deterministic (seed 0, the committed vehicle and simulator config, nothing read from the
clock), so both modules may read one: a 24 s trial costs ~3 s of CPU on a quiet host, and
the six were flown twice per suite.
"""
from __future__ import annotations

from aerial_manipulator.sim import scenarios as sc
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.vehicle_config import load_vehicle_config

_RUNS: dict[str, sc.Trajectory] = {}


def trial_names() -> list[str]:
    """The six trials' scenario names, in the thesis' order."""
    return [s.name for s in sc.flight_test_scenarios()]


def trial_run(name: str) -> sc.Trajectory:
    """The headless trajectory of the 5.2 trial ``name`` (flown on first use)."""
    if name not in _RUNS:
        scenario = {s.name: s for s in sc.flight_test_scenarios()}[name]
        _RUNS[name] = sc.run_scenario(load_vehicle_config(), load_sim_config(), scenario)
    return _RUNS[name]

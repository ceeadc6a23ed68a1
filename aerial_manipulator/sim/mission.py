"""Ground-station missions that ``sim_node`` can fly by itself, tick-exact (``mission`` param).

A mission is a :class:`~aerial_manipulator.sim.scenarios.Scenario` (the headless scenarios'
type): the position to hold, the arm's command profile and the payload events. Flown by
``sim_node`` it does what a ground-station script would — publishes ``cmd/pose`` and
``arm/command`` (so ``feedforward_node`` sees the arm command) and sends them to the vehicle —
but at exact control ticks, so a lockstep run is deterministic and matches the headless run of
the same scenario (:func:`aerial_manipulator.sim.scenarios.run_scenario`) command for command:
setpoint and servo commands to the vehicle every 10 ms, the arm command to the graph every
tick, the payload changed at its time.

The feedforward / L1 fields of the scenario are not the mission's business: in the ROS graph
they are which nodes run (``feedforward_node mode:=…``, ``l1_node`` present or not).
"""
from __future__ import annotations

import math

import dataclasses

from aerial_manipulator.sim import programme
from aerial_manipulator.sim.scenarios import Scenario, swing_profile, waypoint_profile

#: Names accepted by sim_node's ``mission`` parameter: these, and the segments of the
#: thesis' flight programme (:data:`aerial_manipulator.sim.programme.MISSIONS`: ``takeoff``,
#: ``trial1`` … ``trial6``, ``l1_pickup``, ``land``), each flown as its scenario defines it
#: (its own duration, payload and modelled payload).
MISSIONS = ('none', 'hover', 'flight_test', 'payload_swing',
            'flight_test_geometric') + programme.MISSIONS
#: The flight test's hover point, m (world): 1 m above the origin (thesis 5.2).
FLIGHT_TEST_HOLD_M = (0.0, 0.0, 1.0)
#: Its unmodelled payload at the end effector, kg (thesis 5.1.3 / 5.2: 25 g).
FLIGHT_TEST_PAYLOAD_KG = 0.025


def flight_test_scenario(*, duration_s: float = 6.0, feedforward: str = 'off',
                         l1: bool = False, payload_kg: float = FLIGHT_TEST_PAYLOAD_KG,
                         seed: int = 0) -> Scenario:
    """The thesis' flight test as flown here: PI baseline holding 1 m above the origin, both
    links tracking the same angle command, with an unmodelled tip payload (kg) from the start.

    Arm (body-relative, rad; 1 s cosine moves): hanging (0), then fully forward (−π/2) at
    0.5 s, a full swing to fully backward (+π/2) starting at ``duration/2 − 0.5`` s, back to
    hanging at ``duration − 1.5`` s; so the arm spends time extended each way (the steady
    payload torque the L1 must find) and swings through its range in 1 s (the feedforward's
    case). ``duration_s`` ≥ 4.
    """
    if not duration_s >= 4.0:
        raise ValueError(f'duration_s must be >= 4 s, got {duration_s!r}')
    moves = ((0.5, -math.pi / 2, 1.0), (0.5 * duration_s - 0.5, math.pi / 2, 1.0),
             (duration_s - 1.5, 0.0, 1.0))
    name = {('off', False): 'baseline', ('full', False): 'feedforward',
            ('full', True): 'feedforward + L1'}.get((feedforward, l1),
                                                    f'ff {feedforward}, L1 {l1}')
    return Scenario(name=name, duration_s=duration_s, arm=waypoint_profile(0.0, moves),
                    controller='pi', feedforward=feedforward, l1=l1, setpoint='position',
                    hold=FLIGHT_TEST_HOLD_M, payload_kg=payload_kg, payload_time_s=0.0,
                    seed=seed)


def payload_swing_scenario(*, duration_s: float = 5.0, feedforward: str = 'off',
                           l1: bool = False, payload_kg: float = FLIGHT_TEST_PAYLOAD_KG,
                           seed: int = 0) -> Scenario:
    """Fig. 5.3b shortened: zero pitch reference with altitude hold at 1 m, the unmodelled
    payload (kg) from the start, the links reaching fully forward then swinging fully
    backward in 1 s at ``duration − 3`` s; metrics over the last 3 s (swing and settling).
    As :func:`aerial_manipulator.sim.scenarios.fig53_scenarios` but ``duration_s`` (≥ 4) long,
    with the radio link in the loop (the ROS graph is on the ground side of it)."""
    if not duration_s >= 4.0:
        raise ValueError(f'duration_s must be >= 4 s, got {duration_s!r}')
    t_swing = duration_s - 3.0
    name = {('off', False): 'baseline', ('full', False): 'feedforward',
            ('full', True): 'feedforward + L1'}.get((feedforward, l1),
                                                    f'ff {feedforward}, L1 {l1}')
    return Scenario(name=name, duration_s=duration_s,
                    arm=swing_profile(t_swing, settle_s=min(2.0, 0.5 * t_swing)),
                    feedforward=feedforward, l1=l1, setpoint='attitude',
                    hold=FLIGHT_TEST_HOLD_M, payload_kg=payload_kg, payload_time_s=0.0,
                    metric_window_s=(t_swing, duration_s), seed=seed)


def mission_scenario(name: str, *, duration_s: float, payload_kg: float) -> Scenario | None:
    """The scenario for sim_node's ``mission`` parameter (None for ``'none'``); ``'hover'``
    holds the flight test's point with the arm hanging."""
    if name == 'none':
        return None
    if name == 'hover':
        return Scenario(name='hover', duration_s=duration_s, arm=waypoint_profile(0.0, ()),
                        setpoint='position', hold=FLIGHT_TEST_HOLD_M, payload_kg=payload_kg)
    if name == 'flight_test':
        return flight_test_scenario(duration_s=duration_s, payload_kg=payload_kg)
    if name == 'payload_swing':
        return payload_swing_scenario(duration_s=duration_s, payload_kg=payload_kg)
    if name == 'flight_test_geometric':   # the flight test under the geometric baseline
        from aerial_manipulator.sim.l1_geometric_flight import geometric_flight_scenario
        return geometric_flight_scenario(duration_s=duration_s, payload_kg=payload_kg)
    found = programme.programme_scenario(name)
    if found is not None:
        return found
    raise ValueError(f'mission must be one of {list(MISSIONS)}, got {name!r}')


def mission_vehicle(vcfg, scenario: Scenario):
    """The vehicle build the firmware flies ``scenario`` with: ``vcfg`` with the scenario's
    modelled payload (kg) when it has one, as the headless run does."""
    if scenario.modelled_payload_kg == vcfg.manipulator.modelled_payload_kg:
        return vcfg
    return dataclasses.replace(vcfg, manipulator=dataclasses.replace(
        vcfg.manipulator, modelled_payload_kg=scenario.modelled_payload_kg))

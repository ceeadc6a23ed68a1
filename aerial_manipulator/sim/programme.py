"""The thesis' flight programme (chapter 5), segment by segment, and its take-off/landing checks.

:data:`PROGRAMME` is what the main job (``flight``) flies over the ROS graph and what the
tests fly headless: take-off from the ground to a hover 1 m above the origin, the six trials
of 5.2 (:func:`~aerial_manipulator.sim.scenarios.flight_test_scenarios`: geometric baseline,
both links on one command, 24 s each, the last faster), the unknown-payload L1 trial of
5.1.3 (the 25 g pick-up, PI baseline + feedforward + L1), and the landing (descent, touchdown,
disarm). Each segment is its own run from its start state — the ground, or a settled hover —
as each of the thesis' trials was its own flight.

Take-off: landed and disarmed at t = 0, the ground station arms the vehicle and moves the
position setpoint from the landed height up to 1 m (cosine blend, :data:`TAKEOFF_MOVE`).
Landing: from the hover the setpoint moves down to :data:`LAND_TARGET_BELOW_M` under the
landed height (so the vehicle settles on its gear rather than hovering just above it) over
:data:`LAND_MOVE`; :class:`Touchdown` watches the Vicon height and disarms once the vehicle
has sat on its gear for :data:`TOUCHDOWN_HOLD_S`. Heights are the airframe centre, m, world
z up; the landed height is ``physics.landing_gear_height_m``.

The arm hangs (0 rad) on the ground: the simulated links do not collide with the floor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.sim import scenarios as sc

#: Take-off setpoint move (t0 s, duration s) from the landed height to the hover height.
TAKEOFF_MOVE = (0.5, 3.0)
TAKEOFF_S = 6.0
#: Landing: hold 1 s, then the setpoint moves down over this (t0 s, duration s).
LAND_MOVE = (1.0, 4.0)
LAND_S = 7.0
LAND_TARGET_BELOW_M = 0.05
#: Touchdown: Vicon height within this of the landed height ...
TOUCHDOWN_BAND_M = 0.01
#: ... for this long, s: then the ground station disarms.
TOUCHDOWN_HOLD_S = 0.2
HOVER_M = (0.0, 0.0, 1.0)


def _vertical_profile(t0: float, duration: float, z0: float, z1: float):
    def profile(t: float) -> tuple[float, float, float]:
        return HOVER_M[0], HOVER_M[1], sc.smooth_move(t, t0, duration, z0, z1)
    return profile


def takeoff_scenario(landed_z_m: float) -> sc.Scenario:
    """Take-off (module doc); ``landed_z_m`` the airframe centre's landed height, m."""
    return sc.Scenario('take-off', TAKEOFF_S, sc.waypoint_profile(0.0, ()),
                       controller='geometric', setpoint='position', hold=HOVER_M,
                       start_landed=True, tap='logs', gravity_reference=sc.GRAVITY_REFERENCE,
                       hold_profile=_vertical_profile(*TAKEOFF_MOVE, landed_z_m, HOVER_M[2]),
                       sim_overrides=sc.NO_VICON_ATTITUDE)


def landing_scenario(landed_z_m: float) -> sc.Scenario:
    """Landing (module doc) from the hover at 1 m."""
    target = landed_z_m - LAND_TARGET_BELOW_M
    return sc.Scenario('landing', LAND_S, sc.waypoint_profile(0.0, ()),
                       controller='geometric', setpoint='position', hold=HOVER_M,
                       disarm_on_touchdown=True, tap='logs',
                       gravity_reference=sc.GRAVITY_REFERENCE,
                       hold_profile=_vertical_profile(*LAND_MOVE, HOVER_M[2], target),
                       sim_overrides=sc.NO_VICON_ATTITUDE)


def l1_trial_scenario() -> sc.Scenario:
    """5.1.3: the 25 g payload picked up unknown at 4 s, PI baseline + feedforward + L1."""
    return {s.name: s for s in sc.fig53_scenarios()}['5.3a pick-up, + ff + L1']


@dataclass(frozen=True)
class Segment:
    """One run of the programme: its sim_node ``mission`` name, the scenario, and the rate
    of the vehicle topics to the ground graph (100 Hz: the radio's log blocks, the trials'
    ``tap='logs'``; 500 Hz: the thesis' co-located simulation, ``tap='vehicle'``)."""

    mission: str
    scenario: sc.Scenario
    control_rate_hz: float


def programme(landed_z_m: float = 0.05) -> list[Segment]:
    """The segments in flying order (module doc)."""
    trials = sc.flight_test_scenarios()
    segs = [Segment('takeoff', takeoff_scenario(landed_z_m), 100.0)]
    segs += [Segment(f'trial{i}', s, 100.0) for i, s in enumerate(trials, 1)]
    segs.append(Segment('l1_pickup', l1_trial_scenario(), 500.0))
    segs.append(Segment('land', landing_scenario(landed_z_m), 100.0))
    return segs


def programme_scenario(mission: str, landed_z_m: float = 0.05) -> sc.Scenario | None:
    """The scenario of one programme mission name, or None if it is not one."""
    for seg in programme(landed_z_m):
        if seg.mission == mission:
            return seg.scenario
    return None


#: sim_node mission names of the programme.
MISSIONS = tuple(s.mission for s in programme())


class Touchdown:
    """Ground-station touchdown detector: True once the Vicon height ``z`` (m) has stayed
    within :data:`TOUCHDOWN_BAND_M` of ``landed_z_m`` for :data:`TOUCHDOWN_HOLD_S` (sim s)."""

    def __init__(self, landed_z_m: float) -> None:
        self.landed_z_m = float(landed_z_m)
        self._since: float | None = None
        self.done = False

    def update(self, t: float, z: float) -> bool:
        """Feed one height sample at time ``t`` s; returns :attr:`done`."""
        if z <= self.landed_z_m + TOUCHDOWN_BAND_M:
            if self._since is None:
                self._since = t
            if t - self._since >= TOUCHDOWN_HOLD_S - 1e-9:
                self.done = True
        else:
            self._since = None
        return self.done


def takeoff_metrics(traj, hover_z_m: float = HOVER_M[2], band_m: float = 0.05) -> dict:
    """Time (s) from t = 0 until the height stays within ``band_m`` of ``hover_z_m`` (inf
    if it never does) and the overshoot above it, m (≥ 0)."""
    z = traj.position[:, 2]
    outside = np.flatnonzero(np.abs(z - hover_z_m) > band_m)
    settled = (math.inf if outside.size and outside[-1] == z.size - 1
               else float(traj.t[outside[-1] + 1]) if outside.size else float(traj.t[0]))
    return {'time_to_hover_s': settled, 'overshoot_m': max(0.0, float(z.max() - hover_z_m))}


def landing_metrics(traj, landed_z_m: float) -> dict:
    """Touchdown: the first sample within :data:`TOUCHDOWN_BAND_M` of the landed height.
    Its descent speed (m/s, > 0 down, over the 0.1 s before it), its time (s), and how long
    after it the motors went off (s; inf if they never did)."""
    z, t = traj.position[:, 2], traj.t
    hit = np.flatnonzero(z <= landed_z_m + TOUCHDOWN_BAND_M)
    if not hit.size:
        return {'touchdown_s': math.inf, 'touchdown_speed_m_s': math.nan,
                'disarm_delay_s': math.inf}
    i = int(hit[0])
    j = max(0, i - 10)
    speed = float((z[j] - z[i]) / (t[i] - t[j])) if i > j else 0.0
    off = np.flatnonzero(~traj.motors_on[i:]) if traj.motors_on is not None else np.array([])
    delay = float(t[i + off[0]] - t[i]) if off.size else math.inf
    return {'touchdown_s': float(t[i]), 'touchdown_speed_m_s': speed, 'disarm_delay_s': delay}

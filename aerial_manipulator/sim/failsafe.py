"""Ground-station policy for a lost mocap feed: hold briefly, then land under control.

ROS-free, called once per setpoint period with what the ground station knows: when the last
Vicon pose arrived, the operator's target, and the vehicle's own position/velocity estimate
from its logs (m, m/s, world). :class:`MocapFailsafe` is the policy the fault cases
(:mod:`aerial_manipulator.sim.faults`) show to be safe, and the one ``bridge_node`` runs
(:class:`~aerial_manipulator.crazyflie.bridge_logic.SetpointGuard`); :class:`StopSetpoints`
is the bridge's former policy, kept as the unsafe comparison.

Why (measured in :mod:`aerial_manipulator.sim.faults`): with Vicon gone the firmware
dead-reckons on the accelerometer, whose bias b integrates to ½·b·t² of position error —
0.5 m of altitude after 7 s with b_z = 0.02 m/s², so holding a long dropout is unsafe; and
stopping the setpoints makes the supervisor cut the motors 2 s later, in mid-air. So, as
PX4's position-loss failsafe: hold the target ``hold_s`` (≤ ½·b·hold² of drift: 1 cm at 1 s),
then descend from the vehicle's estimate at ``land_rate_m_s`` (the firmware flies it on its
dead-reckoned estimate, whose velocity error grows only as b·t), latched (a returning feed
does not resume the mission: the operator re-arms), detect touchdown, disarm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from aerial_manipulator.checks import finite_scalar, positive_scalar


@dataclass(frozen=True)
class FailsafeParams:
    """Ground-station mocap-loss policy: hold s; landing descent m/s; touchdown = the
    estimated descent stalled (v_z above −½ the landing rate, after it was below) for
    ``touchdown_confirm_s`` s; the landing target's floor, m (z, world).

    When touchdown is not seen (a drifting estimate can keep v_z below the threshold), the
    floor is the fallback: once the target has sat on it ``touchdown_confirm_s`` s, the
    vehicle is disarmed as soon as its estimate has been below ``floor_disarm_below_m`` (m,
    world z) for ``touchdown_confirm_s`` s — a descent that lags the ramp is still in the air,
    and a timer alone disarmed it there — and in any case ``floor_backstop_s`` s later, so
    that an estimate stuck high cannot leave the motors running on the floor for good."""

    hold_s: float = 1.0
    land_rate_m_s: float = 0.3
    touchdown_confirm_s: float = 0.5
    floor_m: float = -0.5
    floor_disarm_below_m: float = 0.25
    floor_backstop_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ('hold_s', 'land_rate_m_s', 'touchdown_confirm_s', 'floor_backstop_s'):
            positive_scalar(name, getattr(self, name))
        finite_scalar('floor_m', self.floor_m)
        finite_scalar('floor_disarm_below_m', self.floor_disarm_below_m)


class MocapFailsafe:
    """What the ground station sends while the Vicon feed is lost (see the module doc).

    States: ``'nominal'`` (the operator's target), ``'holding'`` (feed lost less than
    ``hold_s``: target kept, the vehicle dead-reckons), ``'landing'`` (latched: target
    descending from the vehicle's estimate), ``'landed'`` (disarm). Times s, positions m world.
    """

    def __init__(self, params: FailsafeParams = FailsafeParams()) -> None:
        self.p = params
        self.state = 'nominal'
        self._last_pose = -math.inf
        self._land_from = None
        self._still_since = None
        self._low_since = None
        self._descended = False
        self.landing_started_s = None
        self.landed_s = None

    def on_pose(self, t_s: float) -> None:
        """A Vicon pose reached the ground station at ``t_s``."""
        self._last_pose = t_s

    def target(self, t_s: float, operator_target, est_position, est_velocity):
        """(x, y, z) to send now, or None to send nothing and disarm (landed).

        ``est_position`` / ``est_velocity`` may be None (no estimate from the vehicle): the
        landing then starts from the operator's target, touchdown cannot be seen, and the
        floor timer alone disarms."""
        lost = t_s - self._last_pose
        if self.state in ('nominal', 'holding'):
            if lost <= self.p.hold_s:
                self.state = 'nominal' if lost <= 0.05 else 'holding'
                return tuple(operator_target)
            self.state, self.landing_started_s = 'landing', t_s
            start = operator_target if est_position is None else est_position
            self._land_from = (t_s, tuple(start))
        if self.state == 'landing':
            return self._landing_target(t_s, est_position, est_velocity)
        return None

    def _landing_target(self, t_s: float, est_position, est_velocity):
        p = self.p
        t0, (x, y, z) = self._land_from
        stalled = est_velocity is not None and est_velocity[2] > -0.5 * p.land_rate_m_s
        self._descended |= est_velocity is not None and not stalled
        still = self._descended and stalled
        self._still_since = (t_s if self._still_since is None else self._still_since) \
            if still else None
        known = est_position is not None
        low = known and est_position[2] <= p.floor_disarm_below_m
        self._low_since = (t_s if self._low_since is None else self._low_since) \
            if low else None
        z_sp = max(z - p.land_rate_m_s * (t_s - t0), p.floor_m)
        on_floor = t_s - t0 - (z - p.floor_m) / p.land_rate_m_s   # s the target sat there
        floor_held = on_floor > p.touchdown_confirm_s and (
            not known                                      # nothing better to go by
            or (low and t_s - self._low_since >= p.touchdown_confirm_s)
            or on_floor > p.touchdown_confirm_s + p.floor_backstop_s)
        if floor_held or (still and t_s - self._still_since >= p.touchdown_confirm_s):
            self.state, self.landed_s = 'landed', t_s
            return None
        return (x, y, z_sp)


class StopSetpoints:
    """The bridge's former policy (before it ran :class:`MocapFailsafe`): setpoints stop once
    the pose feed is older than ``timeout_s``; the vehicle's supervisor does the rest —
    levels, then cuts the motors 2 s later, in mid-air. Kept as the comparison."""

    def __init__(self, timeout_s: float = 0.3) -> None:
        self.timeout_s = positive_scalar('timeout_s', timeout_s)
        self.state = 'nominal'
        self._last_pose = -math.inf

    def on_pose(self, t_s: float) -> None:
        self._last_pose = t_s

    def target(self, t_s: float, operator_target, est_position, est_velocity):
        """The operator's target while the feed is fresh, else None (latched)."""
        if self.state == 'nominal' and t_s - self._last_pose > self.timeout_s:
            self.state = 'stopped'
        return tuple(operator_target) if self.state == 'nominal' else None



"""Servo motor model of thesis 2.2.1 and a discrete-time estimator built on it.

The servo's internal position loop and motor are modelled as

.. math:: \\ddot α = \\mathrm{sat}\\big(-k_{vis} \\dot α + \\mathrm{sat}(k_p (α_d - α), T_c),
          T_a\\big), \\qquad \\mathrm{sat}(b, T) = \\min(\\max(b, -T), T)

with α the servo angle (rad, **body-relative**: both servos sit on the airframe), α_d the
command (rad), k_vis the viscous friction constant (1/s), k_p the proportional gain (1/s²),
T_c the control saturation and T_a the torque saturation (both rad/s²). Away from saturation
this is the linear second-order servo ω_n = √k_p, ζ = k_vis / (2√k_p); with the P term
saturated the rate settles at the servo's top speed T_c / k_vis; T_a binds when the servo
brakes from speed (−k_vis α̇ and the control term add up).

:func:`servo_acceleration` is the exact right-hand side (the simulator integrates it with its
own solver). :class:`ServoEstimator` integrates it for the feedforward (thesis 3.3): the
command is held over the caller's ``dt`` (zero-order hold) and the ODE is integrated with
classical RK4 in equal sub-steps of at most ``max_substep_s`` (0.5 ms), so the estimate does
not depend on the caller's sample rate beyond the integrator's accuracy (≈1e-9 rad for the
configured servo). Joint limits act as the servo's physical stops: the command is clamped to
them, and an angle reaching a stop stays there with the rate into the stop removed
(inelastic). The relative limit between the links is the command generator's business, not
the servos'.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError

MAX_SUBSTEP_S = 5e-4
MAX_DT_S = 1.0


@dataclass(frozen=True)
class ServoParams:
    """Servo law constants: k_vis (1/s), k_p (1/s²), T_c and T_a (rad/s²)."""

    k_vis_1_s: float
    k_p_1_s2: float
    control_saturation_rad_s2: float
    torque_saturation_rad_s2: float

    @classmethod
    def from_config(cls, servo_cfg) -> 'ServoParams':
        """From the ``servo`` section (:class:`~aerial_manipulator.vehicle_config.Servo`)."""
        if isinstance(servo_cfg, cls):
            return servo_cfg
        return cls(servo_cfg.k_vis_1_s, servo_cfg.k_p_1_s2,
                   servo_cfg.control_saturation_rad_s2, servo_cfg.torque_saturation_rad_s2)


def _accel(a: float, v: float, c: float, kv: float, kp: float, tc: float, ta: float) -> float:
    """Servo law, scalar, no checks (inner loop)."""
    u = kp * (c - a)
    if u > tc:
        u = tc
    elif u < -tc:
        u = -tc
    x = u - kv * v
    if x > ta:
        return ta
    if x < -ta:
        return -ta
    return x


def servo_acceleration(angle: float, rate: float, command: float, params: ServoParams) -> float:
    """α̈ (rad/s²) of the servo law of 2.2.1 at angle (rad), rate (rad/s), command (rad)."""
    return _accel(angle, rate, command, params.k_vis_1_s, params.k_p_1_s2,
                  params.control_saturation_rad_s2, params.torque_saturation_rad_s2)


class ServoState(NamedTuple):
    """Estimated servo states, one entry per joint, body-relative: rad, rad/s, rad/s²."""

    angle: tuple[float, ...]
    rate: tuple[float, ...]
    accel: tuple[float, ...]


def _limits(limits, n: int) -> tuple[tuple[float, float], ...]:
    if len(limits) != n:
        raise InputError(f'limits must hold {n} (lower, upper) pairs, got {len(limits)}')
    out = []
    for i, pair in enumerate(limits):
        lo = finite_scalar(f'limits[{i}][0]', pair[0])
        hi = finite_scalar(f'limits[{i}][1]', pair[1])
        if not lo < hi:
            raise InputError(f'limits[{i}] must be ordered (lower < upper), got {lo}, {hi}')
        out.append((lo, hi))
    return tuple(out)


def _vector(name: str, value, n: int) -> list[float]:
    """Finite floats of length n; fast for tuples, lists and numpy arrays."""
    try:
        if len(value) != n:
            raise InputError(f'{name} must have {n} entries, got {len(value)}')
        out = [float(x) for x in value]
    except TypeError as exc:
        raise InputError(f'{name} must be a sequence of {n} numbers, got {value!r}') from exc
    except ValueError as exc:
        raise InputError(f'{name} must be numeric, got {value!r}') from exc
    for x in out:
        if not math.isfinite(x):
            raise InputError(f'{name} must be finite, got {out}')
    return out


class ServoEstimator:
    """Discrete-time estimate of n servo states from their commands (thesis 2.2.1, 3.3).

    Parameters
    ----------
    servo_cfg : ServoParams or vehicle_config.Servo
        The servo law's constants.
    limits : sequence of n (lower, upper) pairs
        Body-relative joint limits (physical stops), rad.
    n : int
        Number of servos (2 for the arm).
    max_substep_s : float, keyword-only
        Longest internal RK4 step, s.
    """

    def __init__(self, servo_cfg, limits: Sequence[Sequence[float]], n: int = 2, *,
                 max_substep_s: float = MAX_SUBSTEP_S) -> None:
        self.params = ServoParams.from_config(servo_cfg)
        p = self.params
        self._k = (p.k_vis_1_s, p.k_p_1_s2, p.control_saturation_rad_s2,
                   p.torque_saturation_rad_s2)
        for name, v in zip(('k_vis', 'k_p', 'T_c', 'T_a'), self._k):
            if not (math.isfinite(v) and v > 0.0):
                raise InputError(f'servo {name} must be finite and > 0, got {v!r}')
        self.n = n
        self.limits = _limits(limits, n)
        self.max_substep_s = finite_scalar('max_substep_s', max_substep_s)
        if self.max_substep_s <= 0.0:
            raise InputError(f'max_substep_s must be > 0, got {self.max_substep_s}')
        self.reset()

    @classmethod
    def from_config(cls, cfg, **kwargs) -> 'ServoEstimator':
        """Both arm servos of a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        m = cfg.manipulator
        return cls(cfg.servo, (m.joint1_limits_rad, m.joint2_limits_rad), 2, **kwargs)

    def reset(self, angles=None, rates=None) -> None:
        """Start from body-relative angles (rad, default 0 or the nearest limit) and rates
        (rad/s, default 0); the commands are taken equal to the angles."""
        if angles is None:
            angles = [min(max(0.0, lo), hi) for lo, hi in self.limits]
        a = _vector('angles', angles, self.n)
        v = _vector('rates', [0.0] * self.n if rates is None else rates, self.n)
        for i, (lo, hi) in enumerate(self.limits):
            if not lo <= a[i] <= hi:
                raise InputError(f'angles[{i}] = {a[i]} outside the joint limits [{lo}, {hi}]')
        self._angle, self._rate = a, v
        self._command = list(a)
        self._state = ServoState(tuple(a), tuple(v), tuple(self._accel_now()))

    @property
    def state(self) -> ServoState:
        """The latest estimate."""
        return self._state

    def update(self, command, dt: float) -> ServoState:
        """Advance by ``dt`` s holding ``command`` (n,), rad body-relative; return the state.

        Commands beyond the joint limits are clamped to them (the servo cannot follow).
        ``dt`` must be in (0, 1] s.
        """
        cmd = _vector('command', command, self.n)
        dt = float(dt)
        if not 0.0 < dt <= MAX_DT_S:   # also rejects NaN
            raise InputError(f'dt must be in (0, {MAX_DT_S}] s, got {dt!r}')
        for i, (lo, hi) in enumerate(self.limits):
            cmd[i] = lo if cmd[i] < lo else (hi if cmd[i] > hi else cmd[i])
        self._command = cmd
        steps = max(1, math.ceil(dt / self.max_substep_s - 1e-9))
        h = dt / steps
        for i in range(self.n):
            self._angle[i], self._rate[i] = self._integrate(
                self._angle[i], self._rate[i], cmd[i], h, steps, self.limits[i])
        self._state = ServoState(tuple(self._angle), tuple(self._rate),
                                 tuple(self._accel_now()))
        return self._state

    def _integrate(self, a, v, c, h, steps, limits):
        """RK4 sub-steps of one servo, with its physical stops."""
        kv, kp, tc, ta = self._k
        lo, hi = limits
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(steps):
            k1 = _accel(a, v, c, kv, kp, tc, ta)
            v2 = v + h2 * k1
            k2 = _accel(a + h2 * v, v2, c, kv, kp, tc, ta)
            v3 = v + h2 * k2
            k3 = _accel(a + h2 * v2, v3, c, kv, kp, tc, ta)
            v4 = v + h * k3
            k4 = _accel(a + h * v3, v4, c, kv, kp, tc, ta)
            a += h6 * (v + 2.0 * (v2 + v3) + v4)
            v += h6 * (k1 + 2.0 * (k2 + k3) + k4)
            if a < lo:
                a, v = lo, max(v, 0.0)
            elif a > hi:
                a, v = hi, min(v, 0.0)
        return a, v

    def _accel_now(self) -> list[float]:
        """α̈ at the current state and command; zero into a stop the servo rests on."""
        kv, kp, tc, ta = self._k
        out = []
        for i, (lo, hi) in enumerate(self.limits):
            a, v = self._angle[i], self._rate[i]
            acc = _accel(a, v, self._command[i], kv, kp, tc, ta)
            if (a <= lo and v <= 0.0 and acc < 0.0) or (a >= hi and v >= 0.0 and acc > 0.0):
                acc = 0.0
            out.append(acc)
        return out

"""Torque feedforward of thesis 3.3: cancel the arm's reaction torque on the airframe.

Chain per update (signs as in :mod:`aerial_manipulator.model.manipulator`, the one module
that states them):

1. the servo estimator (2.2.1, :class:`~aerial_manipulator.model.servo.ServoEstimator`)
   turns the body-relative servo commands into body-relative angles, rates and accelerations;
2. inertial ("globally defined") link states add the vehicle pitch:
   ``α = α_b + θ``, ``α̇ = α̇_b + θ̇``, ``α̈ = α̈_b + θ̈`` (same for β);
3. the joint torques of eq. 2.1 / 3.3, ``τ = M(q) q̈ + C(q, q̇) q̇ + G(q)``
   (:meth:`~aerial_manipulator.model.manipulator.ArmModel.joint_torques`);
4. the arm's reaction on the airframe is ``τ_m = −(τ̂1 + τ̂2)`` about +y_B, and the
   feedforward pitch moment cancels it: ``u_ff = −τ_m = τ̂1 + τ̂2`` (body frame, N·m).
   The thesis' ``u_ff = −(τ̂1 + τ̂2)`` is the same command with its τ's read as torques on
   the airframe (see the manipulator module).

The printed eq. 3.3 multiplies M by ``[α̂, β̂]ᵀ`` and C by ``[α̂, β̂]ᵀ`` and puts ``β̂``, ``α̂``
inside C; from eq. 2.1, which it repeats with hats, these are ``[α̂̈, β̂̈]ᵀ``,
``[α̂̇, β̂̇]ᵀ`` and ``β̂̇``, ``α̂̇``: a typesetting slip, implemented here as eq. 2.1.

Modes: ``full`` (eq. 3.3), ``static`` (gravity term G only: the flight tests' "static
compensation"), ``off`` (u_ff = 0; the estimator still runs so that switching is bumpless).
The payload is the *modelled* one (known to the controller), lumped into link 2.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.servo import ServoEstimator

MODES = ('off', 'static', 'full')


class FeedforwardOutput(NamedTuple):
    """One feedforward update.

    Attributes
    ----------
    torque_nm : float
        u_ff, the feedforward pitch moment on the airframe, about +y_B, N·m (per the mode).
    joint_torques : (float, float)
        τ̂1, τ̂2 of the full model (eq. 2.1), servo torques on the links about +y, N·m, in
        every mode (the estimate published as joint effort).
    body_angles, body_rates, body_accels : (float, float)
        Servo estimate, body-relative: rad, rad/s, rad/s².
    inertial_angles, inertial_rates, inertial_accels : (float, float)
        Globally defined link states (body-relative + pitch): rad, rad/s, rad/s².
    """

    torque_nm: float
    joint_torques: tuple[float, float]
    body_angles: tuple[float, float]
    body_rates: tuple[float, float]
    body_accels: tuple[float, float]
    inertial_angles: tuple[float, float]
    inertial_rates: tuple[float, float]
    inertial_accels: tuple[float, float]

    @property
    def angles(self) -> tuple[float, float]:
        """Inertial angles (α, β), rad, as the arm model uses them."""
        return self.inertial_angles

    @property
    def rates(self) -> tuple[float, float]:
        """Inertial rates (α̇, β̇), rad/s."""
        return self.inertial_rates

    @property
    def accels(self) -> tuple[float, float]:
        """Inertial accelerations (α̈, β̈), rad/s²."""
        return self.inertial_accels


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise InputError(f'mode must be one of {list(MODES)}, got {mode!r}')
    return mode


class TorqueFeedforward:
    """Feedforward pitch moment from the arm commands and the vehicle's pitch motion.

    Parameters
    ----------
    cfg : VehicleConfig
        Vehicle build (arm geometry, servo law, joint limits, modelled payload).
    mode : {'full', 'static', 'off'}, keyword-only
    payload_kg : float, keyword-only
        Modelled tip payload, kg; default ``cfg.manipulator.modelled_payload_kg``.
    """

    def __init__(self, cfg, *, mode: str = 'full', payload_kg: float | None = None) -> None:
        self.mode = _check_mode(mode)
        if payload_kg is None:
            payload_kg = cfg.manipulator.modelled_payload_kg
        self.arm = ArmModel(ArmParams.from_config(cfg), 0.0)
        self.set_payload(payload_kg)
        self.servos = ServoEstimator.from_config(cfg)
        self._last: FeedforwardOutput | None = None

    def reset(self, angles=None, rates=None) -> None:
        """Restart the servo estimate (body-relative angles rad, rates rad/s; default rest)."""
        self.servos.reset(angles, rates)
        self._last = None

    def set_payload(self, payload_kg: float) -> None:
        """Change the modelled tip payload, kg (≥ 0)."""
        kg = finite_scalar('payload_kg', payload_kg)
        if kg < 0.0:
            raise InputError(f'payload_kg must be >= 0, got {kg!r}')
        self.arm.set_payload(kg)

    @property
    def payload_kg(self) -> float:
        """The modelled payload, kg."""
        return self.arm.payload_kg

    def set_mode(self, mode: str) -> None:
        """Switch between 'full', 'static' and 'off' (takes effect at the next update)."""
        self.mode = _check_mode(mode)

    @property
    def last(self) -> FeedforwardOutput | None:
        """The most recent output, or None after a reset."""
        return self._last

    def update(self, arm_command, pitch: float, pitch_rate: float, pitch_accel: float,
               dt: float) -> FeedforwardOutput:
        """Advance the servo estimate by ``dt`` s and return u_ff and the states behind it.

        Parameters
        ----------
        arm_command : (2,)
            Servo commands, body-relative, rad.
        pitch, pitch_rate, pitch_accel : float
            Vehicle θ (rad, > 0 nose down), θ̇ (rad/s), θ̈ (rad/s²), e.g. from the
            angular-acceleration filter.
        dt : float
            Time since the previous update, s, in (0, 1].
        """
        th = finite_scalar('pitch', pitch)
        th_d = finite_scalar('pitch_rate', pitch_rate)
        th_dd = finite_scalar('pitch_accel', pitch_accel)
        s = self.servos.update(arm_command, dt)
        a, b = s.angle[0] + th, s.angle[1] + th
        ad, bd = s.rate[0] + th_d, s.rate[1] + th_d
        add, bdd = s.accel[0] + th_dd, s.accel[1] + th_dd
        t1, t2 = self.arm.joint_torques(a, b, ad, bd, add, bdd)
        if self.mode == 'full':
            u_ff = t1 + t2
        elif self.mode == 'static':
            g1, g2 = self.arm.joint_torques(a, b, ad, bd, add, bdd, gravity_only=True)
            u_ff = g1 + g2
        else:
            u_ff = 0.0
        if not (math.isfinite(t1) and math.isfinite(t2) and math.isfinite(u_ff)):
            raise InputError(f'feedforward torque overflowed for pitch={th}, '
                             f'pitch_rate={th_d}, pitch_accel={th_dd}')
        out = FeedforwardOutput(u_ff, (t1, t2), s.angle, s.rate, s.accel,
                                (a, b), (ad, bd), (add, bdd))
        self._last = out
        return out

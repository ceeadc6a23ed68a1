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

Gravity reference (beyond the thesis; ``gravity_reference``)
-----------------------------------------------------------
``'world'`` (default, the thesis and DESIGN.md): G of eq. 2.1 at the inertial angles
α = α_b + θ — the arm on a *fixed* pivot in a gravity field. On a free-flying vehicle the
pivot A accelerates, and in A's frame the links feel the *apparent* gravity −f_A, where
f_A = a_A − g is the specific force at A: exactly what an accelerometer at A measures. In a
steady tilted hover the thrust holds the vehicle, f_A ≈ (T/m) z_B, so the apparent down is
−z_B whatever θ: a hanging arm exerts *no* static torque on the airframe, while the world
form gives (m_1 l_1 + m_2c l_a + m_2c l_2c) g sin θ ≈ G θ, a spurious pitch stiffness of
+G = 0.025 N·m/rad (arm without payload) that cancels most of the baseline's attitude
stiffness k_P1 k_P2.

``'specific_force'``: with the accelerometer's body-frame specific force f_B = (f_x, f_y,
f_z), m/s², the apparent down points along −(f_x, f_z)/|f_xz| in the arm's plane, which in the
arm's angle convention (a link at angle a points along (−sin a, −cos a)) is the angle
φ = atan2(f_x, f_z); the gravity term becomes

.. math:: G = |f_{xz}| \\begin{bmatrix} (m_1 l_1 + m_{2c} l_a) \\sin(α_b - φ) \\\\
          m_{2c} l_{2c} \\sin(β_b - φ) \\end{bmatrix}

with the body-relative servo angles α_b, β_b. For a vehicle at rest pitched by θ,
f_B = Rᵀ(0, 0, g) = (−g sin θ, 0, g cos θ), so φ = −θ, |f_xz| = g and this is the thesis'
g sin(α_b + θ) exactly. The dynamic terms (M q̈, C q̇) keep the inertial rates and
accelerations (body + θ̇, θ̈); they depend on angles only through α − β, where θ cancels.
(The rotation of A about the CoM adds ω̇ × r and ω²r to f at A; the IMU sits at A here.)
Without a specific force (``None``), or with an implausible one (|f| outside
[0.3 g, 3 g]: free fall, a shock, a bad sample), the update falls back to the world form
and says so in ``FeedforwardOutput.gravity_reference`` and ``fallback_count``.

Modes: ``full`` (eq. 3.3), ``static`` (gravity term G only: the flight tests' "static
compensation"), ``off`` (u_ff = 0; the estimator still runs so that switching is bumpless).
The payload is the *modelled* one (known to the controller), lumped into link 2.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from aerial_manipulator.checks import finite_array, finite_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.servo import ServoEstimator

MODES = ('off', 'static', 'full')
GRAVITY_REFERENCES = ('world', 'specific_force')
#: Plausible |specific force| as fractions of g; outside, the world form is used.
SPECIFIC_FORCE_RANGE_G = (0.3, 3.0)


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
    gravity_reference : str
        The gravity form this update used: ``'world'`` or ``'specific_force'`` (module doc).
    """

    torque_nm: float
    joint_torques: tuple[float, float]
    body_angles: tuple[float, float]
    body_rates: tuple[float, float]
    body_accels: tuple[float, float]
    inertial_angles: tuple[float, float]
    inertial_rates: tuple[float, float]
    inertial_accels: tuple[float, float]
    gravity_reference: str = 'world'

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


def _check_reference(ref: str) -> str:
    if ref not in GRAVITY_REFERENCES:
        raise InputError(f'gravity_reference must be one of {list(GRAVITY_REFERENCES)}, '
                         f'got {ref!r}')
    return ref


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
    gravity_reference : {'world', 'specific_force'}, keyword-only
        Form of the gravity term (module doc); default the thesis' ``'world'``.
    """

    def __init__(self, cfg, *, mode: str = 'full', payload_kg: float | None = None,
                 gravity_reference: str = 'world') -> None:
        self.mode = _check_mode(mode)
        self.gravity_reference = _check_reference(gravity_reference)
        self.fallback_count = 0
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

    def set_gravity_reference(self, gravity_reference: str) -> None:
        """Switch between 'world' and 'specific_force' (takes effect at the next update)."""
        self.gravity_reference = _check_reference(gravity_reference)

    def set_mode(self, mode: str) -> None:
        """Switch between 'full', 'static' and 'off' (takes effect at the next update)."""
        self.mode = _check_mode(mode)

    @property
    def last(self) -> FeedforwardOutput | None:
        """The most recent output, or None after a reset."""
        return self._last

    def update(self, arm_command, pitch: float, pitch_rate: float, pitch_accel: float,
               dt: float, *, specific_force=None) -> FeedforwardOutput:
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
        specific_force : (3,) array_like, optional, keyword-only
            Accelerometer reading f_B, m/s², body frame (the specific force, +g up at rest).
            Used by ``gravity_reference='specific_force'`` (module doc); ignored by 'world'.
        """
        th = finite_scalar('pitch', pitch)
        th_d = finite_scalar('pitch_rate', pitch_rate)
        th_dd = finite_scalar('pitch_accel', pitch_accel)
        f = None if specific_force is None else finite_array('specific_force',
                                                              specific_force, (3,))
        s = self.servos.update(arm_command, dt)
        a, b = s.angle[0] + th, s.angle[1] + th
        ad, bd = s.rate[0] + th_d, s.rate[1] + th_d
        add, bdd = s.accel[0] + th_dd, s.accel[1] + th_dd
        t1, t2 = self.arm.joint_torques(a, b, ad, bd, add, bdd)
        g1, g2 = self.arm.joint_torques(a, b, ad, bd, add, bdd, gravity_only=True)
        ref = 'world'
        if self.gravity_reference == 'specific_force':
            sf = self._specific_force_gravity(s.angle, f)
            if sf is None:
                self.fallback_count += 1
            else:
                ref = 'specific_force'
                t1, t2 = t1 - g1 + sf[0], t2 - g2 + sf[1]
                g1, g2 = sf
        if self.mode == 'full':
            u_ff = t1 + t2
        elif self.mode == 'static':
            u_ff = g1 + g2
        else:
            u_ff = 0.0
        if not (math.isfinite(t1) and math.isfinite(t2) and math.isfinite(u_ff)):
            raise InputError(f'feedforward torque overflowed for pitch={th}, '
                             f'pitch_rate={th_d}, pitch_accel={th_dd}')
        out = FeedforwardOutput(u_ff, (t1, t2), s.angle, s.rate, s.accel,
                                (a, b), (ad, bd), (add, bdd), ref)
        self._last = out
        return out

    def _specific_force_gravity(self, body_angles, f) -> tuple[float, float] | None:
        """G of the module doc from f_B (m/s²), or None when f is missing or implausible."""
        if f is None:
            return None
        g = self.arm.params.gravity_m_s2
        lo, hi = SPECIFIC_FORCE_RANGE_G
        if not lo * g <= float(math.sqrt(f @ f)) <= hi * g:
            return None
        mag = math.hypot(f[0], f[2])
        phi = math.atan2(f[0], f[2])
        k1, k2 = self.arm.gravity_coefficients()
        return (k1 * mag * math.sin(body_angles[0] - phi),
                k2 * mag * math.sin(body_angles[1] - phi))

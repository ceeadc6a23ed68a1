"""The off-the-shelf baseline: PI rate CAS inside a PID attitude CAS (thesis 3.2.1, eq. 3.1).

Per axis (roll φ/p, pitch θ/q, yaw ψ/r; written below for pitch), continuous form of eq. 3.1:

.. math::
    q_c = k_{P2} (\\theta_c - \\theta) + k_{I2} x_{I2} + k_D q, \\qquad
    \\dot x_{I2} = \\theta_c - \\theta

    u_b = k_{P1} (q_c - q) + k_{I1} x_{I1}, \\qquad \\dot x_{I1} = q_c - q

``k_D`` multiplies the measured rate q exactly as printed (a negative k_D adds rate damping;
the usual tune has k_D = 0). x_I1 (rad) and x_I2 (rad·s) are the integrator states that the L1
augmentation (3.4) reads; :class:`PIBaseline` exposes them per axis.

Discretisation (both loops at the same period ``dt``, 500 Hz on the Crazyflie)
--------------------------------------------------------------------------------
Sample k holds attitude, rates and reference; the moment is applied zero-order-held until
the next sample. Each integrator is *backward Euler* on the current error, as the
Crazyflie's ``pid.c`` does (integrate first, then use):

.. math::
    x_{I2}[k] = \\mathrm{clip}(x_{I2}[k-1] + e_2[k]\\,dt, \\pm L_2), \\quad
    e_2 = \\mathrm{wrap}(\\theta_c - \\theta)

    q_c[k] = k_{P2} e_2[k] + k_{I2} x_{I2}[k] + k_D q[k]

    x_{I1}[k] = \\mathrm{clip}(x_{I1}[k-1] + e_1[k]\\,dt, \\pm L_1), \\quad e_1 = q_c[k] - q[k]

    u_b[k] = k_{P1} e_1[k] + k_{I1} x_{I1}[k]

As dt → 0 this is eq. 3.1, so the continuous closed loop (A_m, B_r of :mod:`.l1`) is its
linearisation. The angle error is wrapped to [−π, π) so that a yaw command across ±π turns the
short way (it changes nothing for roll and pitch inside ±π/2).

Anti-windup: **clamping** of each integrator state to ``±baseline_pi.rate_integral_limit``
(x_I1, rad) and ``±baseline_pi.attitude_integral_limit`` (x_I2, rad·s), the Crazyflie's
``iLimit``. The integrator keeps running against the clamp (no conditional integration), so the
largest steady moment the integrators can hold is ``k_I1 L_1 + k_P1 k_I2 L_2`` per axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import finite_array, positive_scalar
from aerial_manipulator.errors import InputError

AXES = ('roll', 'pitch', 'yaw')


def wrap_angle(a):
    """Angle(s) wrapped to [−π, π), rad."""
    return (np.asarray(a, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PIGains:
    """Eq. 3.1 gains per axis (roll, pitch, yaw), each a (3,) array.

    k_p1 N·m·s/rad, k_i1 N·m/rad, k_p2 1/s, k_i2 1/s², k_d dimensionless;
    rate_integral_limit rad (on x_I1), attitude_integral_limit rad·s (on x_I2).
    """

    k_p1: np.ndarray
    k_i1: np.ndarray
    k_p2: np.ndarray
    k_i2: np.ndarray
    k_d: np.ndarray
    rate_integral_limit: np.ndarray
    attitude_integral_limit: np.ndarray

    @classmethod
    def from_config(cls, cfg) -> 'PIGains':
        """From ``cfg.baseline_pi`` (a
        :class:`~aerial_manipulator.vehicle_config.VehicleConfig`)."""
        b = cfg.baseline_pi
        names = ('k_p1', 'k_i1', 'k_p2', 'k_i2', 'k_d', 'rate_integral_limit',
                 'attitude_integral_limit')
        return cls(**{n: np.array(getattr(b, n), dtype=float) for n in names})

    def axis(self, index: int) -> dict[str, float]:
        """The scalar gains of one axis (0 roll, 1 pitch, 2 yaw) as a dict of floats."""
        return {n: float(getattr(self, n)[index]) for n in ('k_p1', 'k_i1', 'k_p2', 'k_i2', 'k_d')}


class PIBaseline:
    """Discrete PI rate CAS + PID attitude CAS of eq. 3.1 on roll, pitch and yaw.

    Parameters
    ----------
    gains : PIGains
        Per-axis gains and anti-windup clamps.

    Notes
    -----
    Inputs are Euler angles (rad, ZYX, R = Rz(ψ) Ry(θ) Rx(φ)) and body rates (p, q, r), rad/s,
    body frame. The output is the body moment (u_φ, u_θ, u_ψ), N·m, about +x_B, +y_B, +z_B
    (θ > 0 is nose down, so a positive u_θ pitches the nose down). The module docstring gives
    the discretisation and anti-windup.
    """

    def __init__(self, gains: PIGains) -> None:
        self.gains = gains
        self._axes = tuple(zip(*(getattr(gains, n).tolist() for n in (
            'k_p1', 'k_i1', 'k_p2', 'k_i2', 'k_d', 'rate_integral_limit',
            'attitude_integral_limit'))))
        self.reset()

    @classmethod
    def from_config(cls, cfg) -> 'PIBaseline':
        """Build from a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        return cls(PIGains.from_config(cfg))

    def reset(self, *, rate_integral=None, attitude_integral=None) -> None:
        """Zero the integrators, or set them (x_I1 rad, x_I2 rad·s, (3,) each; clamped)."""
        g = self.gains
        x1 = np.zeros(3) if rate_integral is None else finite_array('rate_integral',
                                                                     rate_integral, (3,))
        x2 = np.zeros(3) if attitude_integral is None else finite_array('attitude_integral',
                                                                         attitude_integral, (3,))
        self._x_i1 = np.clip(x1, -g.rate_integral_limit, g.rate_integral_limit).tolist()
        self._x_i2 = np.clip(x2, -g.attitude_integral_limit, g.attitude_integral_limit).tolist()
        self._q_c = [0.0, 0.0, 0.0]

    @property
    def rate_integral(self) -> np.ndarray:
        """x_I1 per axis, ∫(q_c − q) dt, rad (roll, pitch, yaw); a copy."""
        return np.array(self._x_i1)

    @property
    def attitude_integral(self) -> np.ndarray:
        """x_I2 per axis, ∫(θ_c − θ) dt, rad·s (roll, pitch, yaw); a copy."""
        return np.array(self._x_i2)

    @property
    def rate_command(self) -> np.ndarray:
        """q_c of the last update per axis, rad/s, body frame; a copy."""
        return np.array(self._q_c)

    def update(self, attitude_ref, attitude, rates, dt: float) -> np.ndarray:
        """One 500 Hz step of eq. 3.1.

        Parameters
        ----------
        attitude_ref : (3,) array_like
            Commanded (φ_c, θ_c, ψ_c), rad.
        attitude : (3,) array_like
            Measured (φ, θ, ψ), rad, ZYX Euler angles.
        rates : (3,) array_like
            Measured body rates (p, q, r), rad/s, body frame.
        dt : float
            Time since the previous update, s (> 0).

        Returns
        -------
        numpy.ndarray
            Body moment (u_φ, u_θ, u_ψ), N·m, body frame.
        """
        ref = finite_array('attitude_ref', attitude_ref, (3,))
        att = finite_array('attitude', attitude, (3,))
        w = finite_array('rates', rates, (3,))
        dt = positive_scalar('dt', dt)
        if dt > 1.0:
            raise InputError(f'dt must be <= 1 s for a 500 Hz loop, got {dt!r}')
        return np.array(self.update_unchecked(ref.tolist(), att.tolist(), w.tolist(), dt))

    def update_unchecked(self, attitude_ref, attitude, rates, dt: float) -> tuple:
        """:meth:`update` on plain float 3-sequences, no checks (the firmware's 500 Hz path)."""
        x1, x2, qc, out = self._x_i1, self._x_i2, self._q_c, [0.0, 0.0, 0.0]
        two_pi, pi = 2.0 * math.pi, math.pi
        for i, (kp1, ki1, kp2, ki2, kd, l1, l2) in enumerate(self._axes):
            e2 = (attitude_ref[i] - attitude[i] + pi) % two_pi - pi
            v = x2[i] + e2 * dt
            x2[i] = -l2 if v < -l2 else (l2 if v > l2 else v)
            w = rates[i]
            q = kp2 * e2 + ki2 * x2[i] + kd * w
            qc[i] = q
            e1 = q - w
            v = x1[i] + e1 * dt
            x1[i] = -l1 if v < -l1 else (l1 if v > l1 else v)
            out[i] = kp1 * e1 + ki1 * x1[i]
        return tuple(out)

"""Position loop above the PI baseline (100 Hz): position → attitude references and thrust.

World frame (z up), SI units. Per axis a PID on the position error e = p_ref − p with the
velocity fed back directly (setpoint velocity 0, so no derivative kick on a step):

.. math:: a_d = K_P e - K_D v + K_I \\int e\\,dt + g e_z

Anti-windup, twice: the integrand is the error clipped to ±``integration_band_m`` (0.1 m by
default), so a large step does not wind the integral up while the vehicle travels, and the
integral itself is clamped to ±``position_pi.integral_limit_m_s`` (backward Euler like the
attitude loops). Its authority k_I·limit is what holds an unknown payload's weight in z.

The thrust must point along a_d, tilted at most ``tilt_limit_rad`` from the vertical: the
horizontal part of a_d is scaled down if needed, and a_d,z is kept ≥ g/10 so the vehicle never
commands itself upside down.

Attitude references: with R = Rz(ψ) Ry(θ) Rx(φ) the thrust axis is
z_B = Rz(ψ) (cos φ sin θ, −sin φ, cos φ cos θ)ᵀ. Rotating a_d into the heading frame,
a' = Rz(ψ)ᵀ a_d, and solving z_B ∥ a' gives

.. math:: θ_c = \\operatorname{atan2}(a'_x, a'_z), \\qquad
          φ_c = \\operatorname{atan2}(-a'_y, \\sqrt{a'^2_x + a'^2_z}), \\qquad ψ_c = ψ_{ref}

so accelerating toward +x_heading needs θ_c > 0 (nose down, the convention of
:mod:`aerial_manipulator.model.manipulator`) and toward +y_heading needs φ_c < 0. ψ is the
*measured* yaw (the tilt must be resolved in the heading the vehicle has now). The collective
thrust is u_f = m a'_z / (cos φ_c cos θ_c) = m‖a_d‖ (after the tilt limit), clipped to
[0, max_thrust_n].
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import finite_array, finite_scalar, positive_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2


class PositionPI:
    """100 Hz world-frame position PID producing (thrust, attitude reference) for eq. 3.1.

    Parameters
    ----------
    mass_kg : float
        Vehicle mass the thrust is scaled by, kg.
    k_p, k_i, k_d : (3,) array_like
        Gains per world axis: 1/s², 1/s³, 1/s.
    tilt_limit_rad : float
        Largest commanded tilt from the vertical, rad.
    integral_limit_m_s : (3,) array_like
        Clamp on ∫e dt, m·s.
    max_thrust_n : float
        Upper clip of the collective thrust, N.
    integration_band_m : float
        The integrand is the position error clipped to ± this, m.
    """

    def __init__(self, *, mass_kg: float, k_p, k_i, k_d, tilt_limit_rad: float,
                 integral_limit_m_s, max_thrust_n: float, integration_band_m: float = 0.1,
                 gravity_m_s2: float = GRAVITY_M_S2) -> None:
        self.mass_kg = positive_scalar('mass_kg', mass_kg)
        self.k_p = finite_array('k_p', k_p, (3,))
        self.k_i = finite_array('k_i', k_i, (3,))
        self.k_d = finite_array('k_d', k_d, (3,))
        self.tilt_limit_rad = positive_scalar('tilt_limit_rad', tilt_limit_rad)
        self.integral_limit = finite_array('integral_limit_m_s', integral_limit_m_s, (3,))
        self.max_thrust_n = positive_scalar('max_thrust_n', max_thrust_n)
        self.integration_band_m = positive_scalar('integration_band_m', integration_band_m)
        self.gravity = positive_scalar('gravity_m_s2', gravity_m_s2)
        self._integral = np.zeros(3)
        self._kp, self._ki, self._kd = self.k_p.tolist(), self.k_i.tolist(), self.k_d.tolist()
        self._lim = self.integral_limit.tolist()
        self._tan_tilt = math.tan(self.tilt_limit_rad)

    @classmethod
    def from_config(cls, cfg, mass_kg: float | None = None) -> 'PositionPI':
        """From ``cfg.position_pi``; mass default ``cfg.total_mass_kg``, thrust limit the four
        rotors at full speed."""
        p = cfg.position_pi
        return cls(mass_kg=cfg.total_mass_kg if mass_kg is None else mass_kg,
                   k_p=p.k_p_1_s2, k_i=p.k_i_1_s3, k_d=p.k_d_1_s,
                   tilt_limit_rad=p.tilt_limit_rad, integral_limit_m_s=p.integral_limit_m_s,
                   max_thrust_n=4.0 * cfg.quadrotor.max_rotor_thrust_n)

    def reset(self) -> None:
        """Zero the position integrators."""
        self._integral = np.zeros(3)

    @property
    def integral(self) -> np.ndarray:
        """∫(p_ref − p) dt per world axis, m·s; a copy."""
        return self._integral.copy()

    def desired_acceleration(self, pos_ref, pos, vel, dt: float) -> np.ndarray:
        """Tilt-limited a_d (3,), world frame, m/s², gravity included; advances the integral."""
        e = finite_array('pos_ref', pos_ref, (3,)) - finite_array('pos', pos, (3,))
        v = finite_array('vel', vel, (3,))
        dt = positive_scalar('dt', dt)
        if dt > 1.0:
            raise InputError(f'dt must be <= 1 s for a 100 Hz loop, got {dt!r}')
        band = self.integration_band_m
        self._integral = np.clip(self._integral + np.clip(e, -band, band) * dt,
                                 -self.integral_limit,
                                 self.integral_limit)
        a = self.k_p * e - self.k_d * v + self.k_i * self._integral
        a[2] = max(a[2] + self.gravity, 0.1 * self.gravity)
        horizontal = math.hypot(a[0], a[1])
        limit = a[2] * math.tan(self.tilt_limit_rad)
        if horizontal > limit:
            a[:2] *= limit / horizontal
        return a

    def update(self, pos_ref, pos, vel, yaw_ref: float, yaw: float,
               dt: float) -> tuple[float, np.ndarray]:
        """One 100 Hz step.

        Parameters
        ----------
        pos_ref, pos : (3,) array_like
            Setpoint and measured position, world frame, m.
        vel : (3,) array_like
            Measured velocity, world frame, m/s.
        yaw_ref, yaw : float
            Commanded and measured yaw ψ, rad.
        dt : float
            Time since the previous update, s.

        Returns
        -------
        (float, numpy.ndarray)
            Collective thrust u_f, N, and the attitude reference (φ_c, θ_c, ψ_c), rad.
        """
        yaw_ref = finite_scalar('yaw_ref', yaw_ref)
        yaw = finite_scalar('yaw', yaw)
        a = self.desired_acceleration(pos_ref, pos, vel, dt)
        c, s = math.cos(yaw), math.sin(yaw)
        ax, ay = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        pitch = math.atan2(ax, a[2])
        roll = math.atan2(-ay, math.hypot(ax, a[2]))
        thrust = self.mass_kg * a[2] / (math.cos(roll) * math.cos(pitch))
        return min(max(thrust, 0.0), self.max_thrust_n), np.array([roll, pitch, yaw_ref])

    def update_unchecked(self, pos_ref, pos, vel, yaw_ref: float, yaw: float,
                         dt: float) -> tuple[float, tuple]:
        """:meth:`update` on plain floats, no checks; returns (thrust N, (φ_c, θ_c, ψ_c) rad)."""
        band, g = self.integration_band_m, self.gravity
        integ = self._integral.tolist()
        a = [0.0, 0.0, 0.0]
        for i in range(3):
            e = pos_ref[i] - pos[i]
            eb = -band if e < -band else (band if e > band else e)
            lim = self._lim[i]
            v = integ[i] + eb * dt
            integ[i] = -lim if v < -lim else (lim if v > lim else v)
            a[i] = self._kp[i] * e - self._kd[i] * vel[i] + self._ki[i] * integ[i]
        self._integral = np.array(integ)
        a[2] = max(a[2] + g, 0.1 * g)
        horizontal = math.hypot(a[0], a[1])
        limit = a[2] * self._tan_tilt
        if horizontal > limit:
            f = limit / horizontal
            a[0] *= f
            a[1] *= f
        c, s = math.cos(yaw), math.sin(yaw)
        ax, ay = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        pitch = math.atan2(ax, a[2])
        roll = math.atan2(-ay, math.hypot(ax, a[2]))
        thrust = self.mass_kg * a[2] / (math.cos(roll) * math.cos(pitch))
        return min(max(thrust, 0.0), self.max_thrust_n), (roll, pitch, yaw_ref)

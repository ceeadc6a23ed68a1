"""Quadrotor rigid body: translational (thesis 2.1.2) and rotational (2.1.3) equations of motion.

Frames: world ``world`` z up; body ``base_link`` x forward, y left, z up; R is body→world.

Translational (2.1.2), world frame, with the total thrust u_f along z_B = R e_3:

.. math:: \\ddot x = -g e_3 + \\frac{u_f}{m} R e_3

Rotational (2.1.3), body frame, Euler's equation with the **full** inertia tensor (the
thesis assumes it diagonal in 2.1.3 but keeps I_xz in 3.5.1; the aircraft convention of
:meth:`aerial_manipulator.vehicle_config.Inertia.matrix`, ``I_13 = I_31 = −I_xz``):

.. math:: \\dot Ω = \\mathcal I^{-1}\\big(u_c - Ω × \\mathcal I Ω\\big)

with u_c the total moment on the airframe (rotors + arm reaction), N·m, body frame. With a
diagonal inertia this reduces to the thesis' printed component form, e.g.
``q̇ = ((I_zz − I_xx) p r + u_c2) / I_yy``.

:meth:`RigidBody.step` is a small integrator for controller tests (the simulator proper is
MuJoCo): Heun (RK2) on Ω, the attitude advanced on SO(3) by the exponential map of the mean
body rate, ``R⁺ = R exp(hat((Ω + Ω⁺)/2) dt)``, and the trapezoidal rule on v and x with the
thrust direction at the old and new attitude. Second order in dt; R stays orthonormal to
rounding (no re-orthonormalisation needed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import finite_array, finite_scalar, positive_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2
from aerial_manipulator.model.rotation import hat, matrix_to_quat


def exp_so3(omega_dt) -> np.ndarray:
    """Rotation matrix exp(hat(φ)) of a rotation vector φ (rad), Rodrigues' formula."""
    x, y, z = omega_dt
    th2 = x * x + y * y + z * z
    if th2 < 1e-8:              # series, accurate to ~1e-17 here
        a = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
        b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    K = hat((x, y, z))
    return np.eye(3) + a * K + b * (K @ K)


@dataclass(frozen=True)
class RigidBodyState:
    """Rigid-body state.

    Attributes
    ----------
    position : ndarray (3,)
        CoM position, world frame, m.
    velocity : ndarray (3,)
        CoM velocity, world frame, m/s.
    rotation : ndarray (3, 3)
        Body→world rotation R.
    omega : ndarray (3,)
        Angular velocity (p, q, r), body frame, rad/s.
    """

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray

    @classmethod
    def at_rest(cls, position=(0.0, 0.0, 0.0)) -> 'RigidBodyState':
        """Level, motionless at ``position`` (m, world)."""
        return cls(finite_array('position', position, (3,)), np.zeros(3), np.eye(3),
                   np.zeros(3))

    @property
    def quaternion(self) -> np.ndarray:
        """Attitude as a unit quaternion, ROS order (x, y, z, w)."""
        return matrix_to_quat(self.rotation)


class RigidBody:
    """Mass m (kg) and inertia I (3×3, body frame, kg·m²) of the vehicle."""

    def __init__(self, mass_kg: float, inertia, *, gravity_m_s2: float = GRAVITY_M_S2) -> None:
        self.mass_kg = positive_scalar('mass_kg', mass_kg)
        I = finite_array('inertia', inertia, (3, 3))
        if not np.allclose(I, I.T, rtol=1e-12, atol=0.0) or np.linalg.eigvalsh(I).min() <= 0:
            raise InputError('inertia must be symmetric positive definite')
        self.inertia = I
        self.inertia_inv = np.linalg.inv(I)
        self.gravity_m_s2 = finite_scalar('gravity_m_s2', gravity_m_s2)

    @classmethod
    def from_config(cls, cfg, *, include_arm: bool = True) -> 'RigidBody':
        """The airframe's inertia; mass of the whole vehicle (airframe, servos, links and the
        modelled payload move together) unless ``include_arm=False``."""
        mass = cfg.total_mass_kg if include_arm else cfg.quadrotor.mass_kg
        return cls(mass, cfg.quadrotor.inertia_kg_m2.matrix())

    def translational_acceleration(self, thrust_n: float, R) -> np.ndarray:
        """ẍ (3,), world frame, m/s², for total thrust u_f (N) and attitude R (body→world)."""
        f = finite_scalar('thrust_n', thrust_n)
        R = finite_array('R', R, (3, 3))
        return self._accel(f, R)

    def _accel(self, f: float, R: np.ndarray) -> np.ndarray:
        a = R[:, 2] * (f / self.mass_kg)
        a[2] -= self.gravity_m_s2
        return a

    def angular_acceleration(self, omega, moment) -> np.ndarray:
        """Ω̇ (3,), body frame, rad/s², for body rate Ω (rad/s) and total moment u_c (N·m)."""
        w = finite_array('omega', omega, (3,))
        m = finite_array('moment', moment, (3,))
        return self._omega_dot(w, m)

    def _omega_dot(self, w: np.ndarray, m: np.ndarray) -> np.ndarray:
        return self.inertia_inv @ (m - np.cross(w, self.inertia @ w))

    def step(self, state: RigidBodyState, thrust: float, moment, dt: float) -> RigidBodyState:
        """Advance ``state`` by ``dt`` s under thrust u_f (N) and body moment u_c (N·m),
        both held over the step (integrator described in the module docstring)."""
        f = finite_scalar('thrust', thrust)
        m = finite_array('moment', moment, (3,))
        dt = positive_scalar('dt', dt)
        w0 = state.omega
        k1 = self._omega_dot(w0, m)
        k2 = self._omega_dot(w0 + dt * k1, m)
        w1 = w0 + 0.5 * dt * (k1 + k2)
        R1 = state.rotation @ exp_so3(0.5 * dt * (w0 + w1))
        a0, a1 = self._accel(f, state.rotation), self._accel(f, R1)
        v1 = state.velocity + 0.5 * dt * (a0 + a1)
        x1 = state.position + 0.5 * dt * (state.velocity + v1)
        for name, value in (('position', x1), ('velocity', v1), ('omega', w1)):
            if not np.all(np.isfinite(value)):
                raise InputError(f'integration diverged: {name} = {value.tolist()}')
        return RigidBodyState(x1, v1, R1, w1)

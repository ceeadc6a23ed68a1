"""The 2-link arm of thesis 2.2.2, with payload lumping — and every sign convention, here once.

Sign conventions (the one place they are stated)
------------------------------------------------
* Frames: world z up; body ``base_link`` x forward, y left, z up. Pitch θ is the rotation
  about +y_B, so **θ > 0 is nose down** (x_B turns toward −z).
* The arm moves in the body x–z plane. Both joint angles are measured **from the downward
  vertical, positive about +y** — the same sense as θ. A link at angle a points along
  ``(-sin a, -cos a)`` in (x, z): **a > 0 swings the link backward (−x)**, a < 0 forward.
* Angles α (link 1) and β (link 2) in this module are the thesis' *globally defined*,
  inertial angles. Both servos sit on the airframe (link 2 is cable-driven), so the servos
  command *body-relative* angles and ``inertial = body_relative + θ`` (:func:`inertial_angles`).
* τ1, τ2 (eq. 2.1, :meth:`ArmModel.joint_torques`) are the torques the servos apply **to the
  links**, about +y. By reaction the airframe receives ``τ_m = −(τ1 + τ2)`` about +y_B
  (:meth:`ArmModel.reaction_torque`). A statically held arm reaching forward (α = β = −π/2)
  has τ1, τ2 < 0 and τ_m = +(m1 l1 + m2c la + m2c l2c) g > 0: it pitches the nose down,
  which is exactly the gravity moment of the arm about A.
* The feedforward command cancels that: ``u_ff = −τ_m = τ1 + τ2``. The thesis writes
  ``u_ff = −(τ̂1 + τ̂2)`` together with the generalized force ``τ + τ1 + τ2`` on θ, i.e. its τ's
  in those two places are torques *on the airframe*; with joint angles in the same sense as θ
  the virtual work of a servo torque τ on its link is ``τ (δa − δθ)``, so the torque on the
  airframe is −τ. Both readings give the same u_ff; ours keeps eq. 2.1 literal.

Payload lumping (2.2.2, derived)
--------------------------------
A point payload m_p at the tip (distance l_b from B) merges with link 2 (m_2, CoM at l_2,
inertia J_2 about its own CoM) into one body:

.. math:: m_{2c} = m_2 + m_p, \\quad l_{2c} = \\frac{m_2 l_2 + m_p l_b}{m_{2c}}, \\quad
          J_{2c} = J_2 + m_2 (l_2 - l_{2c})^2 + m_p (l_b - l_{2c})^2

J_2c is about the *combined* centre of mass, so that ``M(3,3) = m2c l2c² + J2c`` is the
inertia about B (parallel axis). The thesis prints ``J_2c = J_2 + m_p l_b²``, which counts the
payload twice: M(3,3) then comes out too large by ``m2c l2c² − m2 l2²``. Likewise
``M(2,2) = m1 l1² + m2c la² + J1`` holds with J1 about link 1's *own* CoM (config key
``inertia_com_kg_m2``), not about A as the thesis' text says.

M, C and G as printed are right (checked against the point-mass Lagrangian in the tests):

.. math:: M = \\begin{bmatrix} m_1 l_1^2 + m_{2c} l_a^2 + J_1 & m_{2c} l_a l_{2c} c_{α-β} \\\\
          m_{2c} l_a l_{2c} c_{α-β} & m_{2c} l_{2c}^2 + J_{2c} \\end{bmatrix}, \\quad
          C = m_{2c} l_a l_{2c} s_{α-β} \\begin{bmatrix} 0 & \\dot β \\\\ -\\dot α & 0 \\end{bmatrix},
          \\quad G = g \\begin{bmatrix} (m_1 l_1 + m_{2c} l_a) s_α \\\\ m_{2c} l_{2c} s_β
          \\end{bmatrix}
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError

GRAVITY_M_S2 = 9.80665


def inertial_angles(body_angles, pitch_rad: float) -> tuple[float, float]:
    """Globally defined link angles (α, β), rad, from body-relative servo angles and pitch θ."""
    a, b = body_angles
    return a + pitch_rad, b + pitch_rad


def body_angles(inertial, pitch_rad: float) -> tuple[float, float]:
    """Body-relative servo angles, rad, from globally defined link angles (α, β) and pitch θ."""
    a, b = inertial
    return a - pitch_rad, b - pitch_rad


@dataclass(frozen=True)
class ArmParams:
    """Arm geometry and masses. Lengths m, masses kg, inertias kg·m² about each link's CoM."""

    link1_length_m: float        # l_a
    link1_com_m: float           # l_1 (from A)
    link1_mass_kg: float         # m_1
    link1_inertia_kg_m2: float   # J_1 about link 1's CoM
    link2_length_m: float        # l_b
    link2_com_m: float           # l_2 (from B)
    link2_mass_kg: float         # m_2
    link2_inertia_kg_m2: float   # J_2 about link 2's CoM
    gravity_m_s2: float = GRAVITY_M_S2

    @classmethod
    def from_config(cls, cfg) -> 'ArmParams':
        """From a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        l1, l2 = cfg.manipulator.link1, cfg.manipulator.link2
        return cls(l1.length_m, l1.com_distance_m, l1.mass_kg, l1.inertia_com_kg_m2,
                   l2.length_m, l2.com_distance_m, l2.mass_kg, l2.inertia_com_kg_m2)


@dataclass(frozen=True)
class LumpedLink2:
    """Link 2 merged with a tip payload: m_2c (kg), l_2c (m, from B), J_2c (kg·m², about its CoM)."""

    mass_kg: float
    com_m: float
    inertia_kg_m2: float


def lump_payload(p: ArmParams, payload_kg: float) -> LumpedLink2:
    """Merge a point payload at link 2's tip into link 2 (derivation in the module docstring)."""
    mp = finite_scalar('payload_kg', payload_kg)
    if mp < 0.0:
        raise InputError(f'payload_kg must be >= 0, got {mp!r}')
    m2, l2, lb = p.link2_mass_kg, p.link2_com_m, p.link2_length_m
    m2c = m2 + mp
    l2c = (m2 * l2 + mp * lb) / m2c
    j2c = p.link2_inertia_kg_m2 + m2 * (l2 - l2c) ** 2 + mp * (lb - l2c) ** 2
    return LumpedLink2(m2c, l2c, j2c)


class ArmModel:
    """Rigid 2-link arm dynamics in globally defined angles (α, β), rad; torques N·m about +y.

    Scalar pure-Python arithmetic: at 2×2 it is several times faster than numpy.
    """

    def __init__(self, params: ArmParams, payload_kg: float = 0.0) -> None:
        self.params = params
        self.set_payload(payload_kg)

    def set_payload(self, payload_kg: float) -> None:
        """Change the (modelled) tip payload, kg."""
        p = self.params
        link2 = lump_payload(p, payload_kg)      # validates before anything changes
        self.payload_kg = float(payload_kg)
        self.link2 = link2
        m2c, l2c = self.link2.mass_kg, self.link2.com_m
        self._m11 = p.link1_mass_kg * p.link1_com_m ** 2 + m2c * p.link1_length_m ** 2 \
            + p.link1_inertia_kg_m2
        self._m22 = m2c * l2c ** 2 + self.link2.inertia_kg_m2
        self._h = m2c * p.link1_length_m * l2c
        self._g1 = (p.link1_mass_kg * p.link1_com_m + m2c * p.link1_length_m) * p.gravity_m_s2
        self._g2 = m2c * l2c * p.gravity_m_s2

    def mass_matrix(self, alpha: float, beta: float) -> np.ndarray:
        """M(q) for the arm coordinates, kg·m² (the lower-right 2×2 block of the thesis' M)."""
        c = self._h * math.cos(alpha - beta)
        return np.array([[self._m11, c], [c, self._m22]])

    def coriolis_matrix(self, alpha, beta, alpha_dot, beta_dot) -> np.ndarray:
        """C(q, q̇), kg·m²/s, such that the velocity term is C q̇."""
        s = self._h * math.sin(alpha - beta)
        return np.array([[0.0, s * beta_dot], [-s * alpha_dot, 0.0]])

    def gravity_coefficients(self) -> tuple[float, float]:
        """(m_1 l_1 + m_2c l_a, m_2c l_2c), kg·m: G = g (c_1 sin α, c_2 sin β)."""
        g = self.params.gravity_m_s2
        return self._g1 / g, self._g2 / g

    def gravity_vector(self, alpha: float, beta: float) -> np.ndarray:
        """G(q), N·m."""
        return np.array([self._g1 * math.sin(alpha), self._g2 * math.sin(beta)])

    def joint_torques(self, alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot,
                      *, gravity_only: bool = False) -> tuple[float, float]:
        """Servo torques on the links (τ1, τ2), N·m, eq. 2.1: M q̈ + C q̇ + G.

        Inputs are inertial angles (rad), rates (rad/s), accelerations (rad/s²).
        ``gravity_only`` keeps just G (the thesis flight tests' "static compensation").
        """
        t1 = self._g1 * math.sin(alpha)
        t2 = self._g2 * math.sin(beta)
        if gravity_only:
            return t1, t2
        d = alpha - beta
        c = self._h * math.cos(d)
        s = self._h * math.sin(d)
        t1 += self._m11 * alpha_ddot + c * beta_ddot + s * beta_dot * beta_dot
        t2 += c * alpha_ddot + self._m22 * beta_ddot - s * alpha_dot * alpha_dot
        return t1, t2

    def reaction_torque(self, alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot,
                        *, gravity_only: bool = False) -> float:
        """Torque the arm exerts on the airframe about +y_B, N·m: τ_m = −(τ1 + τ2)."""
        t1, t2 = self.joint_torques(alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot,
                                    gravity_only=gravity_only)
        return -(t1 + t2)

    def energy(self, alpha, beta, alpha_dot, beta_dot) -> float:
        """Kinetic + potential energy of the arm (zero potential at A), J."""
        c = self._h * math.cos(alpha - beta)
        kinetic = 0.5 * (self._m11 * alpha_dot ** 2 + 2.0 * c * alpha_dot * beta_dot
                         + self._m22 * beta_dot ** 2)
        potential = -(self._g1 * math.cos(alpha) + self._g2 * math.cos(beta))
        return kinetic + potential

    def forward_dynamics(self, alpha, beta, alpha_dot, beta_dot, tau1, tau2) -> tuple[float, float]:
        """Accelerations (α̈, β̈), rad/s², for given servo torques on the links, N·m."""
        M = self.mass_matrix(alpha, beta)
        rhs = np.array([tau1, tau2]) - self.coriolis_matrix(alpha, beta, alpha_dot, beta_dot) \
            @ np.array([alpha_dot, beta_dot]) - self.gravity_vector(alpha, beta)
        a = np.linalg.solve(M, rhs)
        return float(a[0]), float(a[1])

    def tip_position(self, alpha: float, beta: float) -> tuple[float, float]:
        """End-effector (x, z) from A, m, in the plane of the angles' reference."""
        p = self.params
        x = -p.link1_length_m * math.sin(alpha) - p.link2_length_m * math.sin(beta)
        z = -p.link1_length_m * math.cos(alpha) - p.link2_length_m * math.cos(beta)
        return x, z

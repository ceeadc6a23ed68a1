"""Whole-vehicle inertia with the arm held rigid by its servos: the plant the baseline sees.

The servos hold the links against the airframe, so for the attitude loops (bandwidth well
above nothing, below the servo's ~20 rad/s only for slow arm motion) the vehicle rotates as
one rigid body: airframe + servos + link 1 + link 2 + tip payload. Its inertia about the
*system* centre of mass is what the rate loop must accelerate; the airframe's own I_yy
(thesis 4.1, the J_0 of its model) is the smaller part of it here.

Geometry (conventions of :mod:`aerial_manipulator.model.manipulator`): body x forward, z up;
A at ``manipulator.base_offset_m`` (x, z); a link at *body-relative* angle a points along
d(a) = (−sin a, 0, −cos a). Point masses m_i at r_i:

* airframe m_q at the origin (its CoM), with its inertia tensor I_q;
* servos m_s at A;
* link 1 m_1 at A + l_1 d(α), link 2 (lumped with the payload, 2.2.2) m_2c at
  A + l_a d(α) + l_2c d(β), each a thin rod with J about its CoM across the rod and ~0
  along it: J (I − d dᵀ).

About the system CoM r_c = Σ m_i r_i / Σ m_i (parallel axis):

.. math:: I = I_q + \\sum_i \\left[ J_i (I_3 - d_i d_i^\\top)
          + m_i (\\|ρ_i\\|^2 I_3 - ρ_i ρ_i^\\top) \\right], \\quad ρ_i = r_i - r_c

(the airframe's term includes m_q ρ_q ρ_q). For pitch with the arm hanging (α = β = 0,
A at the CoM): I_yy = I_q,yy + J_1 + J_2c + Σ m_i z_i² − M z_c², which the test checks in
closed form.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmParams, lump_payload


def _direction(a: float) -> np.ndarray:
    return np.array([-math.sin(a), 0.0, -math.cos(a)])


def vehicle_inertia(cfg, arm_angles=(0.0, 0.0), payload_kg: float | None = None
                    ) -> np.ndarray:
    """Inertia (3×3, kg·m², body axes) of the whole vehicle about its centre of mass, arm rigid.

    Parameters
    ----------
    cfg : VehicleConfig
        The build (airframe inertia, arm geometry, servo mass, base offset).
    arm_angles : (2,) float
        Body-relative link angles (α_b, β_b), rad (0 hangs down, > 0 backward).
    payload_kg : float, optional
        Tip payload, kg (≥ 0); default ``cfg.manipulator.modelled_payload_kg``.
    """
    a = finite_scalar('arm_angles[0]', arm_angles[0])
    b = finite_scalar('arm_angles[1]', arm_angles[1])
    mp = cfg.manipulator.modelled_payload_kg if payload_kg is None else payload_kg
    mp = finite_scalar('payload_kg', mp)
    if mp < 0.0:
        raise InputError(f'payload_kg must be >= 0, got {mp!r}')
    man = cfg.manipulator
    p = ArmParams.from_config(cfg)
    l2c = lump_payload(p, mp)
    r_a = np.array([man.base_offset_m.x, 0.0, man.base_offset_m.z])
    d1, d2 = _direction(a), _direction(b)
    bodies = (  # (mass, position, rod inertia, rod direction)
        (cfg.quadrotor.mass_kg, np.zeros(3), 0.0, d1),
        (man.servo_mass_kg, r_a, 0.0, d1),
        (p.link1_mass_kg, r_a + p.link1_com_m * d1, p.link1_inertia_kg_m2, d1),
        (l2c.mass_kg, r_a + p.link1_length_m * d1 + l2c.com_m * d2, l2c.inertia_kg_m2, d2),
    )
    total = sum(m for m, *_ in bodies)
    r_c = sum(m * r for m, r, *_ in bodies) / total
    inertia = cfg.quadrotor.inertia_kg_m2.matrix().astype(float)
    eye = np.eye(3)
    for m, r, j, d in bodies:
        rho = r - r_c
        inertia = inertia + j * (eye - np.outer(d, d)) + m * (rho @ rho * eye - np.outer(rho, rho))
    return inertia


def static_arm_moment_nm(cfg, arm_angles, payload_kg: float = 0.0, *,
                         gravity_m_s2: float = 9.80665) -> float:
    """|Gravity moment| of the arm (+ tip payload) about A with the vehicle level, N·m:
    g [(m_1 l_1 + m_2c l_a) |sin α| ... ] evaluated as the signed sum's magnitude (eq. 2.1's G
    summed, body-relative angles with θ = 0)."""
    p = ArmParams.from_config(cfg)
    l2c = lump_payload(p, finite_scalar('payload_kg', payload_kg))
    a, b = (finite_scalar('arm_angles[0]', arm_angles[0]),
            finite_scalar('arm_angles[1]', arm_angles[1]))
    g1 = (p.link1_mass_kg * p.link1_com_m + l2c.mass_kg * p.link1_length_m) * math.sin(a)
    g2 = l2c.mass_kg * l2c.com_m * math.sin(b)
    return abs(gravity_m_s2 * (g1 + g2))

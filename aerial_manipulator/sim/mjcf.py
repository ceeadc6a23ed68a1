"""MuJoCo model (MJCF) of the aerial manipulator, generated from the vehicle and sim configs.

Bodies and frames
-----------------
* ``airframe``: free body; its frame is ``base_link`` (x forward, y left, z up) with the origin
  at the quadrotor's centre of mass. Its inertial holds the quadrotor (mass, inertia with I_xz in
  the aircraft convention of :mod:`aerial_manipulator.vehicle_config`) plus both servos as a
  point mass at A, merged by the parallel-axis theorem.
* ``link1`` on hinge ``q1`` (axis +y) at A = ``manipulator.base_offset_m`` +
  ``physics.extra_base_offset_m``; ``link2`` on hinge ``q2`` (axis +y) at B, l_a below A along
  link 1; ``payload`` a point-mass body at link 2's tip (distance l_b from B).
  A hinge angle a turns the downward link to ``(-sin a, -cos a)`` in (x, z), the convention of
  :mod:`aerial_manipulator.model.manipulator`: q1 = body-relative α, and
  **q1 + q2 = body-relative β** (link 2's globally defined angle minus θ).
* Fixed tendon ``beta_body`` = q1 + q2. Servo 2 is an actuator on it: a tendon force τ puts the
  generalized force τ on both q1 and q2, i.e. +τ on link 2, 0 on link 1 and −τ on the airframe —
  what the cable from the servo at A to joint B does. Servo 1 acts on q1.

Limits: q1 ∈ joint1_limits, tendon (body-relative β) ∈ joint2_limits, and q2 = β − α ∈
±relative_limit. Actuators (ctrl units):

* ``rotor1..4`` (N): thrust along the rotor site's z at (±L/√2, ±L/√2, 0) — M1 front-right,
  M2 back-right, M3 back-left, M4 front-left — with the drag torque as ``gear[5] = ±k_Q/k_F``.
  Yaw signs are those of the thesis' mixing (rows u_ψ = k_Q(−u1 + u2 − u3 + u4)).
* ``servo1``, ``servo2`` (rad): PD position servos, force = k_s(ctrl − length) − d_s·velocity,
  torque-limited at ``servo.torque_limit_nm``; setting ctrl = q_ref + (d_s/k_s) q̇_ref gives
  k_s (q_ref − q) + d_s (q̇_ref − q̇) (see :mod:`aerial_manipulator.sim.physics`).

The payload mass changes at run time with :func:`set_payload_mass`: it writes
``model.body_mass[payload]``, recomputes the model's derived constants (``mj_setConst`` on a
scratch ``MjData``, since it overwrites the state of the data it is given) and re-runs
``mj_forward`` on the live data. Contacts: only the four feet (landing gear) against the
ground plane, for the landed, disarmed start; links and payload do not collide.
Integrator and step: ``physics.integrator`` at ``physics.timestep_s`` (committed:
``implicitfast`` at 1 ms, which treats the servo PD's damping implicitly; chosen by
:mod:`aerial_manipulator.sim.accuracy`, where explicit Euler at 1 ms fails).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from aerial_manipulator.checks import finite_scalar
from aerial_manipulator.errors import InputError

ROTOR_NAMES = ('rotor1', 'rotor2', 'rotor3', 'rotor4')
#: Rotor position signs (x, y) and yaw-drag sign, motor order M1 FR, M2 BR, M3 BL, M4 FL.
ROTOR_LAYOUT = ((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 1.0, 1.0))
_POINT_INERTIA = 1e-13  # kg·m², keeps inertias positive; negligible (1e-8 of J_2) for a point mass


def arm_base(vcfg, scfg) -> tuple[float, float]:
    """Position of joint A in ``base_link`` (x, z), m."""
    a, e = vcfg.manipulator.base_offset_m, scfg.physics.extra_base_offset_m
    return a.x + e.x, a.z + e.z


def _airframe_inertial(vcfg, scfg) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), CoM (m, base_link) and full inertia about that CoM (kg·m²) of airframe+servos."""
    q, m = vcfg.quadrotor, vcfg.manipulator
    mq, ms = q.mass_kg, m.servo_mass_kg
    ax, az = arm_base(vcfg, scfg)
    r_a = np.array([ax, 0.0, az])
    mass = mq + ms
    com = ms * r_a / mass
    inertia = q.inertia_kg_m2.matrix()
    for mi, ri in ((mq, np.zeros(3)), (ms, r_a)):
        d = ri - com
        inertia = inertia + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def _fmt(*v: float) -> str:
    return ' '.join(repr(float(x)) for x in v)


def _rotor_xml(vcfg) -> tuple[str, str]:
    q = vcfg.quadrotor
    d = q.arm_length_m / math.sqrt(2.0)
    ratio = q.torque_coefficient_nm_per_rad2_s2 / q.thrust_coefficient_n_per_rad2_s2
    sites, acts = [], []
    for name, (sx, sy, syaw) in zip(ROTOR_NAMES, ROTOR_LAYOUT):
        sites.append(f'<site name="{name}" pos="{_fmt(sx * d, sy * d, 0.0)}" size="0.01"/>')
        acts.append(f'<general name="{name}" site="{name}" gear="{_fmt(0, 0, 1, 0, 0, syaw * ratio)}"'
                    f' ctrllimited="true" ctrlrange="0 {q.max_rotor_thrust_n!r}"/>')
    return '\n'.join(sites), '\n'.join(acts)


def _servo_xml(vcfg, scfg) -> str:
    k, d = scfg.servo.stiffness_nm_per_rad, scfg.servo.damping_nm_s_per_rad
    t = vcfg.servo.torque_limit_nm
    common = (f'gaintype="fixed" gainprm="{k!r}" biastype="affine" biasprm="{_fmt(0, -k, -d)}"'
              f' forcelimited="true" forcerange="{_fmt(-t, t)}"')
    return (f'<general name="servo1" joint="q1" {common}/>\n'
            f'<general name="servo2" tendon="beta_body" {common}/>')


def _feet_xml(h: float) -> str:
    r = 0.01
    feet = [f'<geom name="foot{i}" type="sphere" size="{r}" pos="{_fmt(sx * 0.06, sy * 0.06, -h + r)}"'
            f' rgba=".2 .2 .2 1"/>' for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1)))]
    return '\n'.join(feet)


_NOCONTACT = 'contype="0" conaffinity="0"'


def _arm_xml(vcfg, scfg, payload_kg: float) -> str:
    """link1 (hinge q1 at A) ⊃ link2 (hinge q2 at B) ⊃ payload (tip point mass)."""
    m = vcfg.manipulator
    ax, az = arm_base(vcfg, scfg)
    l1, l2 = m.link1, m.link2
    j1lo, j1hi = m.joint1_limits_rad
    rel = m.relative_limit_rad
    jd = scfg.servo.joint_damping_nm_s_per_rad
    tiny = _POINT_INERTIA
    return f"""<body name="link1" pos="{_fmt(ax, 0.0, az)}">
        <joint name="q1" type="hinge" axis="0 1 0" range="{_fmt(j1lo, j1hi)}" damping="{jd!r}"/>
        <inertial pos="{_fmt(0, 0, -l1.com_distance_m)}" mass="{l1.mass_kg!r}"
                  diaginertia="{_fmt(l1.inertia_com_kg_m2, l1.inertia_com_kg_m2, tiny)}"/>
        <geom type="capsule" fromto="{_fmt(0, 0, 0, 0, 0, -l1.length_m)}" size="0.006" {_NOCONTACT}/>
        <body name="link2" pos="{_fmt(0, 0, -l1.length_m)}">
          <joint name="q2" type="hinge" axis="0 1 0" range="{_fmt(-rel, rel)}"/>
          <inertial pos="{_fmt(0, 0, -l2.com_distance_m)}" mass="{l2.mass_kg!r}"
                    diaginertia="{_fmt(l2.inertia_com_kg_m2, l2.inertia_com_kg_m2, tiny)}"/>
          <geom type="capsule" fromto="{_fmt(0, 0, 0, 0, 0, -l2.length_m)}" size="0.005" {_NOCONTACT}/>
          <body name="payload" pos="{_fmt(0, 0, -l2.length_m)}">
            <inertial pos="0 0 0" mass="{payload_kg!r}" diaginertia="{_fmt(tiny, tiny, tiny)}"/>
            <site name="end_effector" size="0.008"/>
          </body>
        </body>
      </body>"""


def build_mjcf(vcfg, scfg, *, payload_kg: float = 0.0) -> str:
    """The MJCF text of the vehicle (see the module docstring for bodies, frames and signs)."""
    payload_kg = finite_scalar('payload_kg', payload_kg)
    if payload_kg < 0.0:
        raise InputError(f'payload_kg must be >= 0, got {payload_kg!r}')
    ph = scfg.physics
    mass, com, inertia = _airframe_inertial(vcfg, scfg)
    full = _fmt(inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                inertia[1, 2])
    j2lo, j2hi = vcfg.manipulator.joint2_limits_rad
    jd = scfg.servo.joint_damping_nm_s_per_rad
    sites, rotor_acts = _rotor_xml(vcfg)
    ground = ('<geom name="ground" type="plane" size="5 5 0.1" rgba=".8 .8 .8 1"/>'
              if ph.ground_plane else '')
    return f"""<mujoco model="aerial_manipulator">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{ph.timestep_s!r}" gravity="0 0 {-ph.gravity_m_s2!r}"
          integrator="{ph.integrator}"/>
  <worldbody>
    {ground}
    <body name="airframe" pos="0 0 {ph.landing_gear_height_m!r}">
      <freejoint name="root"/>
      <inertial pos="{_fmt(*com)}" mass="{mass!r}" fullinertia="{full}"/>
      <geom name="frame" type="box" size="0.065 0.065 0.012" {_NOCONTACT} rgba=".3 .3 .8 1"/>
      {_feet_xml(ph.landing_gear_height_m)}
      <site name="imu" pos="0 0 0" size="0.005"/>
      {sites}
      {_arm_xml(vcfg, scfg, payload_kg)}
    </body>
  </worldbody>
  <tendon>
    <fixed name="beta_body" range="{_fmt(j2lo, j2hi)}" damping="{jd!r}">
      <joint joint="q1" coef="1"/>
      <joint joint="q2" coef="1"/>
    </fixed>
  </tendon>
  <actuator>
    {rotor_acts}
    {_servo_xml(vcfg, scfg)}
  </actuator>
  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
  </sensor>
</mujoco>
"""


def build_model(vcfg, scfg, *, payload_kg: float = 0.0) -> mujoco.MjModel:
    """Compile :func:`build_mjcf` into an ``MjModel``."""
    return mujoco.MjModel.from_xml_string(build_mjcf(vcfg, scfg, payload_kg=payload_kg))


def set_payload_mass(model: mujoco.MjModel, data: mujoco.MjData, payload_kg: float) -> None:
    """Change the tip payload (point mass, kg) of a live simulation (pick-up / release).

    ``body_mass`` is the only field that changes; ``mj_setConst`` then recomputes the derived
    constants (subtree masses, inverse weights, actuator ``acc0``) at ``qpos0`` on a scratch
    ``MjData`` — it would overwrite the state of the one it is given — and ``mj_forward``
    refreshes the live data's positions-dependent quantities for the new mass.
    """
    mp = finite_scalar('payload_kg', payload_kg)
    if mp < 0.0:
        raise InputError(f'payload_kg must be >= 0, got {mp!r}')
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, 'payload')
    model.body_mass[bid] = mp
    mujoco.mj_setConst(model, mujoco.MjData(model))
    mujoco.mj_forward(model, data)

"""Payload map over the arm's workspace (thesis fig. 4.4): the heaviest tip payload for level hover.

At each tip position, for each arm configuration (α, β) reaching it within the joint limits,
the payload m_p at the tip is limited by

1. **thrust**: four rotors at full speed lift the whole vehicle,
   ``(m_0 + m_p) g ≤ 4 k_F ω_max²`` with m_0 = airframe + servos + both links (the config's
   ``modelled_payload_kg`` is replaced by m_p);
2. **pitch moment**: while producing the hover thrust T = (m_0 + m_p) g, the rotors must
   cancel the arm's static moment on the airframe. The moment needed is
   ``u_θ = −τ_m − x_A (m_s + m_1 + m_2 + m_p) g`` with τ_m = −(τ1 + τ2) the reaction torque of
   the statically held arm (:meth:`ArmModel.reaction_torque`, gravity only) and x_A the
   base offset of A from the rotor centre (the servos and the arm's weight hang at A).
   The authority A(T) — the largest pitch moment at total thrust T with zero roll and yaw
   moment — comes from :meth:`Mixer.allocate` (which keeps thrust and scales the tilt
   moment into the rotor limits). For the X layout it is, in closed form,
   ``A(T) = √2 L · min(T/2 − 2 f_min, 2 f_max − T/2)`` (front and back pairs at their
   limits), which the tests check;
3. **servo torque**: each joint's static torque within ``servo.torque_limit_nm``:
   ``|τ1| = g |sin α| (m_1 l_1 + (m_2 + m_p) l_a)``, ``|τ2| = g |sin β| (m_2 l_2 + m_p l_b)``.
   Servo 2 drives link 2 through the cable with (ASSUMPTION) 1:1 pulleys at A and B and no
   loss, so it holds the generalized force on β, τ2; servo 1 holds τ1 only, because the
   cable keeps link 2's absolute angle when link 1 turns (both angles globally defined).

The payload limit is the smallest of the three (servo = the weaker joint), and the one that
binds is reported (ties go to thrust, then moment). Where two configurations reach a point
(the two elbow branches) the better one is kept. Every τ, m_p relation above is linear in
m_p, so the thrust and servo limits are closed form; the moment limit solves the concave
``A((m_0 + m_p) g) − |u_θ(m_p)| ≥ 0`` by bisection (vectorized).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.design.workspace import (
    JointLimits, Workspace, compute_workspace, feasible_mask)
from aerial_manipulator.model.manipulator import GRAVITY_M_S2, ArmParams
from aerial_manipulator.model.mixing import Mixer

#: Names of the limits, in the order ties are resolved.
LIMIT_NAMES = ('thrust', 'pitch moment', 'servo 1', 'servo 2')
_BIG_MOMENT_NM = 1.0e3


@dataclass(frozen=True, eq=False)
class PayloadModel:
    """What the payload limits need from the build. Masses kg, lengths m, torques N·m, N."""

    arm: ArmParams
    empty_mass_kg: float            # m_0: airframe + servos + both links
    mass_at_a_kg: float             # servos + both links (hang at A)
    base_offset_x_m: float          # x_A, A ahead of the rotor centre
    servo_torque_limit_nm: float
    max_thrust_n: float             # 4 k_F ω_max²
    authority_thrust_n: np.ndarray  # table of A(T): thrusts, N
    authority_up_nm: np.ndarray     # largest +u_θ (nose down) at each thrust, N·m
    authority_down_nm: np.ndarray   # largest −u_θ (nose up) at each thrust, N·m

    @classmethod
    def from_config(cls, cfg) -> 'PayloadModel':
        """From a :class:`~aerial_manipulator.vehicle_config.VehicleConfig` and its Mixer."""
        q, m = cfg.quadrotor, cfg.manipulator
        mixer = Mixer.from_config(cfg)
        t_lo = 4.0 * q.thrust_coefficient_n_per_rad2_s2 * q.rotor_speed_min_rad_s ** 2
        t_hi = 4.0 * q.max_rotor_thrust_n
        # the union of both tables' breakpoints keeps either interpolation exact
        thrust = np.union1d(authority_table(mixer, t_lo, t_hi, sign=1.0)[0],
                            authority_table(mixer, t_lo, t_hi, sign=-1.0)[0])
        up = np.array([pitch_authority_nm(mixer, t, sign=1.0) for t in thrust])
        down = np.array([pitch_authority_nm(mixer, t, sign=-1.0) for t in thrust])
        at_a = m.servo_mass_kg + m.link1.mass_kg + m.link2.mass_kg
        return cls(ArmParams.from_config(cfg), q.mass_kg + at_a, at_a, m.base_offset_m.x,
                   cfg.servo.torque_limit_nm, t_hi, thrust, up, down)

    def authority_nm(self, thrust_n, sign: float) -> np.ndarray:
        """A(T), N·m, for a nose-down (sign > 0) or nose-up (sign < 0) moment; −inf past T_max."""
        t = np.asarray(thrust_n, dtype=float)
        table = self.authority_up_nm if sign > 0 else self.authority_down_nm
        a = np.interp(t, self.authority_thrust_n, table)
        return np.where((t > self.max_thrust_n * (1 + 1e-12)) | (t < self.authority_thrust_n[0]),
                        -np.inf, a)


def pitch_authority_nm(mixer: Mixer, thrust_n: float, *, sign: float = 1.0) -> float:
    """Largest |u_θ|, N·m, the mixer gives at total thrust ``thrust_n`` with zero roll and yaw.

    Asks :meth:`Mixer.allocate` for an unreachable pitch moment in the direction of ``sign``
    (+: nose down, about +y_B); the allocation keeps the thrust and scales the moment into
    the rotor limits, so the achieved moment is the authority.
    """
    _, achieved = mixer.allocate([thrust_n, 0.0, math.copysign(_BIG_MOMENT_NM, sign), 0.0])
    return abs(float(achieved[2]))


def authority_table(mixer: Mixer, t_lo: float, t_hi: float, *, sign: float,
                    n: int = 33) -> tuple[np.ndarray, np.ndarray]:
    """Thrusts (N) and A(T) (N·m) such that linear interpolation reproduces the mixer.

    A(T) is concave and piecewise linear (the maximum of a linear function over the rotor box
    whose thrust slice moves linearly with T). Each cell of a uniform grid whose midpoint the
    chord misses holds a kink: it is placed at the intersection of the two one-sided lines
    (slopes from steps of 1e-7 of the cell) and checked again.
    """
    def f(t: float) -> float:
        return pitch_authority_nm(mixer, t, sign=sign)

    cells = list(zip(np.linspace(t_lo, t_hi, n)[:-1], np.linspace(t_lo, t_hi, n)[1:]))
    points = {t_lo: f(t_lo), t_hi: f(t_hi)}
    for _ in range(40):
        bad = []
        for a, b in cells:
            for t in (a, b):
                if t not in points:
                    points[t] = f(t)
            mid = 0.5 * (a + b)
            if abs(f(mid) - 0.5 * (points[a] + points[b])) > 1e-12 * (1.0 + abs(points[a])):
                bad.append((a, b))
        if not bad:
            break
        cells = [c for a, b in bad for c in _split_at_kink(f, a, b, points)]
    t = np.array(sorted(points))
    return t, np.array([points[x] for x in t])


def _split_at_kink(f, a: float, b: float, points: dict) -> list[tuple[float, float]]:
    h = 1e-7 * (b - a)
    s_a = (f(a + h) - points[a]) / h
    s_b = (points[b] - f(b - h)) / h
    k = 0.5 * (a + b)
    if abs(s_a - s_b) > 1e-12:
        guess = (points[b] - points[a] + s_a * a - s_b * b) / (s_a - s_b)
        if a < guess < b:
            k = guess
    points[k] = f(k)
    return [(a, k), (k, b)]


# --------------------------------------------------------------------------- the limits


@dataclass(frozen=True, eq=False)
class PayloadLimits:
    """Largest tip payload, kg, per constraint (arrays shaped like α); −inf = violated unloaded."""

    thrust_kg: np.ndarray
    moment_kg: np.ndarray
    servo1_kg: np.ndarray
    servo2_kg: np.ndarray

    @property
    def stacked(self) -> np.ndarray:
        """(4, ...) in the order of :data:`LIMIT_NAMES`."""
        return np.stack([self.thrust_kg, self.moment_kg, self.servo1_kg, self.servo2_kg])

    @property
    def payload_kg(self) -> np.ndarray:
        """The smallest limit, clipped at 0 kg (0 where level hover fails even unloaded)."""
        return np.maximum(self.stacked.min(axis=0), 0.0)

    @property
    def binding(self) -> np.ndarray:
        """Index into :data:`LIMIT_NAMES` of the limit that binds (first of any tie)."""
        s = self.stacked
        lo = s.min(axis=0)
        tie = s <= lo + 1e-9 * np.maximum(np.abs(lo), 1e-6)
        return np.argmax(tie, axis=0)


def static_joint_torques(arm: ArmParams, alpha, beta, payload_kg):
    """Gravity-only servo torques (τ1, τ2), N·m, eq. 2.1's G with the payload lumped (arrays)."""
    a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    mp = np.asarray(payload_kg, dtype=float)
    g = arm.gravity_m_s2
    t1 = g * (arm.link1_mass_kg * arm.link1_com_m + (arm.link2_mass_kg + mp) * arm.link1_length_m)
    t2 = g * (arm.link2_mass_kg * arm.link2_com_m + mp * arm.link2_length_m)
    return t1 * np.sin(a), t2 * np.sin(b)


def required_pitch_moment_nm(model: PayloadModel, alpha, beta, payload_kg):
    """u_θ, N·m about +y_B, that the rotors must give to hover level (module docstring)."""
    t1, t2 = static_joint_torques(model.arm, alpha, beta, payload_kg)
    weight_at_a = (model.mass_at_a_kg + np.asarray(payload_kg, dtype=float)) * GRAVITY_M_S2
    return (t1 + t2) - model.base_offset_x_m * weight_at_a


def payload_limits(model: PayloadModel, alpha, beta) -> PayloadLimits:
    """Per-constraint payload limits, kg, at inertial angles (α, β), rad (arrays broadcast)."""
    a, b = np.broadcast_arrays(np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float))
    thrust = np.full(a.shape, model.max_thrust_n / GRAVITY_M_S2 - model.empty_mass_kg)
    servo = []
    for j in range(2):
        c = static_joint_torques(model.arm, a, b, 0.0)[j]
        k = static_joint_torques(model.arm, a, b, 1.0)[j] - c
        servo.append(_linear_limit(c, k, model.servo_torque_limit_nm))
    moment = _moment_limit(model, a, b, thrust)
    return PayloadLimits(thrust, moment, servo[0], servo[1])


def _linear_limit(c, k, bound: float) -> np.ndarray:
    """Largest m ≥ 0 with |c + k m| ≤ bound (arrays); −inf if m = 0 already violates it."""
    with np.errstate(divide='ignore', invalid='ignore'):
        up = np.where(k > 0, (bound - c) / k, np.where(k < 0, (-bound - c) / k, np.inf))
    return np.where(np.abs(c) <= bound * (1 + 1e-12), up, -np.inf)


def _moment_limit(model: PayloadModel, a, b, m_hi) -> np.ndarray:
    """Largest m in [0, m_hi] with A((m_0 + m) g) ≥ |u_θ(m)|, by bisection; −inf if none."""
    def margin(m):
        u = required_pitch_moment_nm(model, a, b, m)
        t = (model.empty_mass_kg + m) * GRAVITY_M_S2
        return np.where(u >= 0, model.authority_nm(t, 1.0) - u,
                        model.authority_nm(t, -1.0) + u)
    ok0 = margin(np.zeros(a.shape)) >= -1e-12
    top = margin(m_hi) >= -1e-12
    lo, hi = np.zeros(a.shape), np.array(m_hi, dtype=float)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        good = margin(mid) >= 0.0
        lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
    return np.where(~ok0, -np.inf, np.where(top, m_hi, lo))


# --------------------------------------------------------------------------- the map


@dataclass(frozen=True, eq=False)
class PayloadMap:
    """Payload limit over a grid of tip positions (body x–z plane, m from A).

    Arrays are (len(z_m), len(x_m)); NaN / −1 where the tip cannot reach. ``alpha_rad``,
    ``beta_rad`` are the configuration chosen there; ``limits_kg`` (4, nz, nx) each limit of
    :data:`LIMIT_NAMES` for that configuration.
    """

    x_m: np.ndarray
    z_m: np.ndarray
    payload_kg: np.ndarray
    binding: np.ndarray
    alpha_rad: np.ndarray
    beta_rad: np.ndarray
    limits_kg: np.ndarray
    workspace: Workspace

    def summary(self) -> dict[str, float]:
        """Headline numbers: worst and best reachable payload and where, kg and m."""
        p = np.where(np.isfinite(self.payload_kg), self.payload_kg, np.nan)
        iw, ib = np.nanargmin(p), np.nanargmax(p)
        zz, xx = np.meshgrid(self.z_m, self.x_m, indexing='ij')
        return {'min_payload_kg': float(p.flat[iw]), 'min_at_x_m': float(xx.flat[iw]),
                'min_at_z_m': float(zz.flat[iw]), 'max_payload_kg': float(p.flat[ib]),
                'max_at_x_m': float(xx.flat[ib]), 'max_at_z_m': float(zz.flat[ib])}


def compute_payload_map(cfg, *, grid_step_m: float = 0.002,
                        model: PayloadModel | None = None) -> PayloadMap:
    """The payload map of the build ``cfg`` on a square grid of ``grid_step_m`` (m)."""
    step = positive_scalar('grid_step_m', grid_step_m)
    model = model or PayloadModel.from_config(cfg)
    limits = JointLimits.from_config(cfg)
    ws = compute_workspace(model.arm, limits)
    reach = ws.reach_m[1]
    n = int(math.ceil(reach / step))
    x = np.linspace(-n * step, n * step, 2 * n + 1)
    z_top = float(ws.outline_xz_m[:, 1].max())
    z = np.linspace(-n * step, math.ceil(z_top / step) * step, n + int(math.ceil(z_top / step)) + 1)
    zz, xx = np.meshgrid(z, x, indexing='ij')
    alpha, beta, ok = feasible_mask(model.arm, limits, xx, zz)
    lim = payload_limits(model, np.where(ok, alpha, 0.0), np.where(ok, beta, 0.0))
    pay = np.where(ok, lim.payload_kg, -np.inf)
    best = np.argmax(pay, axis=0)[None]              # better elbow branch per point

    def pick(arr: np.ndarray) -> np.ndarray:
        return np.take_along_axis(arr, best, axis=0)[0]

    reachable = ok.any(axis=0)
    stacked = np.stack([pick(s) for s in lim.stacked])
    return PayloadMap(x, z, np.where(reachable, pick(pay), np.nan),
                      np.where(reachable, pick(lim.binding), -1),
                      np.where(reachable, pick(alpha), np.nan),
                      np.where(reachable, pick(beta), np.nan),
                      np.where(reachable[None], stacked, np.nan), ws)


#: Named arm poses (α, β), rad, reported by :func:`headline_payloads`.
HEADLINE_POSES = {
    'hanging straight down': (0.0, 0.0),
    'full reach forward (horizontal)': (-math.pi / 2.0, -math.pi / 2.0),
    'full reach backward (horizontal)': (math.pi / 2.0, math.pi / 2.0),
}


def headline_payloads(model: PayloadModel, limits: JointLimits) -> dict[str, tuple[float, str]]:
    """Payload limit (kg) and the binding limit's name at each feasible pose of HEADLINE_POSES."""
    out = {}
    for name, (a, b) in HEADLINE_POSES.items():
        if limits.contains(a, b):
            lim = payload_limits(model, a, b)
            out[name] = (float(lim.payload_kg), LIMIT_NAMES[int(lim.binding)])
    return out

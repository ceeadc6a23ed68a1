"""Geometric SE(3) tracking controller (thesis 3.2.2; Lee, Leok & McClamroch 2010), as the
Crazyflie's ``controller_lee``.

Frames: world z up; R is body→world; Ω (p, q, r) rad/s in the body frame; SI units.
Error conventions: position and velocity errors are **desired − actual**,
e_x = x_d − x, e_v = v_d − v (so K_x, K_v enter with a + sign as the thesis prints u_f);
attitude errors are **actual relative to desired** (the Lee/Crazyflie form):

.. math::
    F_d = K_x e_x + K_v e_v + m g z_W + m \\ddot x_d, \\qquad u_f = F_d \\cdot z_B

    z_{B,d} = F_d / \\|F_d\\|, \\quad y_{B,d} = \\frac{z_{B,d} × x_C}{\\|z_{B,d} × x_C\\|},
    \\quad x_{B,d} = y_{B,d} × z_{B,d}, \\quad x_C = (\\cos ψ_d, \\sin ψ_d, 0)

    e_R = \\tfrac12 (R_d^\\top R - R^\\top R_d)^\\vee, \\qquad e_Ω = Ω - R^\\top R_d Ω_d

    u_m = -K_R e_R - K_Ω e_Ω + Ω × \\mathcal I Ω
          - \\mathcal I (\\hat Ω R^\\top R_d Ω_d - R^\\top R_d \\dot Ω_d)

The last term is printed garbled in the thesis ("(R_B^D)ᵀ Ω̂_D"); derived: with
d/dt(RᵀR_dΩ_d) = −Ω̂RᵀR_dΩ_d + RᵀR_dΩ̂_dΩ_d + RᵀR_dΩ̇_d and Ω̂_dΩ_d = 0,
ė_Ω = Ω̇ + Ω̂RᵀR_dΩ_d − RᵀR_dΩ̇_d; substituting 𝓘Ω̇ = u_m − Ω × 𝓘Ω gives
𝓘ė_Ω = −K_R e_R − K_Ω e_Ω, the error dynamics of Lee et al.

u_f is clipped to [0, max_thrust_n] (it is negative while z_B points below the horizon of
F_d, e.g. during recovery from near-inverted attitudes). Ω_d and Ω̇_d are optional
feed-forwards (default zero, as the Crazyflie does without a jerk-level setpoint).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aerial_manipulator.checks import finite_array, finite_scalar, positive_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import GRAVITY_M_S2


def _zeros3() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class GeometricSetpoint:
    """Desired x_d (m), v_d (m/s), ẍ_d (m/s²) in the world frame, yaw ψ_d (rad), and the
    optional body-frame Ω_d (rad/s) and Ω̇_d (rad/s²) of the desired attitude."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    omega_d: np.ndarray = field(default_factory=_zeros3)
    omega_dot_d: np.ndarray = field(default_factory=_zeros3)


@dataclass(frozen=True)
class VehicleState:
    """Position (m) and velocity (m/s) in the world frame, R (body→world), Ω (rad/s, body)."""

    position: np.ndarray
    velocity: np.ndarray
    R: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class GeometricGains:
    """Diagonal gains: k_x N/m, k_v N·s/m, k_r N·m/rad, k_omega N·m·s/rad, each (3,)."""

    k_x: np.ndarray
    k_v: np.ndarray
    k_r: np.ndarray
    k_omega: np.ndarray


_FIELDS = (('setpoint.position', 'position', (3,)), ('setpoint.velocity', 'velocity', (3,)),
           ('setpoint.acceleration', 'acceleration', (3,)), ('setpoint.omega_d', 'omega_d', (3,)),
           ('setpoint.omega_dot_d', 'omega_dot_d', (3,)))
_STATE_FIELDS = (('state.position', 'position', (3,)), ('state.velocity', 'velocity', (3,)),
                 ('state.R', 'R', (3, 3)), ('state.omega', 'omega', (3,)))


def _checked(setpoint: GeometricSetpoint, state: VehicleState) -> list[np.ndarray]:
    """The nine arrays of a setpoint and a state as floats, shape- and finiteness-checked
    (one isfinite over all of them; the slow, named check only to report a failure)."""
    named = [(key, getattr(setpoint, attr), shape) for key, attr, shape in _FIELDS]
    named += [(key, getattr(state, attr), shape) for key, attr, shape in _STATE_FIELDS]
    try:
        arrays = [np.asarray(v, dtype=float) for _, v, _ in named]
        ok = all(a.shape == s for a, (_, _, s) in zip(arrays, named))
        ok = ok and bool(np.isfinite(np.concatenate([a.ravel() for a in arrays])).all())
    except (TypeError, ValueError):
        ok = False
    if not ok:
        arrays = [finite_array(key, v, shape) for key, v, shape in named]
    return arrays


def desired_rotation(force_w: np.ndarray, yaw: float) -> np.ndarray:
    """R_d = [x_Bd y_Bd z_Bd] with z_Bd along ``force_w`` and x_Bd in the plane of yaw ψ_d."""
    norm = math.sqrt(float(force_w @ force_w))
    if norm < 1e-9:
        raise InputError('the desired force F_d is zero: no thrust direction defined')
    z_b = force_w / norm
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_b = _cross(z_b, x_c)
    n_y = math.sqrt(float(y_b @ y_b))
    if n_y < 1e-9:
        raise InputError('F_d is horizontal along the yaw direction: heading undefined')
    y_b /= n_y
    return np.array([_cross(y_b, z_b), y_b, z_b]).T


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _cross(a, b) -> np.ndarray:
    """a × b of two 3-vectors (np.cross costs ~10 µs a call at this size)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


class GeometricController:
    """Lee SE(3) controller (module doc). Call :meth:`update` at ``geometric.rate_hz``.

    Parameters
    ----------
    gains : GeometricGains
    mass_kg : float
        m, kg.
    inertia : (3, 3) array_like
        𝓘, body frame, kg·m².
    max_thrust_n : float
        Upper clip of u_f, N.
    """

    def __init__(self, gains: GeometricGains, *, mass_kg: float, inertia,
                 max_thrust_n: float, gravity_m_s2: float = GRAVITY_M_S2) -> None:
        self.gains = gains
        self.mass_kg = positive_scalar('mass_kg', mass_kg)
        self.inertia = finite_array('inertia', inertia, (3, 3))
        self.max_thrust_n = positive_scalar('max_thrust_n', max_thrust_n)
        self.gravity = positive_scalar('gravity_m_s2', gravity_m_s2)
        self.e_r = np.zeros(3)
        self.e_omega = np.zeros(3)
        self.R_d = np.eye(3)

    @classmethod
    def from_config(cls, cfg, mass_kg: float | None = None,
                    inertia=None) -> 'GeometricController':
        """Gains from ``cfg.geometric``, rescaled for the modelled payload (K_x, K_v by mass,
        K_R by design inertia, K_Ω kept: :func:`~aerial_manipulator.control.sizing.
        modelled_payload_scale`; unchanged without one); m default ``cfg.total_mass_kg``,
        𝓘 default the airframe's; thrust limit the four rotors at full speed."""
        from aerial_manipulator.control.sizing import modelled_payload_scale
        g = cfg.geometric
        m_ratio, j_ratio = modelled_payload_scale(cfg)
        gains = GeometricGains(*(np.array(v, dtype=float) * k for v, k in (
            (g.k_x_n_per_m, m_ratio), (g.k_v_n_s_per_m, m_ratio),
            (g.k_r_nm_per_rad, j_ratio), (g.k_omega_nm_s_per_rad, 1.0))))
        return cls(gains, mass_kg=cfg.total_mass_kg if mass_kg is None else mass_kg,
                   inertia=cfg.quadrotor.inertia_kg_m2.matrix() if inertia is None else inertia,
                   max_thrust_n=4.0 * cfg.quadrotor.max_rotor_thrust_n)

    def reset(self) -> None:
        """Stateless law: clears only the diagnostics (e_R, e_Ω, R_d)."""
        self.e_r = np.zeros(3)
        self.e_omega = np.zeros(3)
        self.R_d = np.eye(3)

    def update(self, setpoint: GeometricSetpoint, state: VehicleState) -> tuple[float, np.ndarray]:
        """Thrust u_f (N) and body moment u_m (3,) (N·m) for one step (module doc).

        Afterwards ``e_r``, ``e_omega`` (rad, rad/s) and ``R_d`` hold this step's errors.
        """
        x_d, v_d, a_d, w_d, wdot_d, x, v, R, w = _checked(setpoint, state)
        yaw = finite_scalar('setpoint.yaw', setpoint.yaw)
        g = self.gains
        force = g.k_x * (x_d - x) + g.k_v * (v_d - v) + self.mass_kg * a_d
        force[2] += self.mass_kg * self.gravity
        thrust = min(max(float(force @ R[:, 2]), 0.0), self.max_thrust_n)
        R_d = desired_rotation(force, yaw)
        rt_rd = R.T @ R_d
        self.e_r = 0.5 * _vee(rt_rd.T - rt_rd)          # ½ (R_dᵀR − RᵀR_d)^∨
        w_d_body = rt_rd @ w_d
        self.e_omega = w - w_d_body
        self.R_d = R_d
        I = self.inertia
        moment = (-g.k_r * self.e_r - g.k_omega * self.e_omega + _cross(w, I @ w)
                  - I @ (_cross(w, w_d_body) - rt_rd @ wdot_d))
        return thrust, moment

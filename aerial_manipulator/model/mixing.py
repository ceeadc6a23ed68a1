"""Motor mixing of thesis 2.1.4: squared rotor speeds ↔ thrust and body moments.

Rotor layout (X configuration, body frame ``base_link``: x forward, y left, z up), each rotor
at distance L from the centre on a diagonal:

====  ===========  ==================================  ================================
 i     position     (x_i, y_i)                          drag-torque sign s_i on the body
====  ===========  ==================================  ================================
 M1    front-right  ( L/√2, −L/√2)                      −1 (spins counter-clockwise, top)
 M2    back-right   (−L/√2, −L/√2)                      +1 (clockwise)
 M3    back-left    (−L/√2,  L/√2)                      −1 (counter-clockwise)
 M4    front-left   ( L/√2,  L/√2)                      +1 (clockwise)
====  ===========  ==================================  ================================

Rotor i gives thrust ``f_i = k_F u_i`` along +z_B and a drag reaction ``s_i k_Q u_i`` about
+z_B, where ``u_i = ω_i²`` (rad²/s²). The moment of thrust about the centre is
``r_i × f_i e_z = (y_i f_i, −x_i f_i, 0)``, hence (derived; the yaw signs s_i are those of the
printed inverse, which is right)

.. math::
    \\begin{bmatrix} u_f \\\\ u_φ \\\\ u_θ \\\\ u_ψ \\end{bmatrix} =
    \\begin{bmatrix} k_F & k_F & k_F & k_F \\\\
    -a & -a & a & a \\\\
    -a & a & a & -a \\\\
    -k_Q & k_Q & -k_Q & k_Q \\end{bmatrix}
    \\begin{bmatrix} u_1 \\\\ u_2 \\\\ u_3 \\\\ u_4 \\end{bmatrix},
    \\qquad a = \\frac{k_F L}{\\sqrt 2}

The thesis prints this matrix with a first row of only three k_F and the row label u_θ twice
(five rows on the left, four on the right); the inverse printed below it,
``u_i = ¼ (u_f/k_F ∓ √2 u_φ/(k_F L) ∓ √2 u_θ/(k_F L) ∓ u_ψ/k_Q)``, is exactly the inverse
of the matrix above (``test_model_mixing`` checks forward∘inverse = identity).

Saturation policy of :meth:`Mixer.allocate`
-------------------------------------------
Each u_i must lie in ``[ω_min², ω_max²]``. The unconstrained solution splits into a collective
part (thrust), a roll/pitch part and a yaw part, ``u = u_T + u_RP + u_Y``. Priorities:

1. **thrust** is clipped to what four rotors can give, ``[4 k_F ω_min², 4 k_F ω_max²]``, and
   then kept;
2. **roll and pitch** are kept as long as ``u_T + u_RP`` fits, otherwise scaled together by the
   largest factor in [0, 1] that fits (the direction of the tilt moment is preserved);
3. **yaw** is scaled last, by the largest factor in [0, 1] that still fits: yaw is sacrificed
   first, since it is the weakest axis and the least critical for staying upright.

The result is finally clipped to the limits (a no-op up to rounding) and the wrench actually
produced is returned with it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import finite_array, positive_scalar
from aerial_manipulator.errors import InputError

_SQRT2 = math.sqrt(2.0)
#: Yaw drag sign of each rotor on the body (M1..M4), as in the thesis' inverse.
YAW_SIGNS = (-1.0, 1.0, -1.0, 1.0)
#: Rotor positions in units of L/√2: (x, y), body frame, M1..M4.
ROTOR_XY = ((1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0))


@dataclass(frozen=True)
class MixerParams:
    """k_F (N per rad²/s²), k_Q (N·m per rad²/s²), arm L (m), rotor speed limits (rad/s)."""

    thrust_coefficient: float
    torque_coefficient: float
    arm_length_m: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float


def forward_matrix(k_f: float, k_q: float, arm_length_m: float) -> np.ndarray:
    """The 4×4 map from u_sq (rad²/s², M1..M4) to [u_f N, u_φ, u_θ, u_ψ N·m], derived above."""
    a = k_f * arm_length_m / _SQRT2
    rows = [[k_f] * 4, [], [], []]
    for (x, y), s in zip(ROTOR_XY, YAW_SIGNS):
        rows[1].append(a * y)        # roll  = Σ y_i f_i
        rows[2].append(-a * x)       # pitch = −Σ x_i f_i
        rows[3].append(s * k_q)      # yaw   = Σ s_i k_Q u_i
    return np.array(rows)


def inverse_matrix(k_f: float, k_q: float, arm_length_m: float) -> np.ndarray:
    """The thesis' printed inverse (2.1.4): wrench → u_sq, closed form."""
    c = _SQRT2 / (k_f * arm_length_m)
    f, q = 1.0 / k_f, 1.0 / k_q
    return 0.25 * np.array([
        [f, -c, -c, -q],
        [f, -c, c, q],
        [f, c, c, -q],
        [f, c, -c, q],
    ])


class Mixer:
    """Thrust/moment ↔ squared rotor speed mixing for the X quadrotor (thesis 2.1.4)."""

    def __init__(self, params: MixerParams) -> None:
        self.params = params
        k_f = positive_scalar('thrust_coefficient', params.thrust_coefficient)
        k_q = positive_scalar('torque_coefficient', params.torque_coefficient)
        arm = positive_scalar('arm_length_m', params.arm_length_m)
        lo, hi = params.rotor_speed_min_rad_s, params.rotor_speed_max_rad_s
        if not 0.0 <= lo < hi:
            raise InputError(f'rotor speed limits must satisfy 0 <= min < max, got {lo}, {hi}')
        self.forward_matrix = forward_matrix(k_f, k_q, arm)
        self.inverse_matrix = inverse_matrix(k_f, k_q, arm)
        self.u_min = lo * lo
        self.u_max = hi * hi
        self._k_f = k_f
        self._thrust_min = 4.0 * k_f * self.u_min
        self._thrust_max = 4.0 * k_f * self.u_max
        self._inv_cols = tuple(tuple(c) for c in self.inverse_matrix.T.tolist())
        self._fwd_rows = tuple(tuple(r) for r in self.forward_matrix.tolist())

    @classmethod
    def from_config(cls, cfg) -> 'Mixer':
        """From a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        q = cfg.quadrotor
        return cls(MixerParams(q.thrust_coefficient_n_per_rad2_s2,
                               q.torque_coefficient_nm_per_rad2_s2, q.arm_length_m,
                               q.rotor_speed_min_rad_s, q.rotor_speed_max_rad_s))

    def forward(self, u_sq) -> np.ndarray:
        """Wrench [u_f N, u_φ, u_θ, u_ψ N·m] (body frame) from u_sq (4,), rad²/s², M1..M4."""
        return self.forward_matrix @ finite_array('u_sq', u_sq, (4,))

    def inverse(self, wrench) -> np.ndarray:
        """Unconstrained u_sq (4,), rad²/s², for a wrench [u_f N, u_φ, u_θ, u_ψ N·m]."""
        return self.inverse_matrix @ finite_array('wrench', wrench, (4,))

    def allocate(self, wrench) -> tuple[np.ndarray, np.ndarray]:
        """u_sq within the motor limits and the wrench it achieves (policy in the module doc).

        Parameters
        ----------
        wrench : (4,) array_like
            Requested [u_f N, u_φ, u_θ, u_ψ N·m], body frame.

        Returns
        -------
        u_sq : ndarray (4,)
            Squared rotor speeds, rad²/s², each in ``[ω_min², ω_max²]``.
        achieved : ndarray (4,)
            ``forward(u_sq)``: [u_f N, u_φ, u_θ, u_ψ N·m].
        """
        w = finite_array('wrench', wrench, (4,)).tolist()
        u, achieved = self.allocate_unchecked(w[0], w[1], w[2], w[3])
        return np.array(u), np.array(achieved)

    def allocate_unchecked(self, thrust_n: float, roll_nm: float, pitch_nm: float,
                           yaw_nm: float) -> tuple[list[float], tuple[float, ...]]:
        """:meth:`allocate` on plain floats, without the input checks (the firmware's 500 Hz
        path, whose inputs are finite by construction).

        Returns
        -------
        u_sq : list of 4 float
            Squared rotor speeds, rad²/s², M1..M4, each in ``[ω_min², ω_max²]``.
        achieved : tuple of 4 float
            [u_f N, u_φ, u_θ, u_ψ N·m] that ``u_sq`` produces (:meth:`forward`).
        """
        lo, hi = self.u_min, self.u_max
        thrust = min(max(thrust_n, self._thrust_min), self._thrust_max)
        (t1, t2, t3, t4), (r1, r2, r3, r4), (p1, p2, p3, p4), (y1, y2, y3, y4) = self._inv_cols
        base = (t1 * thrust, t2 * thrust, t3 * thrust, t4 * thrust)            # u_T
        delta = (r1 * roll_nm + p1 * pitch_nm, r2 * roll_nm + p2 * pitch_nm,
                 r3 * roll_nm + p3 * pitch_nm, r4 * roll_nm + p4 * pitch_nm)  # u_RP
        base = _add_fitted(base, delta, lo, hi)
        delta = (y1 * yaw_nm, y2 * yaw_nm, y3 * yaw_nm, y4 * yaw_nm)            # u_Y
        u1, u2, u3, u4 = _add_fitted(base, delta, lo, hi)
        u = [lo if u1 < lo else (hi if u1 > hi else u1), lo if u2 < lo else (hi if u2 > hi else u2),
             lo if u3 < lo else (hi if u3 > hi else u3), lo if u4 < lo else (hi if u4 > hi else u4)]
        u1, u2, u3, u4 = u
        f, r, p, y = self._fwd_rows
        return u, (f[0] * u1 + f[1] * u2 + f[2] * u3 + f[3] * u4,
                   r[0] * u1 + r[1] * u2 + r[2] * u3 + r[3] * u4,
                   p[0] * u1 + p[1] * u2 + p[2] * u3 + p[3] * u4,
                   y[0] * u1 + y[1] * u2 + y[2] * u3 + y[3] * u4)


def _add_fitted(base: tuple, delta: tuple, lo: float, hi: float) -> tuple:
    """``base + s·delta`` with the largest s in [0, 1] that keeps every entry in [lo, hi]."""
    b1, b2, b3, b4 = base
    d1, d2, d3, d4 = delta
    x1, x2, x3, x4 = b1 + d1, b2 + d2, b3 + d3, b4 + d4
    if lo <= x1 <= hi and lo <= x2 <= hi and lo <= x3 <= hi and lo <= x4 <= hi:
        return x1, x2, x3, x4          # s = 1 (b + 1.0·d is b + d exactly)
    s = _fit_scale(base, delta, lo, hi)
    return b1 + s * d1, b2 + s * d2, b3 + s * d3, b4 + s * d4


def _fit_scale(base: list[float], delta: list[float], lo: float, hi: float) -> float:
    """Largest s in [0, 1] with lo ≤ base + s·delta ≤ hi (base assumed inside)."""
    s = 1.0
    for b, d in zip(base, delta):
        x = b + d
        if x > hi:
            if d > 0.0:
                s = min(s, max(0.0, (hi - b) / d))
        elif x < lo and d < 0.0:
            s = min(s, max(0.0, (lo - b) / d))
    return s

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
        self._inv_rows = tuple(tuple(r) for r in self.inverse_matrix.tolist())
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
        u_t, u_rp, u_y = [], [], []
        for c0, c1, c2, c3 in self._inv_rows:
            u_t.append(c0 * thrust)
            u_rp.append(c1 * roll_nm + c2 * pitch_nm)
            u_y.append(c3 * yaw_nm)
        s_rp = self._fit_scale(u_t, u_rp)
        base = [b + s_rp * d for b, d in zip(u_t, u_rp)]
        s_y = self._fit_scale(base, u_y)
        u = []
        for b, d in zip(base, u_y):
            v = b + s_y * d
            u.append(lo if v < lo else (hi if v > hi else v))
        u1, u2, u3, u4 = u
        achieved = tuple(f1 * u1 + f2 * u2 + f3 * u3 + f4 * u4
                         for f1, f2, f3, f4 in self._fwd_rows)
        return u, achieved

    def _fit_scale(self, base: list[float], delta: list[float]) -> float:
        """Largest s in [0, 1] with u_min ≤ base + s·delta ≤ u_max (base assumed inside)."""
        s = 1.0
        lo, hi = self.u_min, self.u_max
        for b, d in zip(base, delta):
            if d > 0.0 and b + d > hi:
                s = min(s, max(0.0, (hi - b) / d))
            elif d < 0.0 and b + d < lo:
                s = min(s, max(0.0, (lo - b) / d))
        return s

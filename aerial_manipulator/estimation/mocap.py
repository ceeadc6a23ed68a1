"""Motion-capture pose checks and velocity estimation (ROS-free).

The room's Vicon streams the airframe pose at ~240 Hz: position (m, ``world``, z up) and
attitude as a quaternion (x, y, z, w), body→world. Every pose is checked before use:

* finite values; quaternion norm — within ``quaternion_tolerance`` of 1 it is normalised,
  further off (or zero) it is rejected;
* stamps strictly increasing (duplicates and backward steps rejected);
* a jump further than ``max_speed_m_s · dt + 6 σ_p`` from the last accepted position, or a
  rotation faster than ``max_rate_rad_s``, is an outlier (marker swap, ghost object).

Velocity: a constant-velocity Kalman filter per axis
----------------------------------------------------
A finite difference of 240 Hz positions divides sub-millimetre noise by a 4 ms step
(σ_v ≈ √2 σ_p / dt, ~0.17 m/s for σ_p = 0.5 mm) and turns every stamp jitter or dropped frame
into a velocity spike. The filter instead models each axis as :math:`\\dot p = v`,
:math:`\\dot v = w` with white acceleration :math:`w` of spectral density :math:`q`
(m²/s³), discretised over the *actual* stamp interval:

.. math:: F = \\begin{bmatrix} 1 & Δt \\\\ 0 & 1 \\end{bmatrix}, \\quad
          Q = q \\begin{bmatrix} Δt^3/3 & Δt^2/2 \\\\ Δt^2/2 & Δt \\end{bmatrix}, \\quad
          R = σ_p^2

so jittered and missing frames are handled exactly, and the covariance it reports is a
principled one: it grows as :math:`q Δt^3/3` in position and :math:`q Δt` in velocity while
no pose arrives. Its velocity bandwidth is :math:`(q/σ_p^2)^{1/4}` rad/s: 25 rad/s with the
defaults (σ_p = 0.5 mm, q = 0.1 m²/s³), ten times the 100 Hz position loop's, for a
steady-state σ_v of 3.5 cm/s (the discrete Riccati solution; a finite difference: 17 cm/s).
The three axes share one 2×2 covariance (same noise, same update times).

Dropouts: with no pose for ``stale_after_s`` the estimate is flagged stale and
:meth:`MocapFilter.predict` reports the held pose with the covariance propagated to the
query time; after ``reset_after_s`` without a pose the filter restarts on the next one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from aerial_manipulator.checks import finite_scalar

# Orientation is passed through (Vicon's is already precise); while stale its variance grows
# as if the attitude random-walked at this rate, rad/s.
ORIENTATION_DRIFT_RAD_S = 1.0


@dataclass(frozen=True)
class MocapFilterParams:
    """Checks and Kalman-filter noise. Units in the names."""

    position_noise_m: float = 5.0e-4          # σ_p of one Vicon position sample
    orientation_noise_rad: float = 5.0e-3     # σ of one Vicon attitude sample (reported)
    accel_noise_density_m2_s3: float = 0.1    # q, white-acceleration spectral density
    quaternion_tolerance: float = 0.05        # | |q| − 1 | above this: rejected
    max_speed_m_s: float = 10.0               # faster implied motion: outlier
    max_rate_rad_s: float = 40.0              # faster implied rotation: outlier
    stale_after_s: float = 0.1                # no pose for this long: stale
    reset_after_s: float = 1.0                # no pose for this long: restart on the next


class MocapRejection(NamedTuple):
    """Why a pose was refused: ``reason`` code (see :mod:`aerial_manipulator.runtime.convert`)
    and a text."""

    reason: str
    detail: str


class MocapEstimate(NamedTuple):
    """Filtered state at time ``t`` (s).

    position (3,) m and velocity (3,) m/s in ``world``; quaternion (4,) (x, y, z, w)
    body→world; ``position_var`` / ``velocity_var`` / ``cross_var`` the per-axis covariance
    (m², m²/s², m²/s); ``orientation_var`` rad²; ``stale`` and ``age_s`` since the last pose.
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    position_var: float
    velocity_var: float
    cross_var: float
    orientation_var: float
    stale: bool
    age_s: float


def _rotation_angle(q1, q2) -> float:
    """Angle (rad) of the rotation between two unit quaternions (sign-invariant)."""
    d = min(1.0, abs(q1[0] * q2[0] + q1[1] * q2[1] + q1[2] * q2[2] + q1[3] * q2[3]))
    return 2.0 * math.acos(d)


def _floats(values, n: int) -> tuple[float, ...] | None:
    """``values`` as n floats, or None if it is not n numbers."""
    try:
        out = tuple(float(v) for v in np.asarray(values, dtype=float).reshape(n))
    except (TypeError, ValueError):
        return None
    return out


class MocapFilter:
    """Pose checks + constant-velocity Kalman filter over a mocap stream (see module doc).

    The state is kept in Python floats — position and velocity per axis, one 2×2 covariance
    (p_pp, p_pv, p_vv) for all three — not numpy arrays: on arrays this small numpy's per-call overhead, not the arithmetic,
    is the cost of a 240 Hz update.
    """

    def __init__(self, params: MocapFilterParams = MocapFilterParams()) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next valid pose initialises the filter."""
        self._t: float | None = None          # time of the last accepted pose, s
        self._p = [0.0, 0.0, 0.0]             # position per axis, m
        self._v = [0.0, 0.0, 0.0]             # velocity per axis, m/s
        self._P = (0.0, 0.0, 0.0)             # (p_pp, p_pv, p_vv), shared by the axes
        self._q = (0.0, 0.0, 0.0, 1.0)

    @property
    def initialised(self) -> bool:
        return self._t is not None

    def check(self, t: float, position, quaternion) -> MocapRejection | tuple:
        """Validate one pose; return the rejection or ``(t, position, unit quaternion)``
        (tuples of floats)."""
        t = finite_scalar('t', t)
        p = _floats(position, 3)
        q = _floats(quaternion, 4)
        if p is None or q is None:
            return MocapRejection('invalid', f'position must be 3 numbers and quaternion 4, '
                                             f'got {position!r}, {quaternion!r}')
        if not all(map(math.isfinite, p + q)):
            return MocapRejection('non_finite', f'position {list(np.ravel(position))}, '
                                                f'quaternion {list(np.ravel(quaternion))}')
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if n < 1e-9:
            return MocapRejection('quat_zero', 'zero quaternion')
        if abs(n - 1.0) > self.params.quaternion_tolerance:
            return MocapRejection('quat_not_unit', f'|q| = {n:.6g}')
        q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        if self._t is not None:
            if t == self._t:
                return MocapRejection('stamp_duplicate', f'stamp {t!r} s seen already')
            if t < self._t:
                return MocapRejection('stamp_backwards', f'{self._t - t:.6f} s backwards')
            if t - self._t <= self.params.reset_after_s:
                jump = self._jump(t, p, q)
                if jump is not None:
                    return jump
        return t, p, q

    def _jump(self, t: float, p: tuple, q: tuple) -> MocapRejection | None:
        dt = t - self._t
        dist = math.dist(p, self._p)
        allowed = self.params.max_speed_m_s * dt + 6.0 * self.params.position_noise_m
        if dist > allowed:
            return MocapRejection('outlier_jump', f'{dist:.3f} m in {dt:.4f} s')
        ang = _rotation_angle(self._q, q)
        if ang > self.params.max_rate_rad_s * dt + 6.0 * self.params.orientation_noise_rad:
            return MocapRejection('outlier_jump', f'{ang:.3f} rad in {dt:.4f} s')
        return None

    def update(self, t: float, position, quaternion) -> MocapEstimate | MocapRejection:
        """Check and fuse one pose at time ``t`` (s); position m (world), quaternion (x, y, z, w).

        Returns the new estimate, or a :class:`MocapRejection` (the filter is unchanged).
        """
        checked = self.check(t, position, quaternion)
        if isinstance(checked, MocapRejection):
            return checked
        t, p, q = checked
        if self._t is None or t - self._t > self.params.reset_after_s:
            self._initialise(p)
        else:
            self._predict(t - self._t)
            self._correct(p)
        self._t, self._q = t, q
        return self._estimate(t, self._P)

    def predict(self, t: float) -> MocapEstimate | None:
        """Estimate at ``t`` ≥ the last pose without a new one: position and attitude held,
        covariance propagated (grown) to ``t``. None before the first pose."""
        if self._t is None:
            return None
        dt = max(0.0, finite_scalar('t', t) - self._t)
        return self._estimate(t, self._propagated(dt))

    # ------------------------------------------------------------------ Kalman filter
    def _initialise(self, p: tuple) -> None:
        """Position from the pose, velocity unknown: σ_v = max speed."""
        self._p, self._v = list(p), [0.0, 0.0, 0.0]
        self._P = (self.params.position_noise_m ** 2, 0.0, self.params.max_speed_m_s ** 2)

    def _propagated(self, dt: float) -> tuple[float, float, float]:
        """F P Fᵀ + Q over dt, F = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]]:
        p_pp + 2 dt p_pv + dt² p_vv + q dt³/3, p_pv + dt p_vv + q dt²/2, p_vv + q dt."""
        a, b, c = self._P
        q = self.params.accel_noise_density_m2_s3
        return (a + dt * (2.0 * b + dt * c) + q * dt ** 3 / 3.0,
                b + dt * c + q * dt * dt / 2.0,
                c + q * dt)

    def _predict(self, dt: float) -> None:
        self._p = [p + dt * v for p, v in zip(self._p, self._v)]
        self._P = self._propagated(dt)

    def _correct(self, p: tuple) -> None:
        """Measurement of position, R = σ_p²: S = p_pp + R, K = (p_pp, p_pv) / S;
        x += K (z − p) per axis; P −= K Kᵀ S (symmetric by construction)."""
        a, b, c = self._P
        s = a + self.params.position_noise_m ** 2
        k0, k1 = a / s, b / s
        for i in range(3):
            e = p[i] - self._p[i]
            self._p[i] += k0 * e
            self._v[i] += k1 * e
        self._P = (a - k0 * k0 * s, b - k0 * k1 * s, c - k1 * k1 * s)

    def _estimate(self, t: float, P: tuple[float, float, float]) -> MocapEstimate:
        age = t - self._t
        o_var = self.params.orientation_noise_rad ** 2 + (ORIENTATION_DRIFT_RAD_S * age) ** 2
        return MocapEstimate(t, np.array(self._p), np.array(self._v), np.array(self._q),
                             P[0], P[2], P[1], o_var, age > self.params.stale_after_s, age)

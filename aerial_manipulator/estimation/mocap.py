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


def _rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle (rad) of the rotation between two unit quaternions (sign-invariant)."""
    d = min(1.0, abs(float(np.dot(q1, q2))))
    return 2.0 * math.acos(d)


class MocapFilter:
    """Pose checks + constant-velocity Kalman filter over a mocap stream (see module doc)."""

    def __init__(self, params: MocapFilterParams = MocapFilterParams()) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next valid pose initialises the filter."""
        self._t: float | None = None          # time of the last accepted pose, s
        self._x = np.zeros((2, 3))            # rows: position, velocity; columns: x, y, z
        self._P = np.zeros((2, 2))
        self._q = np.array([0.0, 0.0, 0.0, 1.0])

    @property
    def initialised(self) -> bool:
        return self._t is not None

    def check(self, t: float, position, quaternion) -> MocapRejection | tuple:
        """Validate one pose; return the rejection or ``(t, position, unit quaternion)``."""
        t = finite_scalar('t', t)
        p = np.asarray(position, dtype=float).reshape(3)
        q = np.asarray(quaternion, dtype=float).reshape(4)
        if np.count_nonzero(np.isfinite(p)) + np.count_nonzero(np.isfinite(q)) != 7:
            return MocapRejection('non_finite', f'position {p.tolist()}, quaternion {q.tolist()}')
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            return MocapRejection('quat_zero', 'zero quaternion')
        if abs(n - 1.0) > self.params.quaternion_tolerance:
            return MocapRejection('quat_not_unit', f'|q| = {n:.6g}')
        q = q / n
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

    def _jump(self, t: float, p: np.ndarray, q: np.ndarray) -> MocapRejection | None:
        dt = t - self._t
        dist = float(np.linalg.norm(p - self._x[0]))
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
        return self._estimate(t, self._x, self._P)

    def predict(self, t: float) -> MocapEstimate | None:
        """Estimate at ``t`` ≥ the last pose without a new one: position and attitude held,
        covariance propagated (grown) to ``t``. None before the first pose."""
        if self._t is None:
            return None
        dt = max(0.0, finite_scalar('t', t) - self._t)
        F, Q = self._transition(dt)
        P = F @ self._P @ F.T + Q
        return self._estimate(t, self._x, P)

    # ------------------------------------------------------------------ Kalman filter
    def _initialise(self, p: np.ndarray) -> None:
        """Position from the pose, velocity unknown: σ_v = max speed."""
        self._x = np.vstack([p, np.zeros(3)])
        self._P = np.diag([self.params.position_noise_m ** 2, self.params.max_speed_m_s ** 2])

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        q = self.params.accel_noise_density_m2_s3
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        return F, Q

    def _predict(self, dt: float) -> None:
        F, Q = self._transition(dt)
        self._x = F @ self._x
        self._P = F @ self._P @ F.T + Q

    def _correct(self, p: np.ndarray) -> None:
        S = self._P[0, 0] + self.params.position_noise_m ** 2
        K = self._P[:, 0] / S                       # (2,)
        self._x = self._x + np.outer(K, p - self._x[0])
        self._P = self._P - np.outer(K, K) * S
        self._P = 0.5 * (self._P + self._P.T)

    def _estimate(self, t: float, x: np.ndarray, P: np.ndarray) -> MocapEstimate:
        age = t - self._t
        o_var = self.params.orientation_noise_rad ** 2 + (ORIENTATION_DRIFT_RAD_S * age) ** 2
        return MocapEstimate(t, x[0].copy(), x[1].copy(), self._q.copy(), float(P[0, 0]),
                             float(P[1, 1]), float(P[0, 1]), o_var,
                             age > self.params.stale_after_s, age)

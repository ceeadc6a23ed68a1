"""What ``mocap_source`` does to a motion-capture frame before it becomes a ROS pose (ROS-free).

* Axis conventions. ``z_up`` (Vicon, Qualisys, OptiTrack set to z-up, the mock): the system's
  frame is ``world`` as it is. ``y_up`` (OptiTrack Motive's default, x right, y up, z toward
  the viewer, right-handed): world = C · system with C = R_x(+90°), which maps
  (x, y, z) → (x, −z, y); the body's local axes were defined in the same y-up convention, so
  the attitude becomes R' = C R Cᵀ, i.e. q' = c ⊗ q ⊗ c⁻¹ with c = (sin 45°, 0, 0, cos 45°).
* Quaternion order: libmotioncapture gives (w, x, y, z) components; out goes ROS order
  (x, y, z, w), normalised. A zero or non-finite quaternion or position (an occluded body
  on some systems) is refused with the reason.
* Body names: each becomes a ROS namespace, ``/<body>/mocap/pose``, so it must be a valid
  ROS name token (a letter, then letters, digits, underscores).
* Reconnect delays: :class:`Backoff` doubles from ``initial_s`` up to ``max_s``.
"""
from __future__ import annotations

import math
import re

import numpy as np

from aerial_manipulator.errors import ConfigError, InputError

AXES = ('z_up', 'y_up')
_S = math.sqrt(0.5)
_C_XYZW = np.array([_S, 0.0, 0.0, _S])          # R_x(+90°), (x, y, z, w)
_C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of two (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def to_world(position, quat_wxyz, axes: str) -> tuple[np.ndarray, np.ndarray]:
    """(position m in ``world``, quaternion (x, y, z, w) body→world) of one rigid body.

    Raises InputError for a non-finite position or a zero / non-finite quaternion."""
    p = np.asarray(position, dtype=float).reshape(3)
    w, x, y, z = (float(v) for v in quat_wxyz)
    q = np.array([x, y, z, w])
    n = float(np.linalg.norm(q))
    if not np.all(np.isfinite(p)):
        raise InputError(f'position not finite: {p.tolist()}')
    if not math.isfinite(n) or n < 1e-6:
        raise InputError(f'quaternion (w, x, y, z) = {(w, x, y, z)} is zero or not finite')
    q = q / n
    if axes == 'z_up':
        return p, q
    if axes == 'y_up':
        c_inv = _C_XYZW * np.array([-1.0, -1.0, -1.0, 1.0])
        return _C @ p, _qmul(_qmul(_C_XYZW, q), c_inv)
    raise ConfigError(f'axes: must be one of {list(AXES)}, got {axes!r}')


def parse_bodies(text: str) -> frozenset[str]:
    """The body filter: names separated by commas or spaces; empty = every body."""
    names = frozenset(n for n in re.split(r'[,\s]+', text.strip()) if n)
    for n in names:
        if not _NAME.match(n):
            raise ConfigError(f'bodies: {n!r} is not a valid ROS name (a letter, then letters, '
                              'digits or underscores)')
    return names


def body_problem(name: str) -> str | None:
    """Why a body's name cannot be a namespace, or None."""
    if _NAME.match(name):
        return None
    return f'rigid body {name!r} is not a valid ROS name, not published'


class Backoff:
    """Reconnect delays: ``initial_s``, doubled after every failure up to ``max_s``; reset."""

    def __init__(self, initial_s: float, max_s: float) -> None:
        if not 0.0 < initial_s <= max_s:
            raise ConfigError(f'backoff: need 0 < initial ({initial_s}) <= max ({max_s})')
        self.initial_s, self.max_s = initial_s, max_s
        self._next = initial_s

    def next(self) -> float:
        """The delay before the next attempt, s (and double the one after)."""
        d = self._next
        self._next = min(2.0 * d, self.max_s)
        return d

    def reset(self) -> None:
        self._next = self.initial_s

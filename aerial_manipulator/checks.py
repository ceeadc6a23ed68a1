"""Boundary checks shared by the ROS-free core: shapes and finiteness, named in the error."""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.errors import InputError


def finite_scalar(name: str, value: float) -> float:
    """Return ``value`` as float, or raise InputError naming ``name`` if it is not finite."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be a real number, got {value!r}') from exc
    if not math.isfinite(v):
        raise InputError(f'{name} must be finite, got {v!r}')
    return v


def finite_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a float array of ``shape``, or raise InputError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be numeric with shape {shape}, got {value!r}') from exc
    if arr.shape != shape:
        raise InputError(f'{name} must have shape {shape}, got {arr.shape}')
    if np.count_nonzero(np.isfinite(arr)) != arr.size:   # np.all's Python layers cost 3x
        raise InputError(f'{name} must be finite, got {arr.tolist()}')
    return arr


def positive_scalar(name: str, value: float) -> float:
    """Return ``value`` as a finite float > 0, or raise InputError naming ``name``."""
    v = finite_scalar(name, value)
    if v <= 0.0:
        raise InputError(f'{name} must be > 0, got {v!r}')
    return v

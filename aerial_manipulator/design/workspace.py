"""Workspace of the arm with globally defined joint angles (thesis 4.2, fig. 4.4).

Angles, frames and signs are those of :mod:`aerial_manipulator.model.manipulator`: α (link 1)
and β (link 2) from the downward vertical, positive about +y (backward); the tip is
``(x, z) = l_a u(α) + l_b u(β)`` from A with ``u(a) = (−sin a, −cos a)``. The vehicle hovers
level (θ = 0), so the inertial angles equal the body-relative servo angles and the joint
limits of the config apply to α and β directly:

    α ∈ [α_lo, α_hi],  β ∈ [β_lo, β_hi],  |β − α| ≤ δ_max   (the feasible set F)

Method
------
The thesis bounds the region "using sweeps of limit configurations for each joint": hold one
constraint of F at its limit and sweep the other angle. :func:`limit_sweeps` gives exactly
those curves (the images of the edges of F, plus the stretched arm β = α, which is where the
map folds). Which pieces of them bound the workspace follows from the polar form of the
forward kinematics. With δ = β − α = s·d (s = ±1, the two elbow branches, d = |δ|),

.. math:: r(d) = \\sqrt{l_a^2 + l_b^2 + 2 l_a l_b \\cos d}, \\qquad
          φ = α + s\\,ψ(d), \\quad ψ(d) = \\operatorname{atan2}(l_b \\sin d,\\; l_a + l_b \\cos d)

where φ is the tip's direction from A (same sense as α) and r(d) is strictly decreasing on
[0, π). For fixed d, F restricted to δ = s·d is an interval of α,
``[max(α_lo, β_lo − s d), min(α_hi, β_hi − s d)]``, so the directions reachable at radius r(d)
are the union of at most two intervals (one per elbow branch), each bounded by one of the
limit sweeps. The outline is traced in the (d, φ) plane, slab by slab between levels of d
that include every event (a kink of an interval bound, a branch appearing or vanishing, two
bounds crossing — found with ``brentq``), so the non-convex case where the two branches'
intervals separate (a notch, or a hole) is traced as such. Vertices lie exactly on the limit
sweeps; the edges between them are chords, at most ``max_chord_error_m`` inside the true curve.

Over 400 lines: the outline's derivation (joint limits, self-collision, the airframe) and the
figure that shows it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmParams

_EPS = 1e-12
# Curve ids in the (d, φ) plane: lower/upper bound of the + branch, then of the − branch.
_LO_P, _HI_P, _LO_M, _HI_M = range(4)
_SIDE_CURVES = ((_LO_P, _HI_P), (_LO_M, _HI_M))


@dataclass(frozen=True)
class JointLimits:
    """Limits of the globally defined angles at level hover, rad (body-relative = inertial)."""

    joint1_rad: tuple[float, float]
    joint2_rad: tuple[float, float]
    relative_rad: float

    @classmethod
    def from_config(cls, cfg) -> 'JointLimits':
        """From a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        m = cfg.manipulator
        return cls(tuple(m.joint1_limits_rad), tuple(m.joint2_limits_rad), m.relative_limit_rad)

    def contains(self, alpha, beta, *, tol_rad: float = 0.0) -> np.ndarray:
        """Whether (α, β), rad (arrays broadcast), lie in the feasible set F, within ``tol_rad``."""
        a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
        (a0, a1), (b0, b1) = self.joint1_rad, self.joint2_rad
        return ((a >= a0 - tol_rad) & (a <= a1 + tol_rad) & (b >= b0 - tol_rad)
                & (b <= b1 + tol_rad) & (np.abs(b - a) <= self.relative_rad + tol_rad))

    def delta_range(self) -> tuple[float, float]:
        """The range of δ = β − α over F, rad; raises InputError if F is empty."""
        (a0, a1), (b0, b1) = self.joint1_rad, self.joint2_rad
        lo = max(b0 - a1, -self.relative_rad)
        hi = min(b1 - a0, self.relative_rad)
        if not (a0 < a1 and b0 < b1 and lo <= hi):
            raise InputError(f'joint limits {self} admit no arm configuration')
        return lo, hi

    def alpha_interval(self, delta):
        """α bounds of F at fixed δ = β − α (rad, arrays); empty where lo > hi."""
        d = np.asarray(delta, dtype=float)
        (a0, a1), (b0, b1) = self.joint1_rad, self.joint2_rad
        return np.maximum(a0, b0 - d), np.minimum(a1, b1 - d)


@dataclass(frozen=True, eq=False)
class Workspace:
    """The reachable tip positions in the body x–z plane, from A (m), as closed polygons.

    ``loops_xz_m[0]`` is the outline (counter-clockwise in (x, z)); any further loops are
    holes (clockwise). ``loop_angles_rad[i][j]`` is an (α, β), rad, inside the joint limits
    that puts the tip on vertex j of loop i. ``limit_sweeps_xz_m`` maps the name of each
    limit configuration to its swept tip curve (the thesis' construction).
    """

    loops_xz_m: tuple[np.ndarray, ...]
    loop_angles_rad: tuple[np.ndarray, ...]
    limit_sweeps_xz_m: dict[str, np.ndarray] = field(repr=False)
    reach_m: tuple[float, float]
    max_chord_error_m: float

    @property
    def outline_xz_m(self) -> np.ndarray:
        """The outer polygon, (n, 2) [x, z] m, not repeating its first vertex."""
        return self.loops_xz_m[0]

    @property
    def area_m2(self) -> float:
        """Enclosed area, m² (outline minus holes)."""
        return float(sum(_signed_area(p) for p in self.loops_xz_m))

    def contains(self, x, z, *, tol_m: float = 0.0) -> np.ndarray:
        """Whether points (x, z), m from A, lie inside the polygons or within ``tol_m`` of them."""
        pts = np.column_stack([np.ravel(x), np.ravel(z)]).astype(float)
        inside = np.zeros(len(pts), dtype=bool)
        for loop in self.loops_xz_m:
            inside ^= MplPath(loop).contains_points(pts)
        if tol_m > 0.0 and not inside.all():
            out = ~inside
            inside[out] = self.distance_to_boundary(pts[out, 0], pts[out, 1]) <= tol_m
        return inside.reshape(np.shape(x))

    def distance_to_boundary(self, x, z) -> np.ndarray:
        """Distance, m, from points (x, z) to the nearest polygon edge."""
        pts = np.column_stack([np.ravel(x), np.ravel(z)]).astype(float)
        best = np.full(len(pts), np.inf)
        for loop in self.loops_xz_m:
            a, b = loop, np.roll(loop, -1, axis=0)
            for i in range(0, len(pts), 2000):
                best[i:i + 2000] = np.minimum(best[i:i + 2000],
                                              _segment_distance(pts[i:i + 2000], a, b))
        return best.reshape(np.shape(x))


def radius_m(params: ArmParams, d_rad):
    """Tip distance from A, m, at |β − α| = d (rad)."""
    la, lb = params.link1_length_m, params.link2_length_m
    c = np.cos(np.asarray(d_rad, dtype=float))
    return np.sqrt(np.maximum(la * la + lb * lb + 2.0 * la * lb * c, 0.0))


def direction_offset_rad(params: ArmParams, d_rad):
    """ψ(d), rad: angle from link 1 to the A→tip line at |β − α| = d (module docstring)."""
    la, lb = params.link1_length_m, params.link2_length_m
    d = np.asarray(d_rad, dtype=float)
    return np.arctan2(lb * np.sin(d), la + lb * np.cos(d))


def forward_kinematics(params: ArmParams, alpha, beta) -> tuple[np.ndarray, np.ndarray]:
    """Tip (x, z) from A, m, for inertial angles (α, β), rad (arrays; as ArmModel.tip_position)."""
    a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    la, lb = params.link1_length_m, params.link2_length_m
    return -la * np.sin(a) - lb * np.sin(b), -la * np.cos(a) - lb * np.cos(b)


def inverse_kinematics(params: ArmParams, x, z) -> tuple[np.ndarray, np.ndarray]:
    """Both elbow branches (α, β), rad, wrapped to [−π, π), reaching tip (x, z), m from A.

    Returns arrays of shape ``(2,) + shape(x)``: index 0 is the branch β − α = +d, index 1 the
    branch β − α = −d. NaN where the point is out of the links' reach.
    """
    xa, za = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
    la, lb = params.link1_length_m, params.link2_length_m
    cos_d = (xa * xa + za * za - la * la - lb * lb) / (2.0 * la * lb)
    ok = np.abs(cos_d) <= 1.0 + 1e-12
    d = np.where(ok, np.arccos(np.clip(cos_d, -1.0, 1.0)), np.nan)
    phi = np.arctan2(-xa, -za)
    psi = direction_offset_rad(params, d)
    alpha = np.stack([phi - psi, phi + psi])
    beta = alpha + np.stack([d, -d])
    return _wrap(alpha), _wrap(beta)


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def feasible_mask(params: ArmParams, limits: JointLimits, x, z, *, tol_rad: float = 1e-9):
    """(α, β, ok) of :func:`inverse_kinematics` with ok = inside the joint limits, per branch."""
    alpha, beta = inverse_kinematics(params, x, z)
    ok = limits.contains(alpha, beta, tol_rad=tol_rad) & np.isfinite(alpha)
    return alpha, beta, ok


def grid_check(ws: Workspace, params: ArmParams, limits: JointLimits, *,
               n: int = 301) -> tuple[int, int, float]:
    """Check the outline against an n×n grid of (α, β) inside the limits.

    Returns (configurations checked, how many tips fall outside the polygons, the largest
    distance of those outside, m) — the outside ones should be within ``max_chord_error_m``.
    """
    a, b = np.meshgrid(np.linspace(*limits.joint1_rad, n), np.linspace(*limits.joint2_rad, n))
    ok = limits.contains(a, b)
    x, z = forward_kinematics(params, a[ok], b[ok])
    outside = ~ws.contains(x, z)
    worst = float(ws.distance_to_boundary(x[outside], z[outside]).max()) if outside.any() else 0.0
    return int(ok.sum()), int(outside.sum()), worst


def workspace_from_config(cfg, *, max_step_rad: float = math.radians(0.5)) -> Workspace:
    """:func:`compute_workspace` for a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
    return compute_workspace(ArmParams.from_config(cfg), JointLimits.from_config(cfg),
                             max_step_rad=max_step_rad)


def compute_workspace(params: ArmParams, limits: JointLimits, *,
                      max_step_rad: float = math.radians(0.5)) -> Workspace:
    """Trace the workspace outline from the limit sweeps (method in the module docstring).

    Parameters
    ----------
    params : ArmParams
        Link lengths (only l_a, l_b are used), m.
    limits : JointLimits
        Limits of α, β and |β − α|, rad (level hover).
    max_step_rad : float, keyword-only
        Largest step in d = |β − α| and along arcs in φ between outline vertices, rad.
    """
    step = positive_scalar('max_step_rad', max_step_rad)
    if limits.relative_rad >= math.pi and params.link1_length_m == params.link2_length_m:
        raise InputError('equal links folded to |beta - alpha| = pi put the tip on A: '
                         'the polar construction needs relative_rad < pi')
    levels = _levels(params, limits, step)
    curves, valid = _curves(params, limits, levels)
    edges = _boundary_edges(params, limits, levels, curves, valid, step)
    loops_dphi = _chain(edges)
    loops, angles = _to_cartesian(params, limits, loops_dphi)
    r = radius_m(params, levels[[0, -1]])
    chord = 0.125 * float(r.max()) * (2.0 * step) ** 2
    return Workspace(tuple(loops), tuple(angles), limit_sweeps(params, limits),
                     (float(r.min()), float(r.max())), chord)


# --------------------------------------------------------------------------- the (d, φ) sweep


def _levels(params: ArmParams, limits: JointLimits, step: float) -> np.ndarray:
    """Sorted levels of d: a uniform grid plus every event (see the module docstring)."""
    d_lo, d_hi = limits.delta_range()
    (a0, a1), (b0, b1) = limits.joint1_rad, limits.joint2_rad
    d_max = max(d_hi, -d_lo)
    events = [0.0, d_max, d_lo, d_hi, -d_lo, -d_hi, b0 - a0, b1 - a1, a0 - b0, a1 - b1]
    grid = np.linspace(0.0, d_max, max(2, int(math.ceil(d_max / step)) + 1))
    levels = _unique(np.concatenate([grid, [e for e in events if 0.0 <= e <= d_max]]))
    pairs = ((_LO_P, _LO_M), (_HI_P, _HI_M), (_HI_P, _LO_M), (_HI_M, _LO_P))
    curves, valid = _curves(params, limits, levels)
    both = valid[0] & valid[1]
    roots = []
    for i, j in pairs:
        f = curves[i] - curves[j]
        for k in np.nonzero(both[:-1] & both[1:] & (f[:-1] * f[1:] < 0.0))[0]:
            roots.append(brentq(_gap, levels[k], levels[k + 1], args=(params, limits, i, j),
                                xtol=1e-15))
    return _unique(np.concatenate([levels, roots]))


def _gap(d: float, params: ArmParams, limits: JointLimits, i: int, j: int) -> float:
    """φ of curve i minus φ of curve j at level d, rad."""
    c = _curves(params, limits, np.array([d]))[0]
    return float(c[i, 0] - c[j, 0])


def _unique(values) -> np.ndarray:
    v = np.sort(np.asarray(values, dtype=float))
    return v[np.concatenate([[True], np.diff(v) > 1e-11])]


def _curves(params: ArmParams, limits: JointLimits, d: np.ndarray):
    """φ of the four interval bounds at levels d (4, n), and each branch's validity (2, n)."""
    psi = direction_offset_rad(params, d)
    out, valid = np.empty((4, len(d))), np.empty((2, len(d)), dtype=bool)
    for side, (s, (lo_id, hi_id)) in enumerate(zip((1.0, -1.0), _SIDE_CURVES)):
        lo, hi = limits.alpha_interval(s * d)
        out[lo_id], out[hi_id] = lo + s * psi, hi + s * psi
        valid[side] = (lo <= hi + _EPS) & (d <= limits.relative_rad + _EPS)
    return out, valid


def _cells(curves, valid, k: int, mid_curves, mid_valid) -> list[tuple[int, int]]:
    """(lower, upper) curve ids of the merged intervals in slab k, decided at its midpoint."""
    sides = [s for s in (0, 1) if valid[s, k] and valid[s, k + 1] and mid_valid[s]]
    if len(sides) == 2:
        lo_p, hi_p, lo_m, hi_m = mid_curves
        if max(lo_p, lo_m) <= min(hi_p, hi_m):
            lower = _LO_P if lo_p <= lo_m else _LO_M
            upper = _HI_P if hi_p >= hi_m else _HI_M
            return [(lower, upper)]
    return [_SIDE_CURVES[s] for s in sides]


def _boundary_edges(params, limits, levels, curves, valid, step) -> list[np.ndarray]:
    """Directed boundary edges in the (d, φ) plane, region on the left: polylines (m, 2)."""
    mids = 0.5 * (levels[:-1] + levels[1:])
    mid_curves, mid_valid = _curves(params, limits, mids)
    slabs = [_cells(curves, valid, k, mid_curves[:, k], mid_valid[:, k])
             for k in range(len(levels) - 1)]
    edges = []
    for k, cells in enumerate(slabs):
        d0, d1 = levels[k], levels[k + 1]
        for lo_id, hi_id in cells:
            edges.append(np.array([[d0, curves[lo_id, k]], [d1, curves[lo_id, k + 1]]]))
            edges.append(np.array([[d1, curves[hi_id, k + 1]], [d0, curves[hi_id, k]]]))
    for k, d in enumerate(levels):
        above = _union([(curves[a, k], curves[b, k]) for a, b in slabs[k]]
                       if k < len(slabs) else [])
        below = _union([(curves[a, k], curves[b, k]) for a, b in slabs[k - 1]] if k else [])
        for lo, hi in _difference(above, below):          # region above only: φ decreasing
            edges.append(_arc(d, hi, lo, step))
        for lo, hi in _difference(below, above):          # region below only: φ increasing
            edges.append(_arc(d, lo, hi, step))
    return [e for e in edges if np.abs(e[-1] - e[0]).max() > 1e-13 or len(e) > 2]


def _arc(d: float, phi0: float, phi1: float, step: float) -> np.ndarray:
    n = max(1, int(math.ceil(abs(phi1 - phi0) / step)))
    return np.column_stack([np.full(n + 1, d), np.linspace(phi0, phi1, n + 1)])


def _union(intervals) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1] + 1e-11:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(a, b) for a, b in out]


def _difference(a, b) -> list[tuple[float, float]]:
    """Parts of interval set a not covered by b (both sorted, disjoint), longer than 1e-11."""
    out = []
    for lo, hi in a:
        cur = lo
        for blo, bhi in b:
            if bhi <= cur or blo >= hi:
                continue
            if blo > cur:
                out.append((cur, blo))
            cur = max(cur, bhi)
        if hi > cur:
            out.append((cur, hi))
    return [(lo, hi) for lo, hi in out if hi - lo > 1e-11]


def _chain(edges: list[np.ndarray]) -> list[np.ndarray]:
    """Join directed edges end-to-start into closed loops of (d, φ) vertices."""
    starts = cKDTree(np.array([e[0] for e in edges]))
    used = np.zeros(len(edges), dtype=bool)
    loops = []
    for first in range(len(edges)):
        if used[first]:
            continue
        pts, i = [], first
        while not used[i]:
            used[i] = True
            pts.extend(edges[i][:-1])
            candidates = starts.query_ball_point(edges[i][-1], 1e-9)
            free = [c for c in candidates if not used[c]]
            if not free:
                if first not in candidates:
                    raise RuntimeError('workspace outline did not close (tracing bug)')
                break
            i = free[0]
        loops.append(np.array(pts))
    return loops


def _to_cartesian(params, limits, loops_dphi):
    loops, angles = [], []
    for loop in loops_dphi:
        d, phi = loop[:, 0], loop[:, 1]
        r = radius_m(params, d)
        xz = np.column_stack([-r * np.sin(phi), -r * np.cos(phi)])
        psi = direction_offset_rad(params, d)
        plus = np.column_stack([phi - psi, phi - psi + d])
        minus = np.column_stack([phi + psi, phi + psi - d])
        ok_plus = limits.contains(plus[:, 0], plus[:, 1], tol_rad=1e-9)
        angles.append(np.where(ok_plus[:, None], plus, minus))
        loops.append(xz)
    order = np.argsort([-abs(_signed_area(p)) for p in loops])
    loops = [loops[i] for i in order]
    angles = [angles[i] for i in order]
    if _signed_area(loops[0]) < 0.0:
        loops = [p[::-1].copy() for p in loops]
        angles = [a[::-1].copy() for a in angles]
    return loops, angles


def _signed_area(p: np.ndarray) -> float:
    x, z = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1)))


def _segment_distance(pts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    ap = pts[:, None, :] - a[None, :, :]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-30), 0.0, 1.0)
    diff = ap - t[..., None] * ab
    return np.sqrt((diff * diff).sum(-1)).min(axis=1)


# --------------------------------------------------------------------------- limit sweeps


def limit_sweeps(params: ArmParams, limits: JointLimits, *, n: int = 181) -> dict[str, np.ndarray]:
    """Tip curves of the limit configurations (the thesis' sweeps), name → (n, 2) [x, z] m.

    Each edge of the feasible set F (one constraint at its limit, the other angle swept over
    what F allows), plus the stretched arm β = α (where the kinematic map folds).
    """
    (a0, a1), (b0, b1) = limits.joint1_rad, limits.joint2_rad
    rel = limits.relative_rad
    sweeps = {}
    specs = [('joint 1 at lower limit', lambda t: (np.full_like(t, a0), t)),
             ('joint 1 at upper limit', lambda t: (np.full_like(t, a1), t)),
             ('joint 2 at lower limit', lambda t: (t, np.full_like(t, b0))),
             ('joint 2 at upper limit', lambda t: (t, np.full_like(t, b1))),
             ('relative limit, beta - alpha = +max', lambda t: (t, t + rel)),
             ('relative limit, beta - alpha = -max', lambda t: (t, t - rel)),
             ('arm straight, beta = alpha', lambda t: (t, t))]
    t = np.linspace(-math.pi, math.pi, 20 * n + 1)
    for name, pose in specs:
        a, b = pose(t)
        ok = limits.contains(a, b, tol_rad=1e-12)
        if ok.sum() < 2:
            continue
        ts = np.linspace(t[ok].min(), t[ok].max(), n)
        a, b = pose(ts)
        x, z = forward_kinematics(params, a, b)
        sweeps[name] = np.column_stack([x, z])
    return sweeps

"""Workspace of the globally defined joint angles (thesis 4.2, fig. 4.4): outline vs dense grid."""
import math

import numpy as np
import pytest

from aerial_manipulator.design.workspace import (
    JointLimits, compute_workspace, feasible_mask, forward_kinematics, grid_check,
    inverse_kinematics, workspace_from_config)
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.vehicle_config import load_vehicle_config

CFG = load_vehicle_config()
ARM = ArmParams.from_config(CFG)
# The config's limits, plus builds whose two elbow branches separate (a notch in the
# outline), whose box is narrower than the relative limit, and one reaching almost all round.
LIMITS = [
    JointLimits.from_config(CFG),
    JointLimits((-0.2, 0.2), (-2.3, 2.3), 2.356),
    JointLimits((-0.5, 1.745), (-1.745, 0.3), 2.356),
    JointLimits((-1.745, 1.745), (-1.745, 1.745), 0.8),
    JointLimits((-3.0, 3.0), (-3.0, 3.0), 2.8),
]


def _grid_tips(limits, n=301):
    a = np.linspace(*limits.joint1_rad, n)
    b = np.linspace(*limits.joint2_rad, n)
    A, B = np.meshgrid(a, b)
    ok = limits.contains(A, B)
    return forward_kinematics(ARM, A[ok], B[ok])


@pytest.mark.parametrize('limits', LIMITS)
def test_every_reachable_grid_point_inside_outline(limits):
    ws = compute_workspace(ARM, limits)
    x, z = _grid_tips(limits)
    assert len(x) > 10000
    # Edges are chords of the limit curves: a point on the curve may sit outside by at most
    # the chord error (8 µm here), so that is the tolerance, not more.
    assert ws.max_chord_error_m < 2e-5
    inside = ws.contains(x, z, tol_m=ws.max_chord_error_m)
    assert inside.all(), f'{(~inside).sum()} reachable points outside the outline'
    checked, outside, worst = grid_check(ws, ARM, limits)      # the library's own check
    assert checked == len(x) and worst <= ws.max_chord_error_m
    assert outside < 0.01 * checked


@pytest.mark.parametrize('limits', LIMITS)
def test_every_outline_vertex_is_reachable(limits):
    ws = compute_workspace(ARM, limits)
    for loop, angles in zip(ws.loops_xz_m, ws.loop_angles_rad):
        x, z = forward_kinematics(ARM, angles[:, 0], angles[:, 1])
        np.testing.assert_allclose(np.column_stack([x, z]), loop, atol=1e-12)
        assert limits.contains(angles[:, 0], angles[:, 1], tol_rad=1e-9).all()
        # independently: some IK branch of each vertex is inside the limits (1e-7 rad: at the
        # stretched arm arccos turns a 1e-16 rounding of cos d into d ~ 1.5e-8 rad)
        _, _, ok = feasible_mask(ARM, limits, loop[:, 0], loop[:, 1], tol_rad=1e-7)
        assert ok.any(axis=0).all()


@pytest.mark.parametrize('limits', LIMITS)
def test_outline_area_matches_sampled_reachability(limits):
    """Random points: inside the polygon iff some IK branch is within the limits."""
    ws = compute_workspace(ARM, limits)
    rng = np.random.default_rng(7)
    r = ARM.link1_length_m + ARM.link2_length_m
    x, z = rng.uniform(-r, r, (2, 100000))
    _, _, ok = feasible_mask(ARM, limits, x, z)
    reachable = ok.any(axis=0)
    polygon = ws.contains(x, z)
    # disagreements only in the chord sliver along curved edges
    assert (polygon != reachable).mean() < 1e-4
    assert ws.area_m2 == pytest.approx(reachable.mean() * 4 * r * r, rel=0.02)


def test_config_outline_shape():
    """The config's build: reach from the fully folded radius to l_a + l_b; the notches."""
    ws = workspace_from_config(CFG)
    la, lb = ARM.link1_length_m, ARM.link2_length_m
    rel = CFG.manipulator.relative_limit_rad
    r_fold = math.sqrt(la ** 2 + lb ** 2 + 2 * la * lb * math.cos(rel))
    assert ws.reach_m == pytest.approx((r_fold, la + lb), rel=1e-12)
    radii = np.hypot(*ws.outline_xz_m.T)
    assert radii.min() == pytest.approx(r_fold, rel=1e-9)
    assert radii.max() == pytest.approx(la + lb, rel=1e-12)
    assert len(ws.loops_xz_m) == 1
    # closed-form area: at |β−α| = d the reachable directions are [−L + ψ(d), L − ψ(d)] with
    # L = 100° for these symmetric limits, so A = ∫ 2 (L − ψ(d)) r |dr/dd| dd.
    lim = CFG.manipulator.joint1_limits_rad[1]
    d = np.linspace(0.0, CFG.manipulator.relative_limit_rad, 20001)
    psi = np.arctan2(lb * np.sin(d), la + lb * np.cos(d))
    integrand = 2.0 * (lim - psi) * la * lb * np.sin(d)       # r dr = −l_a l_b sin d dd
    area = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(d)))
    assert ws.area_m2 == pytest.approx(area, rel=1e-3)
    # the arm cannot point up: every vertex below A's horizontal line + a small margin
    assert ws.outline_xz_m[:, 1].max() < 0.05


def test_inverse_kinematics_round_trip_and_model_agreement():
    model = ArmModel(ARM)
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-2.5, 2.5, (2, 200))
    x, z = forward_kinematics(ARM, a, b)
    for ai, bi, xi, zi in zip(a[:5], b[:5], x[:5], z[:5]):
        assert model.tip_position(ai, bi) == pytest.approx((xi, zi), abs=1e-15)
    alpha, beta = inverse_kinematics(ARM, x, z)
    hit = np.isclose(alpha, a, atol=1e-9) & np.isclose(beta, b, atol=1e-9)
    assert hit.any(axis=0).all()
    xb, zb = forward_kinematics(ARM, alpha, beta)
    np.testing.assert_allclose(xb, np.broadcast_to(x, xb.shape), atol=1e-12)
    far = inverse_kinematics(ARM, np.array([0.3]), np.array([0.0]))[0]
    assert np.isnan(far).all()


def test_empty_limits_rejected():
    with pytest.raises(InputError, match='admit no arm configuration'):
        compute_workspace(ARM, JointLimits((-0.2, 0.2), (2.0, 2.5), 0.5))
    with pytest.raises(InputError, match='max_step_rad'):
        compute_workspace(ARM, LIMITS[0], max_step_rad=0.0)

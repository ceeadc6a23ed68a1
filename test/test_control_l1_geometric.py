"""The geometric form of the L1 augmentation (control.l1_geometric) on rotational models of
its own: a linear one-axis loop and the nonlinear rigid body under the Lee attitude law, each
with the rotors' first-order lag; closed forms for the bias and the start-up conditions."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from aerial_manipulator.control.l1_geometric import (GeometricL1, design_from_config,
                                                     design_geometric_l1,
                                                     l1_norm_h_one_minus_c)
from aerial_manipulator.errors import InputError, StartupError
from aerial_manipulator.model.rotation import hat, vee
from aerial_manipulator.vehicle_config import load_vehicle_config

J = np.array([4.0e-4, 9.8e-4, 5.2e-4])          # design inertia, kg m^2
K_R = np.array([0.0713, 0.1296, 0.0312])        # the geometric gains of config/vehicle.yaml
K_W = np.array([0.01485, 0.027, 0.0078])
TAU = 0.025                                      # rotor lag, s
T_S = 0.002


def _design(**kw):
    args = dict(k_r=K_R, k_omega=K_W, t_s=T_S, predictor_pole_1_s=40.0,
                filter_bandwidth_rad_s=20.0, sigma_limit_nm=0.2,
                actuator_time_constant_s=TAU)
    args.update(kw)
    return design_geometric_l1(J, **args)


# ------------------------------------------------------------------ closed forms

@pytest.mark.parametrize('axis', [0, 1, 2])
def test_constant_disturbance_open_loop_bias_is_exp_minus_as_ts_and_d_hat_exact(axis):
    """Ω̇ = (m + d)/J about one principal axis (Ω × JΩ = 0), integrated exactly with m held
    per step, no lag, u_a not applied: σ̂ settles at e^{−a_s T_s} d and d̂ at d (module doc,
    *bias*), to 1e-9 relative."""
    l1 = GeometricL1(_design(actuator_time_constant_s=0.0))
    d, m = np.zeros(3), np.zeros(3)
    d[axis], m[axis] = -0.03, 0.002
    w = np.zeros(3)
    for k in range(1, 200):
        l1.update(k * 2_000_000, w, m)
        w = w + (m + d) / J * T_S
    print('d_hat', l1.d_hat, 'sigma', l1.sigma)
    np.testing.assert_allclose(l1.d_hat, d, rtol=1e-9)
    np.testing.assert_allclose(l1.sigma, math.exp(-40.0 * T_S) * d, rtol=1e-9)


def test_l1_norm_matches_an_independent_impulse_response():
    """‖s/((s+ω)(Js²+k_Ω s+k_R))‖_L1 against scipy.signal.impulse on a fine grid, 1 %."""
    j, kr, kw, om = J[1], K_R[1], K_W[1], 20.0
    sys = signal.lti([1.0, 0.0], np.polymul([1.0, om], [j, kw, kr]))
    t = np.linspace(0.0, 6.0, 600_001)
    _, g = signal.impulse(sys, T=t)
    ref = float(np.trapezoid(np.abs(g), t))
    got = l1_norm_h_one_minus_c(j, kr, kw, om)
    print('L1 norm', got, 'reference', ref)
    assert got == pytest.approx(ref, rel=0.01)


def test_bandwidth_too_high_for_ts_is_refused_with_the_reason():
    """1.5 ω T_s ≤ 30°, ω ≤ 174.5 rad/s at 2 ms: 180 rad/s (30.9°) is refused with the
    limit named, 170 (29.2°) accepted; at 10 ms 40 rad/s (34.4°) is refused."""
    with pytest.raises(StartupError, match=r'too high for T_s = 0.002 s.*30.9 deg.*'
                                           r'omega <= 174.5 rad/s'):
        _design(filter_bandwidth_rad_s=180.0)
    _design(filter_bandwidth_rad_s=170.0)
    with pytest.raises(StartupError, match='too high for T_s = 0.01'):
        _design(t_s=0.01, filter_bandwidth_rad_s=40.0)


def test_non_hurwitz_predictor_and_failed_l1_condition_are_refused():
    with pytest.raises(StartupError, match='Hurwitz'):
        _design(predictor_pole_1_s=-5.0)
    with pytest.raises(StartupError, match='L1 stability condition fails on pitch'):
        _design(filter_bandwidth_rad_s=0.5, lipschitz_nm_per_rad=(0.0, 2.0, 0.0))
    d = _design(lipschitz_nm_per_rad=(0.0, 0.05, 0.0))
    assert 0.0 < d.l1_condition[1] < 1.0


def test_the_config_design_passes_and_names_its_condition():
    d = design_from_config(load_vehicle_config())
    print('config design: J', d.inertia, 'L1 condition', d.l1_condition)
    assert d.l1_condition[1] < 0.5      # the design payload's stiffness, well inside


def test_grid_same_cell_no_adaptation_earlier_refused_sparse_counted():
    l1 = GeometricL1(_design())
    l1.update(2_000_000, np.zeros(3), np.zeros(3))
    l1.update(4_000_000, np.zeros(3), np.zeros(3))
    n = l1.adaptations
    l1.update(5_000_000, np.ones(3), np.ones(3))          # same 2 ms cell as 4 ms
    assert l1.adaptations == n
    with pytest.raises(InputError, match='before the last adaptation'):
        l1.update(3_000_000, np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match='omega'):
        l1.update(6_000_000, [0.0, math.nan, 0.0], np.zeros(3))
    assert l1.coarse_steps == 0
    l1.update(18_000_000, np.zeros(3), np.zeros(3))    # h = 14 ms after 4 ms: 1.5 ω h = 24°
    assert l1.coarse_steps == 0
    l1.update(38_000_000, np.zeros(3), np.zeros(3))    # h = 20 ms: 34° > 30°
    assert l1.coarse_steps == 1


# ------------------------------------------------------------------ closed loops

def _linear_run(l1, dist, *, seconds=4.0, dt=1e-4, axis=1):
    """One axis: J θ̈ = m_applied + d(t), m_applied the lagged command
    m_c = −k_R θ − k_Ω θ̇ + u_a; L1 fed every 1 ms (the 1 kHz imu). Returns t, θ, d, d̂."""
    j, kr, kw = J[axis] * 1.2, K_R[axis], K_W[axis]      # plant 20 % off the design
    th = w = m_app = 0.0
    u = np.zeros(3)
    out = []
    for k in range(int(seconds / dt)):
        t = k * dt
        m_c = -kr * th - kw * w + (u[axis] if l1 is not None else 0.0)
        if l1 is not None and k % 10 == 0:
            mom = np.zeros(3)
            mom[axis] = m_c
            om = np.zeros(3)
            om[axis] = w
            u = l1.update(round(t * 1e9) + 1_000_000, om, mom)
            m_c = -kr * th - kw * w + u[axis]
        m_app += (m_c - m_app) * dt / TAU
        acc = (m_app + dist(t)) / j
        w += acc * dt
        th += w * dt
        if k % 10 == 0:
            out.append((t, th, dist(t), l1.d_hat[axis] if l1 is not None else 0.0))
    return np.array(out).T


@pytest.mark.parametrize('kind', ['constant', 'slow'])
def test_linear_loop_estimates_and_cancels_the_disturbance(kind):
    """Constant 0.04 N·m from 0.5 s (the 25 g payload at reach is ~0.05), or 0.04 sin(2π 0.3 t):
    after 2 s the estimate is within 8 % of the disturbance's amplitude and the peak angle
    within 5 % (constant) or 20 % (slow: what reaches the plant is |1 − C(jω_d)| = 9.4 % of
    d at ω = 20 rad/s, plus the adaptation's step and the rotor lag) of the baseline's
    (alone: d / k_R = 18°)."""
    dist = ((lambda t: 0.04 if t >= 0.5 else 0.0) if kind == 'constant'
            else (lambda t: 0.04 * math.sin(2 * math.pi * 0.3 * t)))
    t, th_l1, d, d_hat = _linear_run(GeometricL1(_design()), dist)
    _, th_b, _, _ = _linear_run(None, dist)
    late = t >= 2.0
    est = np.max(np.abs(d_hat[late] - d[late]))
    ratio = np.max(np.abs(th_l1[late])) / np.max(np.abs(th_b[late]))
    print(f'{kind}: max |d_hat - d| {est:.4f} N·m, peak angle L1 '
          f'{math.degrees(np.max(np.abs(th_l1[late]))):.2f} deg vs baseline '
          f'{math.degrees(np.max(np.abs(th_b[late]))):.2f} deg (ratio {ratio:.3f})')
    assert est < 0.08 * 0.04
    assert ratio < (0.05 if kind == 'constant' else 0.20)


def _rigid_body_run(l1, dist, *, seconds=4.0, dt=2e-4):
    """3 axes, nonlinear: J_p Ω̇ = −Ω × J_pΩ + m_applied + d, Ṙ = R Ω̂, the Lee attitude law
    to R_d = I, m_c = −K_R e_R − K_Ω Ω + Ω × JΩ + u_a, rotor lag τ. J_p = diag(J)·(1.2, 1.3,
    0.9) with a product of inertia: the design is off on every axis. Returns t, e_R, d, d̂."""
    jp = np.diag(J * np.array([1.2, 1.3, 0.9]))
    jp[0, 2] = jp[2, 0] = -5e-5
    jp_inv = np.linalg.inv(jp)
    R = np.eye(3)
    w = np.array([0.3, -0.2, 0.1])
    m_app = np.zeros(3)
    u = np.zeros(3)
    out = []
    for k in range(int(seconds / dt)):
        t = k * dt
        e_r = 0.5 * vee(R - R.T)
        base = -K_R * e_r - K_W * w + np.cross(w, J * w)
        if k % 5 == 0:
            if l1 is not None:
                u = l1.update(round(t * 1e9) + 1_000_000, w, base + u)
            out.append((t, *e_r, *dist(t), *(l1.d_hat if l1 else np.zeros(3))))
        m_c = base + u
        m_app = m_app + (m_c - m_app) * dt / TAU
        w = w + jp_inv @ (-np.cross(w, jp @ w) + m_app + dist(t)) * dt
        R = R @ _expm_so3(w * dt)
    a = np.array(out)
    return a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10]


def _expm_so3(phi):
    th = np.linalg.norm(phi)
    if th < 1e-12:
        return np.eye(3)
    k = hat(phi / th)
    return np.eye(3) + math.sin(th) * k + (1 - math.cos(th)) * k @ k


@pytest.mark.parametrize('kind', ['constant', 'slow'])
def test_rigid_body_estimates_and_cancels_the_disturbance(kind):
    """Nonlinear rigid body: (0.01, 0.04, 0.005) N·m constant from 0.5 s, or that times
    sin(2π 0.3 t); after 2 s each axis' estimate within 10 % of the amplitude, and the
    attitude error within 20 % of the baseline's peak."""
    amp = np.array([0.01, 0.04, 0.005])
    dist = ((lambda t: amp if t >= 0.5 else np.zeros(3)) if kind == 'constant'
            else (lambda t: amp * math.sin(2 * math.pi * 0.3 * t)))
    t, e_l1, d, d_hat = _rigid_body_run(GeometricL1(_design()), dist)
    _, e_b, _, _ = _rigid_body_run(None, dist)
    late = t >= 2.0
    est = np.max(np.abs(d_hat[late] - d[late]), axis=0)
    peak_l1 = np.max(np.abs(e_l1[late]), axis=0)
    peak_b = np.max(np.abs(e_b[late]), axis=0)
    print(f'{kind}: max |d_hat - d| {est} N·m; peak e_R L1 {peak_l1} vs baseline {peak_b}')
    assert np.all(est < 0.10 * amp)
    assert np.all(peak_l1 < 0.20 * peak_b)

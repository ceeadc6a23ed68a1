"""L1 augmentation (thesis 3.4): the derived closed loop, adaptation law, filters, behaviour on
the linear model (3.4) with matched and unmatched disturbances, start-up refusals, payload."""
import math

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from aerial_manipulator.control.l1 import (L1Augmentation, L1Axis, PayloadEstimator,
                                           closed_loop_matrices, design_l1_axis)
from aerial_manipulator.control.l1_design import zoh_matrices
from aerial_manipulator.control.pi_baseline import PIBaseline, PIGains
from aerial_manipulator.control.sample_grid import SampleGrid, StepTable
from aerial_manipulator.errors import InputError, StartupError
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.quadrotor import RigidBody
from aerial_manipulator.vehicle_config import load_vehicle_config

AXES = {'roll': (0, 'xx'), 'pitch': (1, 'yy'), 'yaw': (2, 'zz')}


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle_config()


@pytest.fixture(scope='module')
def pitch_design(cfg):
    return L1Augmentation.from_config(cfg).axes['pitch'].design


def implemented_dynamics(cfg, axis, x, r, u_a):
    """ẋ of PIBaseline + RigidBody at state x = [angle, rate, x_I1, x_I2] for reference r and
    added torque u_a: the integrator increments over a vanishing dt give ẋ_I1, ẋ_I2."""
    i, _ = AXES[axis]
    pi = PIBaseline.from_config(cfg)
    body = RigidBody.from_config(cfg)
    x_i1, x_i2 = np.zeros(3), np.zeros(3)
    x_i1[i], x_i2[i] = x[2], x[3]
    pi.reset(rate_integral=x_i1, attitude_integral=x_i2)
    att, ref, rates = np.zeros(3), np.zeros(3), np.zeros(3)
    att[i], ref[i], rates[i] = x[0], r, x[1]
    h = 1e-7        # A_m is the dt → 0 limit; the O(h) backward-Euler term is ~1e-7 relative
    m = pi.update(ref, att, rates, h)
    m[i] += u_a
    w_dot = body.angular_acceleration(rates, m)
    return np.array([x[1], w_dot[i], (pi.rate_integral[i] - x[2]) / h,
                     (pi.attitude_integral[i] - x[3]) / h])


def finite_difference(cfg, axis):
    x0, r0 = np.array([0.05, -0.1, 0.02, -0.01]), 0.03
    eps = 1e-5
    cols = []
    for k in range(4):
        dx = np.zeros(4)
        dx[k] = eps
        cols.append((implemented_dynamics(cfg, axis, x0 + dx, r0, 0.0)
                     - implemented_dynamics(cfg, axis, x0 - dx, r0, 0.0)) / (2 * eps))
    b_r = (implemented_dynamics(cfg, axis, x0, r0 + eps, 0.0)
           - implemented_dynamics(cfg, axis, x0, r0 - eps, 0.0)) / (2 * eps)
    b_m = (implemented_dynamics(cfg, axis, x0, r0, 1e-4)
           - implemented_dynamics(cfg, axis, x0, r0, -1e-4)) / 2e-4
    return np.column_stack(cols), b_r, b_m


@pytest.mark.parametrize('axis', ['pitch', 'roll', 'yaw'])
def test_matrices_equal_finite_difference_linearisation(cfg, axis):
    i, j_name = AXES[axis]
    a_fd, b_r_fd, b_m_fd = finite_difference(cfg, axis)
    j0 = getattr(cfg.quadrotor.inertia_kg_m2, j_name)
    a_m, b_r, b_m = closed_loop_matrices(j0, **PIGains.from_config(cfg).axis(i))
    # roll/yaw: the airframe's small I_xz couples them; 1e-4 relative covers it
    tol = 1e-5 if axis == 'pitch' else 1e-4
    np.testing.assert_allclose(a_fd, a_m, rtol=tol, atol=tol * np.abs(a_m).max())
    np.testing.assert_allclose(b_r_fd, b_r[:, 0], rtol=tol, atol=tol * np.abs(b_r).max())
    np.testing.assert_allclose(b_m_fd, b_m[:, 0], rtol=tol, atol=tol * np.abs(b_m).max())


def test_printed_am22_fails_the_linearisation(cfg):
    """The thesis' A_m(2,2) = k_P1 k_D / J0 is not what the baseline does."""
    a_fd, _, _ = finite_difference(cfg, 'pitch')
    g = PIGains.from_config(cfg).axis(1)
    j0 = cfg.quadrotor.inertia_kg_m2.yy
    printed = g['k_p1'] * g['k_d'] / j0
    assert abs(a_fd[1, 1] - printed) > 0.5 * abs(a_fd[1, 1])
    assert a_fd[1, 1] == pytest.approx(g['k_p1'] * (g['k_d'] - 1.0) / j0, rel=1e-6)


def test_unmatched_basis_and_adaptation_gain(pitch_design):
    d = pitch_design
    b_all = np.hstack([d.b_m, d.b_um])
    np.testing.assert_allclose(d.b_m.T @ d.b_um, 0.0, atol=1e-15)
    np.testing.assert_allclose(d.b_um.T @ d.b_um, np.eye(3), atol=1e-12)
    assert np.linalg.matrix_rank(b_all) == 4
    e_at = scipy.linalg.expm(d.a_m * d.t_s)
    phi = np.linalg.inv(d.a_m) @ (e_at - np.eye(4))                 # A_m⁻¹(e^{A T} − I)
    np.testing.assert_allclose(d.phi, phi, rtol=1e-9, atol=1e-15)
    gain = -np.linalg.inv(b_all) @ np.linalg.inv(phi) @ e_at
    np.testing.assert_allclose(d.adaptation_gain, gain, rtol=1e-8, atol=1e-9)
    # dead-beat: σ̂ = K x̃ applied over one step cancels the propagated prediction error
    x_tilde = np.array([0.01, -0.2, 0.003, 0.004])
    nxt = e_at @ x_tilde + phi @ b_all @ (gain @ x_tilde)
    np.testing.assert_allclose(nxt, 0.0, atol=1e-12)


def test_zoh_matrices_integrate_exactly(pitch_design):
    d = pitch_design
    u = np.array([0.1, -0.02, 0.3, 0.05, -0.2])
    x0 = np.array([0.1, 0.5, -0.05, 0.02])
    a, b = zoh_matrices(d.a_m, d.predictor_input, 0.01)
    sol = scipy.integrate.solve_ivp(lambda _t, x: d.a_m @ x + d.predictor_input @ u,
                                    (0.0, 0.01), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a @ x0 + b @ u, sol.y[:, -1], rtol=1e-9, atol=1e-12)


def linear_model(design, axis: L1Axis | None, f1, f2, t_end, t_on=0.5):
    """Model 3.4 at the sampling T_s (exact ZOH, inputs held) with constant disturbances
    f1 (N·m) and f2 (3,) from ``t_on``; returns (t, states, u_a, σ̂₁, disturbance_nm)."""
    T = design.t_s
    inputs = np.hstack([design.b_r, design.b_m, design.b_um])
    a, b = zoh_matrices(design.a_m, inputs, T)
    x, rows = np.zeros(4), []
    if axis is not None:
        axis.reset()
    for k in range(int(round(t_end / T))):
        on = k * T >= t_on
        u = axis.step(x, 0.0, T) if axis is not None else 0.0
        s1 = axis.sigma[0] if axis is not None else 0.0
        dist = axis.disturbance_nm if axis is not None else 0.0
        rows.append((k * T, *x, u, s1, dist))
        w = np.concatenate([[0.0, u + (f1 if on else 0.0)], f2 if on else np.zeros(3)])
        x = a @ x + b @ w
    out = np.array(rows)
    return out[:, 0], out[:, 1:5], out[:, 5], out[:, 6], out[:, 7]


def test_matched_constant_disturbance(cfg, pitch_design):
    """σ̂ converges to d (within 2 %), the attitude error shrinks, and the disturbance is held
    by the augmentation instead of the baseline's rate integrator (< 2 % of its load)."""
    d_nm = 0.03
    l1 = L1Augmentation.from_config(cfg).axes['pitch']
    t, xb, *_ = linear_model(pitch_design, None, d_nm, np.zeros(3), 8.0)
    t, xl, u, s1, dist = linear_model(pitch_design, l1, d_nm, np.zeros(3), 8.0)
    tail = t >= 6.0
    assert np.all(np.abs(dist[tail] - d_nm) < 0.02 * d_nm)
    bias = scipy.linalg.expm(pitch_design.a_m * pitch_design.t_s)[1, 1]
    assert s1[-1] == pytest.approx(bias * d_nm, rel=5e-3)      # the documented O(T_s) bias
    assert u[-1] == pytest.approx(-d_nm, rel=0.02)
    peak = np.max(np.abs(xl[:, 0])) / np.max(np.abs(xb[:, 0]))
    iae = np.sum(np.abs(xl[:, 0])) / np.sum(np.abs(xb[:, 0]))
    load = abs(xl[-1, 2]) / abs(xb[-1, 2])
    print(f'matched d = {d_nm} N·m: σ̂1 {s1[-1]:.5f} (raw), {dist[-1]:.5f} (bias-free); '
          f'peak θ error ratio {peak:.3f}, integrated |θ error| ratio {iae:.3f}, '
          f'rate-integrator load ratio {load:.4f}')
    assert xb[-1, 2] == pytest.approx(-d_nm / cfg.baseline_pi.k_i1[1], rel=0.02)
    assert load < 0.02
    assert peak < 0.6 and iae < 0.35
    assert np.max(np.abs(xl[tail, 0])) < 0.02 * np.max(np.abs(xb[:, 0]))
    # the thesis-literal law (σ̂ itself into C(s)) leaves part of d to the integrator
    lit = L1Augmentation.from_config(cfg, bias_free_control=False).axes['pitch']
    _, xt, ut, _, _ = linear_model(pitch_design, lit, d_nm, np.zeros(3), 8.0)
    lit_load = abs(xt[-1, 2]) / abs(xb[-1, 2])
    print(f'thesis-literal control input: u_a = {ut[-1]:.5f} N·m, integrator load {lit_load:.3f}')
    assert lit_load > 0.02


@pytest.mark.parametrize('direction', [0, 1])
def test_unmatched_constant_disturbance(cfg, pitch_design, direction):
    """A constant σ₂ along B_um column 0 (θ̇ channel) or 1 (the x_I1 channel): the peak
    output error is reduced by the factor printed (> 1.5)."""
    f2 = np.zeros(3)
    f2[direction] = 0.05
    l1 = L1Augmentation.from_config(cfg).axes['pitch']
    t, xb, *_ = linear_model(pitch_design, None, 0.0, f2, 10.0)
    t, xl, _, _, _ = linear_model(pitch_design, l1, 0.0, f2, 10.0)
    factor = np.max(np.abs(xb[:, 0])) / np.max(np.abs(xl[:, 0]))
    iae = np.sum(np.abs(xb[:, 0])) / np.sum(np.abs(xl[:, 0]))
    print(f'unmatched along B_um[:, {direction}]: peak θ error reduced {factor:.2f}x, '
          f'integrated |θ error| {iae:.2f}x, σ̂2 = {np.round(l1.sigma[1:], 4)}')
    assert l1.sigma[1 + direction] == pytest.approx(0.05, rel=0.02)
    assert factor > 1.5


def test_matched_only_ignores_sigma2(cfg, pitch_design):
    full = L1Augmentation.from_config(cfg).axes['pitch']
    only = L1Augmentation.from_config(cfg, matched_only=True).axes['pitch']
    f2 = np.array([0.05, 0.0, 0.0])
    _, _, u_full, _, _ = linear_model(pitch_design, full, 0.0, f2, 2.0)
    _, _, u_only, _, _ = linear_model(pitch_design, only, 0.0, f2, 2.0)
    assert np.max(np.abs(u_full)) > 10 * np.max(np.abs(u_only))


def test_filter_dc_gain_and_discrete_step_matches_python_control(pitch_design):
    d = pitch_design
    f = d.matched_filter
    assert (-f.c @ np.linalg.solve(f.a, f.b)).item() == pytest.approx(1.0, rel=1e-12)  # C(0)=1
    w, n = d.filter_bandwidth_rad_s, d.filter_order
    ref = control.tf([w ** n], np.poly(np.full(n, -w)))
    t = np.arange(0, 0.6, d.t_s)
    y_ref = control.step_response(ref, t).outputs
    disc = f.zoh(d.t_s)
    z, y = np.zeros(n), []
    for _ in t:
        y.append((disc.c @ z).item())
        z = disc.a @ z + disc.b[:, 0]
    assert np.max(np.abs(np.array(y) - y_ref)) < 0.01
    assert control.dcgain(ref) == pytest.approx(1.0)


def test_unmatched_filter_is_c_h1inv_h2_with_moved_integrator_zeros(pitch_design):
    """Frequency response of the realised C H₁⁻¹H₂ against python-control's transfer
    functions of H₁ and H₂ (integrator zeros moved to −ω_z as documented)."""
    d = pitch_design
    s = control.tf('s')
    w, n, wz = d.filter_bandwidth_rad_s, d.filter_order, d.integrator_zero_rad_s
    c_of_s = (w / (s + w)) ** n
    h1 = control.ss2tf(control.ss(d.a_m, d.b_m, [[1, 0, 0, 0]], 0))
    assert np.allclose(np.abs(d.h1_zeros), 0.0, atol=1e-6)           # s² from the integrators
    f = d.unmatched_filter
    for j in range(3):
        h2 = control.ss2tf(control.ss(d.a_m, d.b_um[:, [j]], [[1, 0, 0, 0]], 0))
        for omega in (0.5, 3.0, 20.0, 100.0):
            jw = 1j * omega
            expect = (c_of_s(jw) * h2(jw) / h1(jw)) * jw ** 2 / (jw + wz) ** 2
            got = (f.c @ np.linalg.solve(jw * np.eye(f.a.shape[0]) - f.a, f.b[:, j]))[0]
            assert got == pytest.approx(expect, rel=1e-6, abs=1e-12)


def test_start_up_refusals(cfg, pitch_design):
    d = pitch_design
    common = dict(sample_period_s=0.002, filter_bandwidth_rad_s=30.0, filter_order=3)
    with pytest.raises(StartupError, match='T_s .* must be > 0'):
        design_l1_axis(d.a_m, d.b_r, d.b_m, **{**common, 'sample_period_s': 0.0})
    with pytest.raises(StartupError, match='A_m is not Hurwitz'):
        L1Augmentation.from_config(load_vehicle_config(
            overrides={'baseline_pi': {'k_d': [0.0, 3.0, 0.0]}}))
    with pytest.raises(StartupError, match=r'filter C\(s\) .* is not stable'):
        design_l1_axis(d.a_m, d.b_r, d.b_m, **{**common, 'filter_bandwidth_rad_s': -5.0})
    with pytest.raises(StartupError, match='H1 .* is not minimum-phase'):
        design_l1_axis(d.a_m, d.b_r, d.b_m, c_m=[1.0, -0.5, 0.0, 0.0], **common)
    with pytest.raises(StartupError, match=r'C\(s\) H1\^-1\(s\) H2\(s\) is not strictly proper'):
        L1Augmentation.from_config(load_vehicle_config(overrides={'l1': {'filter_order': 1}}))
    with pytest.raises(StartupError, match='B_m is zero'):
        design_l1_axis(d.a_m, d.b_r, np.zeros(4), **common)
    with pytest.raises(StartupError, match='integrator_zero_rad_s must be > 0'):
        design_l1_axis(d.a_m, d.b_r, d.b_m, integrator_zero_rad_s=0.0, **common)


def test_filter_realisations_are_minimal(pitch_design):
    for f in (pitch_design.matched_filter, pitch_design.unmatched_filter):
        n = f.a.shape[0]
        ctrb = np.hstack([np.linalg.matrix_power(f.a, k) @ f.b for k in range(n)])
        obsv = np.vstack([f.c @ np.linalg.matrix_power(f.a, k) for k in range(n)])
        assert np.linalg.matrix_rank(ctrb) == n and np.linalg.matrix_rank(obsv) == n
        assert np.all(np.linalg.eigvals(f.a).real < 0)


def test_sigma_is_clamped_and_reset_restarts(cfg, pitch_design):
    l1 = L1Augmentation.from_config(cfg).axes['pitch']
    linear_model(pitch_design, l1, 5.0, np.zeros(3), 0.6)            # 5 N·m: far beyond
    assert l1.sigma[0] == pytest.approx(cfg.l1.sigma_limit_nm)
    assert np.all(np.abs(l1.sigma) <= l1.sigma_limit + 1e-15)
    l1.reset()
    x = np.array([0.3, 1.0, 0.1, 0.2])
    assert l1.step(x, 0.0, 0.002) == 0.0
    np.testing.assert_array_equal(l1.x_hat, x)
    np.testing.assert_array_equal(l1.sigma, 0.0)


def test_multi_axis_update_api(cfg):
    l1 = L1Augmentation.from_config(load_vehicle_config(
        overrides={'l1': {'axes': ['roll', 'pitch', 'yaw']}}))
    states = np.array([[0.01, 0.0, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    u0 = l1.update(states, np.zeros(3), 0.002)
    np.testing.assert_array_equal(u0, 0.0)
    for _ in range(20):
        u = l1.update({n: states[i] for i, n in enumerate(AXES)}, {n: 0.0 for n in AXES}, 0.002)
    assert set(l1.sigma_hat) == {'roll', 'pitch', 'yaw'}
    assert u.shape == (3,) and np.all(np.isfinite(u)) and u[2] == 0.0 and u[1] != 0.0
    one = L1Augmentation.from_config(cfg)
    assert one.update(states, np.zeros(3), 0.002)[0] == 0.0           # roll not configured
    with pytest.raises(InputError, match='states must have shape'):
        one.update(np.zeros((2, 4)), np.zeros(3), 0.002)
    with pytest.raises(InputError, match="axis 'pitch'"):
        one.update({'roll': np.zeros(4)}, {'roll': 0.0}, 0.002)
    with pytest.raises(InputError, match='dt must be > 0'):
        one.update(states, np.zeros(3), 0.0)
    # an off-nominal step is discretised for its own length (the gain: the test below)
    assert np.all(np.isfinite(one.update(states, np.zeros(3), 0.0031)))


@pytest.mark.parametrize('dt', [0.0005, 0.002, 0.0031, 0.02])
def test_adaptation_gain_for_a_step_is_its_dead_beat_gain(pitch_design, dt):
    """K(dt) = −[B_m B_um]⁻¹ Φ(dt)⁻¹ e^{A_m dt}, with Φ and e^{A_m dt} from scipy's expm of
    the augmented matrix [[A_m, I], [0, 0]] (an independent route to ∫₀^dt e^{Aτ}dτ): equal to
    1e-8 relative, dead-beat over that step (σ̂ = K x̃ applied for dt cancels the propagated
    error to 1e-12), the design's own gain at T_s, and a different gain off it (a K that
    ignores dt would fly a 3.1 ms step with the 2 ms gain: dead-beat misses by O(1))."""
    d = pitch_design
    b_all = np.hstack([d.b_m, d.b_um])
    aug = np.zeros((8, 8))
    aug[:4, :4], aug[:4, 4:] = d.a_m, np.eye(4)
    e = scipy.linalg.expm(aug * dt)
    e_at, phi = e[:4, :4], e[:4, 4:]
    want = -np.linalg.solve(b_all, np.linalg.solve(phi, e_at))
    got = d.adaptation_gain_for(dt)
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())
    x_tilde = np.array([0.01, -0.2, 0.003, 0.004])
    np.testing.assert_allclose(e_at @ x_tilde + phi @ b_all @ (got @ x_tilde), 0.0, atol=1e-12)
    if dt == d.t_s:
        np.testing.assert_allclose(got, d.adaptation_gain, rtol=1e-12)
    else:
        assert np.max(np.abs(got - d.adaptation_gain)) > 1e-3 * np.abs(d.adaptation_gain).max()


def test_payload_estimate_from_l1(cfg, pitch_design):
    """25 g at the tip of the arm reaching forward: the tip mass torque m_p g x_tip (sign
    of model/manipulator.py), learnt by the L1 on model 3.4, gives back 25 g."""
    params = ArmParams.from_config(cfg)
    alpha = beta = -math.pi / 2 + 0.3                                # forward and down
    loaded, empty = ArmModel(params, 0.025), ArmModel(params, 0.0)
    tau_p = (loaded.reaction_torque(alpha, beta, 0, 0, 0, 0)
             - empty.reaction_torque(alpha, beta, 0, 0, 0, 0))
    assert tau_p > 0.0                                                # nose-down, forward load
    l1 = L1Augmentation.from_config(cfg).axes['pitch']
    _, _, _, _, dist = linear_model(pitch_design, l1, tau_p, np.zeros(3), 5.0)
    est = PayloadEstimator.from_config(cfg, window_samples=250)
    for dk in dist[-250:]:
        res = est.update(dk, alpha, beta)
    print(f'payload: {res.mass_kg * 1000:.2f} g ± {res.sigma_kg * 1000:.3f} g')
    assert res.mass_kg == pytest.approx(0.025, rel=0.02)
    assert res.sigma_kg < 0.001
    # noisy σ̂: the 1-σ is the single-sample spread, noise / (g x_tip)
    rng = np.random.default_rng(3)
    x_tip = empty.tip_position(alpha, beta)[0]
    noisy = PayloadEstimator.from_config(cfg, window_samples=500)
    for dk in tau_p + 0.002 * rng.standard_normal(500):
        res = noisy.update(dk, alpha, beta)
    assert res.sigma_kg == pytest.approx(0.002 / (9.80665 * x_tip), rel=0.1)
    assert abs(res.mass_kg - 0.025) < 3 * res.sigma_kg
    vertical = PayloadEstimator.from_config(cfg, window_samples=10)
    for _ in range(10):
        res = vertical.update(0.01, 0.0, 0.0)
    assert res.mass_kg is None and 'lever arm' in res.reason
    assert PayloadEstimator.from_config(cfg).update(0.0, alpha, beta).reason.startswith('window')


def jittered_intervals(t_s: float, n: int, seed: int = 0, *, levels: int | None = 41):
    """n intervals of T_s ± 30 % (uniform; on ``levels`` values off the 100 µs grid, so that
    the exact plant can be cached, or all distinct with None), every 50th a 2× and every
    173rd a 5× gap."""
    rng = np.random.default_rng(seed)
    if levels is None:
        dt = t_s * rng.uniform(0.7, 1.3, n)
    else:
        dt = t_s * (0.7 + 0.6 * (rng.integers(0, levels, n) + 0.377) / levels)
    dt[::50] = 2.0 * t_s
    dt[::173] = 5.0 * t_s
    return dt


def linear_model_dt(design, axis: L1Axis, f1: float, intervals, t_on=0.5):
    """Model 3.4 stepped exactly over each true interval (inputs held), a constant matched
    disturbance f1 from ``t_on``; the L1 axis gets the same intervals. Returns (t, u_a,
    bias-free σ̂₁, raw σ̂₁)."""
    inputs = np.hstack([design.b_r, design.b_m, design.b_um])
    plant = {dt: zoh_matrices(design.a_m, inputs, dt) for dt in np.unique(intervals)}
    x, t, rows = np.zeros(4), 0.0, []
    axis.reset()
    prev = design.t_s
    for dt in intervals:
        u = axis.step(x, 0.0, prev)
        rows.append((t, u, axis.disturbance_nm, axis.sigma[0]))
        a, b = plant[dt]
        x = a @ x + b @ np.concatenate([[0.0, u + (f1 if t >= t_on else 0.0)], np.zeros(3)])
        t += dt
        prev = dt
    return np.array(rows).T


def test_jittered_stamps_converge_like_the_regular_grid(cfg, pitch_design):
    """±30 % jitter with 2× and 5× gaps on the linear pitch plant (stepped exactly over each
    true interval): the tail mean of σ̂_c is d within 1 % (the regular grid: 0.01 %) and
    within 0.2 % of d of the exact discretisation of every dt on the same stamps, u_a settles
    at −d within 1.5 % and differs from the exact one by < 0.5 % of d (the grid's accuracy
    cost, l1 module doc); all printed."""
    d_nm, t_s = 0.03, pitch_design.t_s
    reg = L1Augmentation.from_config(cfg).axes['pitch']
    _, u_r, dist_r, _ = linear_model_dt(pitch_design, reg, d_nm, np.full(4000, t_s))
    jit = L1Augmentation.from_config(cfg).axes['pitch']
    intervals = jittered_intervals(t_s, 4000)
    t, u_j, dist_j, _ = linear_model_dt(pitch_design, jit, d_nm, intervals)
    exact = L1Augmentation.from_config(cfg).axes['pitch']
    exact.table = StepTable(SampleGrid(t_s, 1.0, steps_per_period=10 ** 6), exact._discretise)
    _, u_x, dist_x, _ = linear_model_dt(pitch_design, exact, d_nm, intervals)
    tail = t >= 6.0
    mean_err = abs(np.mean(dist_j[tail]) - d_nm) / d_nm
    mean_exact = abs(np.mean(dist_x[tail]) - d_nm) / d_nm
    u_err = np.max(np.abs(u_j[tail] + d_nm)) / d_nm
    vs_exact = np.max(np.abs(u_j[tail] - u_x[tail])) / d_nm
    print(f'jittered: tail mean σ̂_c off d by {mean_err:.3%} (exact dt {mean_exact:.3%}, regular '
          f'{abs(dist_r[-1] - d_nm) / d_nm:.3%}); max |u_a + d| {u_err:.2%} of d; '
          f'|u_a − u_a(exact dt)| {vs_exact:.3%} of d')
    assert abs(dist_r[-1] - d_nm) < 1e-4 * d_nm and abs(u_r[-1] + d_nm) < 1e-4 * d_nm
    assert mean_err < 0.01 and abs(mean_err - mean_exact) < 0.002
    assert u_err < 0.015 and vs_exact < 0.005
    assert reg.table.builds == len(reg.table)          # the regular grid: the prefill only


def test_discretisation_count_does_not_grow_with_distinct_dt(cfg):
    """Counted builds of the discretisation (three expm each), not a timer: the start-up
    prefill covers 1 … 2 T_s (40 quanta counts); 4000 updates with all-distinct jittered dt
    then build only what lies beyond it (the 5× gap: at most 2 counts), and 16 000 more with
    other distinct dt nothing more."""
    ax = L1Augmentation.from_config(cfg).axes['pitch']
    t_s, rng = ax.design.t_s, np.random.default_rng(3)
    prefill = ax.table.builds
    first = jittered_intervals(t_s, 4000, levels=None)
    for dt in first:
        ax.step(rng.normal(0.0, 0.01, 4), 0.0, dt)
    builds = ax.table.builds
    more = jittered_intervals(t_s, 16000, seed=1, levels=None)
    for dt in more:
        ax.step(rng.normal(0.0, 0.01, 4), 0.0, dt)
    print(f'{np.unique(np.concatenate([first, more])).size} distinct dt: {prefill} builds at '
          f'start-up, {builds} after 4000 updates, {ax.table.builds} after 20 000')
    assert ax.table.grid.quantum_s == pytest.approx(t_s / 20)
    assert prefill == 40 and builds - prefill <= 2 and ax.table.builds == builds


def test_intervals_beyond_the_prefill_cost_no_matrix_exponential(cfg, monkeypatch):
    """A 100 Hz stream on the 2 ms design (±30 % jitter, every 50th tick 5 ms late) and the
    longer intervals a node leaves behind when it sheds samples (every 37th 2–10 ticks long):
    all beyond the start-up prefill (m > 40 quanta), so the step table builds while running.
    Counted, not timed: ``scipy.linalg.expm`` is called 0 times after start-up (each build
    used to call it three times, ~0.5 ms on a quiet host and 10–100× that on a loaded one:
    sample_grid module doc), a build forms at most 3 × 13 matrix products (13 binary powers
    up to 1 s of 100 µs quanta), and u_a equals a twin whose table builds every entry with
    expm (the exact ZOH of the same grid intervals) within 1e-9 of the largest |u_a|."""
    rng = np.random.default_rng(5)
    dt = 0.01 * rng.uniform(0.7, 1.3, 3000)
    dt[::50] += 0.005
    dt[::37] = 0.01 * rng.integers(2, 11, dt[::37].size)
    fast = L1Augmentation.from_config(cfg).axes['pitch']
    exact = L1Augmentation.from_config(cfg).axes['pitch']
    exact.table = StepTable(SampleGrid(fast.design.t_s, 1.0), exact._discretise)
    prefill, calls, real = fast.table.builds, [], scipy.linalg.expm
    monkeypatch.setattr(scipy.linalg, 'expm', lambda a: calls.append(1) or real(a))
    states = rng.normal(0.0, 0.05, (dt.size, 4))
    u_fast = np.array([fast.step(x, 0.01, d) for x, d in zip(states, dt)])
    expm_calls = len(calls)
    u_exact = np.array([exact.step(x, 0.01, d) for x, d in zip(states, dt)])
    built = fast.table.builds - prefill
    err = np.max(np.abs(u_fast - u_exact)) / np.max(np.abs(u_exact))
    print(f'{built} builds at run time, {expm_calls} expm calls (the exact twin: '
          f'{len(calls) - expm_calls}); max |Δu_a| {err:.1e} of max |u_a|')
    assert built >= 100 and expm_calls == 0 and len(calls) - expm_calls >= 3 * built
    assert err < 1e-9
    products = sum(p.products for p in fast._powers)
    print(f'{products / (built + prefill):.1f} matrix products a build')
    assert products <= 3 * 13 * (built + prefill)


@pytest.mark.parametrize('matched_only, bias_free', [(False, True), (True, True),
                                                      (False, False), (True, False)])
def test_the_fused_step_is_steps_one_to_three_one_product_at_a_time(cfg, matched_only,
                                                                    bias_free):
    """L1Axis.step applies one matrix per interval (_fuse); the same axis stepped as the
    module doc spells it (_step_unfused) on the same jittered stamps, states and references,
    with the clamp of σ̂ active now and then, gives the same u_a, x̂, σ̂ and filter states
    to rounding, across a reset part-way."""
    aug = L1Augmentation.from_config(cfg, matched_only=matched_only,
                                     bias_free_control=bias_free)
    ref_aug = L1Augmentation.from_config(cfg, matched_only=matched_only,
                                         bias_free_control=bias_free)
    fused, plain = aug.axes['pitch'], ref_aug.axes['pitch']
    rng = np.random.default_rng(5)
    intervals = jittered_intervals(fused.design.t_s, 600)
    clamped = 0
    for i, dt in enumerate(intervals):
        x = rng.normal(0.0, 0.02, 4) + (0.3 if i % 97 == 50 else 0.0)   # a kick: clamps σ̂
        r = float(rng.normal(0.0, 0.05))
        if i == 300:
            fused.reset()
            plain.reset()
        u_f = fused.step(x, r, dt)
        u_p = plain._step_unfused(x, r, dt)
        assert u_f == pytest.approx(u_p, rel=1e-9, abs=1e-12)
        for got, want in ((fused.x_hat, plain.x_hat), (fused.sigma, plain.sigma),
                          (fused._z_m, plain._z_m), (fused._z_u, plain._z_u),
                          (fused._s_ctl, plain._s_ctl)):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        clamped += bool(np.any(np.abs(fused.sigma) >= fused.sigma_limit))
    assert fused.disturbance_nm == pytest.approx(plain.disturbance_nm, rel=1e-9, abs=1e-12)
    assert clamped > 0                  # the clamp, the one non-linear part, was exercised
    with pytest.raises(AttributeError):   # built into the step table: fixed at construction
        fused.matched_only = not matched_only

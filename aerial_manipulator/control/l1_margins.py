"""Robustness of one L1 axis: the loop broken at the augmentation input, with what its model
leaves out — the real inertia, the motor lag and the graph's latency.

The L1 controller (:class:`~aerial_manipulator.control.l1.L1Axis` with its clamps inactive)
is a linear time-invariant sampled system from the measured state x_k = [θ, q, x_I1, x_I2]
to u_a,k. Per sample (T_s), with c = U σ̂ the bias-free control input (``U`` the *unbias*
matrix, module doc of :mod:`.l1`; identity for the thesis-literal law):

.. math::
    \\hat x_k = A_d \\hat x_{k-1} + B_{d,m}(u_{k-1} + σ̂_{1,k-1}) + B_{d,um} σ̂_{2,k-1}

    z_k = F z_{k-1} + G c_{k-1}, \\qquad σ̂_k = K(\\hat x_k - x_k), \\qquad
    u_k = -H z_k

so ξ_k = [x̂, z_m, z_u, σ̂, u]_k = A_c ξ_{k-1} + B_c x_k, u_k = C_c ξ_k (no feedthrough:
u_k uses σ̂ up to k−1). The plant is the baseline closed loop on the *true* axis inertia J
with the motor lag 1/(τ s + 1) (the moment state m, ṁ = (u_b + u_a − m)/τ), the augmentation
held over each sample (exact ZOH) and a further pure delay d (graph latency: the
augmentation reaches the mixer d after the sample it was computed from). The open loop at
the augmentation input is L(z) = −C_c (I − A_c z⁻¹)⁻¹ B_c · P(z) · e^{−jωd}, negative
feedback. :func:`l1_loop_margins` sweeps ω up to Nyquist and returns, over every crossover
|L| = 1, the smallest delay margin PM/ω_c (the extra latency that makes the loop unstable)
and the phase margin there, after checking with the closed loop's eigenvalues (d rounded to
whole samples) that the nominal loop is stable.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.control.l1_design import L1Design, zoh_matrices


def _controller(design: L1Design, *, bias_free: bool = True):
    """(A_c, B_c, C_c) of the L1 controller at T_s (module doc)."""
    g = design
    ad, bd = zoh_matrices(g.a_m, g.predictor_input, g.t_s)
    fm, fu = g.matched_filter.zoh(g.t_s), g.unmatched_filter.zoh(g.t_s)
    b_all = np.hstack([g.b_m, g.b_um])
    unb = np.linalg.solve(b_all, np.linalg.solve(ad, b_all)) if bias_free else np.eye(4)
    nm, nu = fm.a.shape[0], fu.a.shape[0]
    n = 4 + nm + nu + 4 + 1
    ix, im, iu, isg, iu_ = 0, 4, 4 + nm, 4 + nm + nu, n - 1
    a = np.zeros((n, n))
    a[ix:im, ix:im] = ad
    a[ix:im, iu_] = bd[:, 1]
    a[ix:im, isg] = bd[:, 1]
    a[ix:im, isg + 1:isg + 4] = bd[:, 2:]
    a[im:iu, im:iu] = fm.a
    a[im:iu, isg:isg + 4] = np.outer(fm.b[:, 0], unb[0])
    a[iu:isg, iu:isg] = fu.a
    a[iu:isg, isg:isg + 4] = fu.b @ unb[1:]
    k = g.adaptation_gain
    a[isg:isg + 4] = k @ a[ix:im]                     # σ̂_k = K x̂_k − K x_k
    b = np.zeros((n, 4))
    b[isg:isg + 4] = -k
    a[iu_] = -(fm.c[0] @ a[im:iu]) - (fu.c[0] @ a[iu:isg])
    c = np.zeros((1, n))
    c[0, iu_] = 1.0
    return a, b, c


def _plant(j, gains: dict, tau_s: float, t_s: float):
    """ZOH (A_p, B_p) of [θ, q, x_I1, x_I2, m] driven by u_a; output the first four."""
    kp1, ki1, kp2, ki2, kd = (gains[n] for n in ('k_p1', 'k_i1', 'k_p2', 'k_i2', 'k_d'))
    ub = np.array([-kp1 * kp2, kp1 * (kd - 1.0), ki1, kp1 * ki2, 0.0])
    a = np.array([[0.0, 1.0, 0.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0, 1.0 / j],
                  [-kp2, kd - 1.0, 0.0, ki2, 0.0],
                  [-1.0, 0.0, 0.0, 0.0, 0.0],
                  ub / tau_s - np.array([0, 0, 0, 0, 1.0 / tau_s])])
    b = np.array([[0.0], [0.0], [0.0], [0.0], [1.0 / tau_s]])
    return zoh_matrices(a, b, t_s)


def _response(a, b, c, zs, *, shift: bool):
    n = a.shape[0]
    out = np.empty((zs.size, c.shape[0], b.shape[1]), dtype=complex)
    for i, z in enumerate(zs):
        m = (np.eye(n) - a / z) if shift else (z * np.eye(n) - a)
        out[i] = c @ np.linalg.solve(m, b)
    return out


def closed_loop_stable(design: L1Design, j: float, gains: dict, *, tau_s: float,
                       delay_samples: int = 0, bias_free: bool = True) -> bool:
    """Eigenvalues of plant + L1 (u delayed by ``delay_samples`` whole samples) inside |z| < 1."""
    ac, bc, cc = _controller(design, bias_free=bias_free)
    ap, bp = _plant(j, gains, tau_s, design.t_s)
    npl, nc, dly = ap.shape[0], ac.shape[0], int(delay_samples)
    n = npl + nc + dly
    m = np.zeros((n, n))
    # X_k = [s_k, ξ_k, u_{k-1} … u_{k-dly}]; s_{k+1} = A_p s_k + B_p u_{k-dly},
    # ξ_{k+1} = A_c ξ_k + B_c x_{k+1}, u_k = C_c ξ_k
    m[:npl, :npl] = ap
    m[npl:npl + nc, npl:npl + nc] = ac
    if dly == 0:
        # s_k = A_p s + B_p u_{k-1} (u_{k-1} = C_c ξ_{k-1})
        m[:npl, npl:npl + nc] = bp @ cc
    else:
        m[:npl, npl + nc + dly - 1] = bp[:, 0]
        m[npl + nc, npl:npl + nc] = cc[0]
        for i in range(1, dly):
            m[npl + nc + i, npl + nc + i - 1] = 1.0
    m[npl:npl + nc] += bc @ np.hstack([np.eye(4), np.zeros((4, 1))]) @ m[:npl]
    return bool(np.max(np.abs(np.linalg.eigvals(m))) < 1.0)


def l1_loop_margins(design: L1Design, j: float, gains: dict, *, tau_s: float,
                    delay_s: float = 0.0, bias_free: bool = True, points: int = 3000) -> dict:
    """Smallest delay margin (s) over the crossovers of L (module doc), its crossover (rad/s)
    and phase margin (deg), and ``stable`` (nominal closed loop, delay rounded to samples)."""
    t = design.t_s
    w = np.logspace(-1, math.log10(0.999 * math.pi / t), points)
    zs = np.exp(1j * w * t)
    ac, bc, cc = _controller(design, bias_free=bias_free)
    ap, bp = _plant(j, gains, tau_s, t)
    hc = _response(ac, bc, cc, zs, shift=True)[:, 0, :]
    cp = np.hstack([np.eye(4), np.zeros((4, 1))])
    hp = _response(ap, bp, cp, zs, shift=False)[:, :, 0]
    loop = -np.einsum('ij,ij->i', hc, hp) * np.exp(-1j * w * delay_s)
    mag = np.abs(loop)
    cross = np.nonzero(np.diff(np.sign(mag - 1.0)) != 0)[0]
    best = {'delay_margin_s': math.inf, 'crossover_rad_s': math.nan,
            'phase_margin_deg': math.nan}
    for i in cross:
        pm = (math.degrees(float(np.angle(loop[i]))) + 180.0) % 360.0
        dm = math.radians(pm) / float(w[i])
        if dm < best['delay_margin_s']:
            best = {'delay_margin_s': dm, 'crossover_rad_s': float(w[i]),
                    'phase_margin_deg': pm if pm <= 180.0 else pm - 360.0}
    best['stable'] = closed_loop_stable(design, j, gains, tau_s=tau_s,
                                        delay_samples=round(delay_s / t), bias_free=bias_free)
    return best

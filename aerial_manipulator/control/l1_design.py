"""Design of the L1 augmentation (thesis 3.4): the closed loop it assumes, checks, filters.

The runtime (predictor, adaptation, filter stepping) is :mod:`aerial_manipulator.control.l1`;
this module computes everything that is fixed at start-up and refuses to start with a reason
(:class:`~aerial_manipulator.errors.StartupError`).

The baseline closed loop (eq. 3.4), derived
-------------------------------------------
With x = [θ, q, x_I1, x_I2] (rad, rad/s, rad, rad·s), r = θ_c, the rigid axis
J_0 q̇ = u_b + u_a + f_1 and the baseline law eq. 3.1 (:mod:`.pi_baseline`),

.. math::
    \\dot x_{I2} = \\theta_c - \\theta, \\qquad
    \\dot x_{I1} = q_c - q = -k_{P2}\\theta + (k_D - 1) q + k_{I2} x_{I2} + k_{P2}\\theta_c

    J_0 \\dot q = k_{P1}(q_c - q) + k_{I1} x_{I1}
      = -k_{P1}k_{P2}\\theta + k_{P1}(k_D - 1) q + k_{I1} x_{I1} + k_{P1}k_{I2} x_{I2}
        + k_{P1}k_{P2}\\theta_c

so that

.. math::
    A_m = \\begin{bmatrix} 0 & 1 & 0 & 0 \\\\
      -\\frac{k_{P1}k_{P2}}{J_0} & \\frac{k_{P1}(k_D - 1)}{J_0} & \\frac{k_{I1}}{J_0} &
      \\frac{k_{P1}k_{I2}}{J_0} \\\\ -k_{P2} & k_D - 1 & 0 & k_{I2} \\\\ -1 & 0 & 0 & 0
    \\end{bmatrix}, \\quad
    B_r = \\begin{bmatrix} 0 \\\\ \\frac{k_{P1}k_{P2}}{J_0} \\\\ k_{P2} \\\\ 1 \\end{bmatrix},
    \\quad B_m = \\begin{bmatrix} 0 \\\\ \\frac{1}{J_0} \\\\ 0 \\\\ 0 \\end{bmatrix}

The thesis prints A_m(2,2) = k_P1 k_D / J_0; the −q inside q_c − q makes it k_P1(k_D − 1)/J_0,
in agreement with its own row 3. The tests compare these matrices with a finite-difference
linearisation of :class:`~aerial_manipulator.control.pi_baseline.PIBaseline` on a rigid body.
J_0 is the thesis' airframe inertia in its model; here the caller chooses it
(:meth:`~aerial_manipulator.control.l1.L1Augmentation.from_config`: by default the *whole*
vehicle's, arm held rigid, at the centre of the payload range — the airframe alone is 2.2×
lighter than the plant the baseline moves, and an L1 designed on it loses control with 10 g
at the tip, :mod:`.l1_margins`). What the nominal model still misses (pose, payload, motor
lag) is what σ̂ is there to absorb.

The integrator zeros of H_1, and how C H_1⁻¹ H_2 is kept stable
---------------------------------------------------------------
Eliminating the integrators, θ/u = H_1(s) = s² / (J_0 Δ(s)) with Δ(s) = det(sI − A_m): the two
baseline integrators put **a double zero at s = 0** in H_1 (a constant torque cannot move θ at
DC: the integrators take it up). H_1 is then not minimum-phase in the strict sense, and the
thesis' H_1⁻¹H_2 = J_0 N_2(s)/s² has a double pole at the origin, so C·H_1⁻¹H_2 would be
unstable for any C with C(0) = 1. We keep the thesis' structure and make the inverse causal and
stable by moving the zeros at the origin to −ω_z in H_1 before inverting,

.. math:: H_1^{-1} \\to H_1^{-1}\\,\\frac{s^k}{(s + ω_z)^k}, \\qquad
          C H_1^{-1} H_2 = \\frac{ω^n J_0 N_2(s)}{(s + ω)^n (s + ω_z)^k N_{1r}(s)}

exact above ω_z. (At DC no bounded torque can cancel an unmatched constant acting on θ through
the attitude integrator: the baseline's x_I2 would integrate any residual θ error without end.)
Any other zero of H_1 with Re ≥ 0 refuses start-up. The product must be strictly proper, i.e.
n > deg N_2 − deg N_1 (n ≥ 2 here), so σ̂'s steps never pass straight to the torque.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# scipy.linalg and scipy.signal are imported where a design uses them: every process that
# imports the L1 package for its payload estimator (feedforward_node) paid ~0.5 s of
# start-up for them, a design is made once, at a node's start.
from aerial_manipulator.errors import StartupError

#: Output θ of the axis model: C_m = [1, 0, 0, 0].
C_M = np.array([[1.0, 0.0, 0.0, 0.0]])

#: Default ω_z as a fraction of the slowest |Re λ(A_m)|. On the pitch tune (λ_min = 1.24
#: rad/s) 1/4 halves the peak θ error from a constant θ̇- or x_I1-channel disturbance, at the
#: price of a slower tail (its integrated error grows ~13 %); ω_z = λ_min gives only ~15 %
#: peak reduction. The test prints the factors.
INTEGRATOR_ZERO_FRACTION = 0.25


def closed_loop_matrices(j0: float, k_p1: float, k_i1: float, k_p2: float, k_i2: float,
                         k_d: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_m (4×4), B_r (4×1), B_m (4×1) of eq. 3.4 for one axis (derivation in the module doc).

    ``j0`` kg·m²; gains as in :class:`~aerial_manipulator.control.pi_baseline.PIGains`.
    """
    a_m = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k_p1 * k_p2 / j0, k_p1 * (k_d - 1.0) / j0, k_i1 / j0, k_p1 * k_i2 / j0],
        [-k_p2, k_d - 1.0, 0.0, k_i2],
        [-1.0, 0.0, 0.0, 0.0],
    ])
    b_r = np.array([[0.0], [k_p1 * k_p2 / j0], [k_p2], [1.0]])
    b_m = np.array([[0.0], [1.0 / j0], [0.0], [0.0]])
    return a_m, b_r, b_m


@dataclass(frozen=True)
class DiscreteLTI:
    """x[k+1] = a x[k] + b u[k], y[k] = c x[k] + d u[k] (ZOH of a continuous system)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class ContinuousLTI:
    """ẋ = a x + b u, y = c x + d u."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def zoh(self, dt: float) -> DiscreteLTI:
        """Exact zero-order-hold discretisation over ``dt`` s (one block matrix exponential)."""
        a, b = zoh_matrices(self.a, self.b, dt)
        return DiscreteLTI(a, b, self.c, self.d)


def zoh_matrices(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A dt}, ∫₀^{dt} e^{Aτ} dτ B) from expm([[A, B], [0, 0]] dt)."""
    n, m = a.shape[0], b.shape[1]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a
    blk[:n, n:] = b
    import scipy.linalg
    e = scipy.linalg.expm(blk * dt)
    return e[:n, :n], e[:n, n:]


def observable_form(den: np.ndarray, nums: np.ndarray) -> ContinuousLTI:
    """Observable canonical realisation of y = Σ_j N_j(s)/D(s) u_j (strictly proper).

    ``den``: coefficients of D, highest power first, any leading coefficient; ``nums``:
    (m, ≤ deg D) numerator coefficients, highest power first. Observable by construction,
    so minimal whenever no root of D is a common root of all N_j.
    """
    den = np.atleast_1d(np.asarray(den, dtype=float))
    lead = den[0]
    a_coef = den[1:] / lead
    n = a_coef.size
    nums = np.atleast_2d(np.asarray(nums, dtype=float)) / lead
    big = np.nonzero(np.abs(nums).max(axis=0) > 1e-9 * max(np.abs(nums).max(), 1e-300))[0]
    nums = nums[:, big[0]:] if big.size else nums[:, -1:]
    if nums.shape[1] > n:
        raise StartupError(f'transfer function of order {n} is not strictly proper')
    b = np.zeros((n, nums.shape[0]))
    b[n - nums.shape[1]:, :] = nums.T
    a = np.zeros((n, n))
    a[:, 0] = -a_coef
    a[:-1, 1:] = np.eye(n - 1)
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    return ContinuousLTI(a, b, c, np.zeros((1, nums.shape[0])))


def _trim(p: np.ndarray, scale: float) -> np.ndarray:
    """Drop leading coefficients that are round-off relative to ``scale``."""
    p = np.asarray(p, dtype=float)
    keep = np.nonzero(np.abs(p) > 1e-9 * scale)[0]
    return p[keep[0]:] if keep.size else np.zeros(1)


@dataclass(frozen=True)
class L1Design:
    """Everything one axis' L1 augmentation fixes at start-up.

    Attributes: a_m, b_r, b_m, b_um (4×3, orthonormal, B_mᵀB_um = 0), t_s (s);
    predictor (ZOH over t_s, input [r, u_a + σ̂₁, σ̂₂]); adaptation_gain K (4×4) with
    σ̂ = K x̃ = −[B_m B_um]⁻¹ Φ(T_s)⁻¹ e^{A_m T_s} x̃; matched_filter C(s) (input σ̂₁,
    output C σ̂₁); unmatched_filter C H₁⁻¹H₂ (input σ̂₂ (3,), output in N·m); h1_zeros
    (the zeros of H₁, rad/s); integrator_zero_rad_s ω_z; filter_bandwidth_rad_s, filter_order.
    """

    a_m: np.ndarray
    b_r: np.ndarray
    b_m: np.ndarray
    b_um: np.ndarray
    t_s: float
    predictor_input: np.ndarray
    phi: np.ndarray
    adaptation_gain: np.ndarray
    matched_filter: ContinuousLTI
    unmatched_filter: ContinuousLTI
    h1_zeros: np.ndarray
    integrator_zero_rad_s: float
    filter_bandwidth_rad_s: float
    filter_order: int

    def adaptation_gain_for(self, dt: float) -> np.ndarray:
        """K(dt) = −[B_m B_um]⁻¹ Φ(dt)⁻¹ e^{A_m dt} for a step of ``dt`` s."""
        return _adaptation_gain(self.a_m, np.hstack([self.b_m, self.b_um]), dt)[1]


def _adaptation_gain(a_m, b_all, t_s) -> tuple[np.ndarray, np.ndarray]:
    """(Φ(T_s), K): Φ = A_m⁻¹(e^{A T_s} − I) = ∫₀^{T_s} e^{Aτ}dτ, K = −B⁻¹ Φ⁻¹ e^{A T_s}."""
    e_at, phi = zoh_matrices(a_m, np.eye(4), t_s)
    gain = -np.linalg.solve(b_all, np.linalg.solve(phi, e_at))
    return phi, gain


def _check_inputs(a_m, b_m, t_s, omega, order) -> None:
    if not (math.isfinite(t_s) and t_s > 0.0):
        raise StartupError(f'T_s (adaptation period) must be > 0 s, got {t_s!r}')
    eig = np.linalg.eigvals(a_m)
    if not np.all(eig.real < 0.0):
        raise StartupError('A_m is not Hurwitz: eigenvalues '
                           f'{np.array2string(eig, precision=3)}; check the baseline gains')
    if not (math.isfinite(omega) and omega > 0.0) or order < 1:
        raise StartupError(f'filter C(s) = (ω/(s+ω))^n is not stable: ω = {omega!r} rad/s, '
                           f'n = {order!r} (need ω > 0, n >= 1)')
    if not np.any(b_m):
        raise StartupError('B_m is zero: the augmentation has no control authority')


def _h1_parts(a_m, b_m, c_m, b_um):
    """Numerators of H₁ (N₁) and H₂ (N₂, 3 rows) over the common det(sI − A_m)."""
    import scipy.signal
    n1 = scipy.signal.ss2tf(a_m, b_m, c_m, np.zeros((1, 1)))[0][0]
    n2 = np.vstack([scipy.signal.ss2tf(a_m, b_um[:, [j]], c_m, np.zeros((1, 1)))[0][0]
                    for j in range(b_um.shape[1])])
    scale = max(np.max(np.abs(n1)), 1e-300)
    return _trim(n1, scale), n2


def _split_zeros(n1: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """(all zeros, k zeros at the origin, the other zeros) of the H₁ numerator."""
    zeros = np.roots(n1) if n1.size > 1 else np.zeros(0, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(zeros)))) if zeros.size else 1.0
    at_origin = np.abs(zeros) < 1e-6 * scale
    return zeros, int(np.count_nonzero(at_origin)), zeros[~at_origin]


def design_l1_axis(a_m, b_r, b_m, *, sample_period_s: float, filter_bandwidth_rad_s: float,
                   filter_order: int, c_m=C_M, integrator_zero_rad_s: float | None = None
                   ) -> L1Design:
    """Design one axis of the L1 augmentation (thesis 3.4) and run the start-up checks.

    Parameters
    ----------
    a_m, b_r, b_m : array_like
        4×4, 4×1, 4×1 from :func:`closed_loop_matrices` (or any model of that shape).
    sample_period_s : float
        T_s, s: the adaptation and predictor step.
    filter_bandwidth_rad_s, filter_order : float, int
        ω and n of C(s) = (ω/(s + ω))ⁿ, C(0) = 1.
    c_m : array_like, optional
        1×4 output matrix, default θ.
    integrator_zero_rad_s : float, optional
        ω_z replacing H₁'s zeros at s = 0 in its inverse (module doc); default
        ``INTEGRATOR_ZERO_FRACTION`` × the magnitude of A_m's slowest eigenvalue.

    Raises
    ------
    StartupError
        T_s ≤ 0; A_m not Hurwitz; C(s) not stable; H₁ not minimum-phase (a zero off the origin
        with Re ≥ 0); C H₁⁻¹H₂ not strictly proper.
    """
    a_m = np.asarray(a_m, dtype=float)
    b_r = np.asarray(b_r, dtype=float).reshape(4, 1)
    b_m = np.asarray(b_m, dtype=float).reshape(4, 1)
    c_m = np.asarray(c_m, dtype=float).reshape(1, 4)
    t_s, omega, order = float(sample_period_s), float(filter_bandwidth_rad_s), int(filter_order)
    _check_inputs(a_m, b_m, t_s, omega, order)
    import scipy.linalg
    b_um = scipy.linalg.null_space(b_m.T)
    b_all = np.hstack([b_m, b_um])
    phi, gain = _adaptation_gain(a_m, b_all, t_s)
    n1, n2 = _h1_parts(a_m, b_m, c_m, b_um)
    zeros, k, others = _split_zeros(n1)
    if np.any(others.real >= 0.0):
        raise StartupError('H1 = C_m (sI - A_m)^-1 B_m is not minimum-phase: zeros '
                           f'{np.array2string(zeros, precision=3)} (one with Re >= 0 off s = 0)')
    w_z = (INTEGRATOR_ZERO_FRACTION * float(np.min(np.abs(np.linalg.eigvals(a_m).real)))
           if integrator_zero_rad_s is None else float(integrator_zero_rad_s))
    if not (math.isfinite(w_z) and w_z > 0.0):
        raise StartupError(f'integrator_zero_rad_s must be > 0, got {w_z!r}')
    n1_mp = n1[0] * np.real(np.poly(np.concatenate([others, np.full(k, -w_z)])))
    filt_den = np.real(np.poly(np.full(order, -omega)))
    deg_n2 = max(_trim(row, np.max(np.abs(n2))).size - 1 for row in n2)
    if deg_n2 >= order + n1_mp.size - 1:
        raise StartupError('C(s) H1^-1(s) H2(s) is not strictly proper: filter_order '
                           f'n = {order} is too low (need n > deg N2 - deg N1)')
    matched = observable_form(filt_den, [[omega ** order]])
    unmatched = observable_form(np.polymul(filt_den, n1_mp), omega ** order * n2)
    pred_in = np.hstack([b_r, b_m, b_um])
    return L1Design(a_m, b_r, b_m, b_um, t_s, pred_in, phi, gain, matched, unmatched,
                    zeros, w_z, omega, order)

"""L1 adaptive augmentation of the PI baseline (thesis 3.4), per attitude axis, and a payload
mass estimate from its σ̂ (beyond the thesis).

Per configured axis (``l1.axes``; pitch in the thesis) with x = [θ, q, x_I1, x_I2]
(rad, rad/s, rad, rad·s), r = θ_c (rad), the design (:mod:`.l1_design`: A_m, B_r, B_m, B_um,
filters, start-up checks) runs, every sample i at t_i with Δ = t_i − t_{i−1}:

1. **Predictor** (eq. 3.5), integrated exactly over Δ with its inputs held:
   x̂_i = e^{A_m Δ} x̂_{i−1} + ∫₀^Δ e^{A_m τ}dτ [B_r r + B_m(u_a + σ̂₁) + B_um σ̂₂]_{i−1}.
   Its u_a is the one this object returned at i−1 (the applied augmentation). x̂_0 = x_0.
2. **Adaptation** (eq. 3.6), piecewise constant:
   σ̂_i = −[B_m B_um]⁻¹ Φ(Δ)⁻¹ e^{A_m Δ} x̃_i, x̃ = x̂ − x, Φ(T) = A_m⁻¹(e^{A_m T} − I)
   (the thesis labels this Φ⁻¹), evaluated on the sample grid (*irregular stamps*). σ̂ assigns
   the whole prediction error to one step's disturbance (with no new disturbance x̃ would
   vanish at the next sample).
   **Bound**: σ̂₁ is clamped to ±``l1.sigma_limit_nm`` (N·m); each σ̂₂ component (units of the
   state derivative along the orthonormal B_um: rad/s or rad) to ±sigma_limit/(J_0 ω), the
   rate change the matched limit can make within the filter's time constant.
   *Bias*: for a constant matched torque d, x̃ settles at −Φ(T_s)B_m d and σ̂ at
   [B_m B_um]⁻¹ e^{A_m T_s} B_m d, so σ̂₁ → e^{A_m T_s}₍₂,₂₎ d ≈ (1 − k_P1 T_s/J_0) d (4 % low
   at 500 Hz, the rest sits in σ̂₂) — the law cancels the error *propagated* over the next
   step. Undoing the propagation, σ̂_c = [B_m B_um]⁻¹ e^{−A_m Δ}[B_m B_um] σ̂
   (= −[B_m B_um]⁻¹Φ(Δ)⁻¹x̃), gives exactly d. **Deviation**: by default the control law is
   driven by σ̂_c (``bias_free_control=True``); fed with σ̂ as the thesis prints, u_a settles
   ~5 % short of −d at 500 Hz (~20 % at 100 Hz) and the baseline's integrators must carry the
   rest — the test shows both. The predictor always uses σ̂ (eq. 3.5/3.6 unchanged).
   ``disturbance_nm`` (for ``l1/disturbance`` and the payload estimate) is σ̂_c's first entry.
3. **Control law** (eq. 3.7 with C(s) = (ω/(s+ω))ⁿ): u_a = −C(s)σ̂₁ − C(s)H₁⁻¹(s)H₂(s)σ̂₂,
   with σ̂ replaced by its bias-free σ̂_c by default (step 2, *bias*); both filters strictly
   proper, stepped as the exact ZOH discretisation of their minimal realisations, so u_a at
   t_i depends on σ̂ up to i−1 (the sampled continuous law).
   **Matched-only** mode drops the second term (σ̂₂ still enters the predictor, so that σ̂₁
   is not polluted by unmatched prediction error).

**Irregular stamps.** The thesis' law is piecewise constant at a fixed T_s (3.4); a real
vehicle's stamps are not on a grid (jitter, gaps, 100 Hz log blocks on a 500 Hz design). Every
Δ is therefore taken on the grid of :mod:`.sample_grid`: m = round((t_i − τ_{i−1})/q) quanta
q = T_s/20 (100 µs at 500 Hz), the predictor clock τ carried so that τ_i − t_i ∈ ±q/2 never
accumulates, and steps 1–3 use the exact ZOH matrices of Δ_q = m q, built once per m
(:class:`~.sample_grid.StepTable`; intervals up to :data:`PREFILL_PERIODS` T_s at start-up, a
look-up < 1 µs). An interval first met while running (a 100 Hz stream, the longer interval
after a shed sample) is built from the binary powers of :class:`~.sample_grid.GridPowers`:
≤ 13 products of the three ZOH block matrices and two 4×4 solves (~0.1–0.3 ms), no matrix
exponential, whatever m. The cost per update is then bounded for any stamp pattern; a stream on
an exact grid of T_s multiples (sim_node, the bridge's 10 ms) has Δ_q = Δ: the law is the
exact one. *Accuracy cost* on irregular stamps, to first order, per sample (ε = τ − t ∈ ±q/2,
δ = Δ_q − Δ = ε_i − ε_{i−1} ∈ ±q): x̂ is the prediction for τ_i compared with x measured at
t_i, so x̃ carries an extra ẋ ε_i, and the gain of Δ_q is applied to an error grown over Δ,
so σ̂ (≈ −[B_m B_um]⁻¹ x̃/Δ) is off by [B_m B_um]⁻¹ ẋ ε_i/Δ plus a relative δ/Δ — ≤ 5 % per
sample at Δ = T_s, zero-mean (ε is spread uniformly by the carried residual), then low-passed
by C(s) before it reaches u_a. Measured on the linear pitch plant with ±30 % jitter and 2×/5×
gaps against the exact discretisation of every Δ on the same stamps (``test_control_l1.py``):
σ̂_c differs by ~4 % of the disturbance rms per sample, its mean by < 0.1 %, u_a by < 0.5 %.
(Irregular sampling itself, exactly discretised, already spreads the per-sample σ̂_c by
~20 % around d: σ̂ of one interval compensates the propagation over the next, whose length
is not known yet.)

The output is a body moment (u_φ, u_θ, u_ψ), N·m, zero on axes not configured, to be added to
the baseline moment before mixing. Cross-coupling (I_xz, gyroscopic terms) is not in the
per-axis model: it is part of what σ̂ absorbs.

Over 400 lines: the per-axis law and the payload estimate built on its σ̂ share the
axis state and its derivation.
"""
from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from aerial_manipulator.checks import finite_array, finite_scalar, positive_scalar
from aerial_manipulator.control.l1_design import (C_M, L1Design, closed_loop_matrices,
                                                  design_l1_axis, zoh_matrices)
from aerial_manipulator.control.pi_baseline import AXES, PIGains
from aerial_manipulator.control.sample_grid import GridPowers, SampleGrid, StepTable
from aerial_manipulator.control.sizing import DESIGN_PAYLOAD_KG
from aerial_manipulator.errors import InputError
from aerial_manipulator.model.manipulator import ArmModel, ArmParams
from aerial_manipulator.model.vehicle_inertia import vehicle_inertia

__all__ = ['C_M', 'L1Axis', 'L1Augmentation', 'L1Design', 'PayloadEstimate', 'PayloadEstimator',
           'SigmaHat', 'closed_loop_matrices', 'design_l1_axis']

#: Longest interval an update accepts, s (:meth:`L1Augmentation.update`).
MAX_DT_S = 1.0
#: Intervals up to this many T_s are discretised at start-up (40 builds): a jittered 500 Hz
#: stream and its 2× gaps never build at run time; longer intervals build on first use.
PREFILL_PERIODS = 2


class SigmaHat(NamedTuple):
    """σ̂ of one axis: matched σ̂₁ (N·m), unmatched σ̂₂ (3,) in B_um coordinates, and
    ``disturbance_nm``, the constant matched torque that σ̂ implies (module doc, *bias*)."""

    matched_nm: float
    unmatched: np.ndarray
    disturbance_nm: float


class _Discrete(NamedTuple):
    a: np.ndarray           # e^{A_m Δ}
    b: np.ndarray           # ∫ e^{A_m τ} dτ [B_r B_m B_um]
    gain: np.ndarray        # −[B_m B_um]⁻¹ Φ(Δ)⁻¹ e^{A_m Δ}
    unbias: np.ndarray      # [B_m B_um]⁻¹ e^{−A_m Δ} [B_m B_um]
    fm_a: np.ndarray
    fm_b: np.ndarray
    fu_a: np.ndarray
    fu_b: np.ndarray
    fused: np.ndarray       # one step's linear part, all at once (L1Axis._fuse)


def _generators(g: L1Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ZOH block generators [[A, B], [0, 0]] of the predictor (B = [predictor input | I],
    so that its exponential also holds Φ(Δ) = ∫₀^Δ e^{A_m τ}dτ), the matched and the
    unmatched filter."""
    n = g.a_m.shape[0]
    out = []
    for a, b in ((g.a_m, np.hstack([g.predictor_input, np.eye(n)])),
                 (g.matched_filter.a, g.matched_filter.b),
                 (g.unmatched_filter.a, g.unmatched_filter.b)):
        k = a.shape[0] + b.shape[1]
        blk = np.zeros((k, k))
        blk[:a.shape[0], :a.shape[0]] = a
        blk[:a.shape[0], a.shape[0]:] = b
        out.append(blk)
    return tuple(out)


def _split(e: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(e^{AΔ}, ∫₀^Δ e^{Aτ}dτ B) from the block exponential of an n-state system."""
    return e[:n, :n], e[:n, n:]


class L1Axis:
    """The L1 augmentation of one axis: predictor, adaptation, filter (module doc, steps 1–3)."""

    def __init__(self, design: L1Design, *, sigma_limit_nm: float, j0: float,
                 matched_only: bool = False, bias_free_control: bool = True) -> None:
        self.design = design
        self._matched_only = bool(matched_only)   # baked into the step table (_fuse)
        self.bias_free_control = bool(bias_free_control)
        self.sigma_limit = np.empty(4)
        self.sigma_limit[0] = positive_scalar('sigma_limit_nm', sigma_limit_nm)
        self.sigma_limit[1:] = sigma_limit_nm / (positive_scalar('j0', j0)
                                                 * design.filter_bandwidth_rad_s)
        self._fm_c = design.matched_filter.c[0]
        self._fu_c = design.unmatched_filter.c[0]
        self._nzm = 4 + design.matched_filter.a.shape[0]             # end of z_m in w
        self._nz = self._nzm + design.unmatched_filter.a.shape[0]   # end of z_u in w
        grid = SampleGrid(design.t_s, max(MAX_DT_S, design.t_s))
        self._powers = tuple(GridPowers(g, grid.quantum_s, grid.max_steps)
                             for g in _generators(design))
        self.table = StepTable(grid, self._discretise_on_grid)
        self.table.prefill(PREFILL_PERIODS * grid.steps_per_period)
        self.reset()

    @property
    def matched_only(self) -> bool:
        """Whether the control law drops its unmatched term; fixed at construction (the step
        table's fused matrices hold it)."""
        return self._matched_only

    def reset(self) -> None:
        """Forget the predictor, σ̂ and the filter states; the next update restarts at x̂ = x.

        The state a step reads is ``_w`` (:meth:`_fuse`), written by each step;
        ``x_hat``, ``sigma``, ``u_a`` and the filter states are what the last step left,
        for reading: assigning them does not change the next step."""
        self.x_hat = np.zeros(4)
        self.sigma = np.zeros(4)
        self._s_ctl = np.zeros(4)
        self.u_a = 0.0
        self._r = 0.0
        self._z_m = np.zeros(self.design.matched_filter.a.shape[0])
        self._z_u = np.zeros(self.design.unmatched_filter.a.shape[0])
        self._started = False
        self._last = self.table.get(self.table.grid.steps_per_period)

    def _discretise(self, dt: float) -> _Discrete:
        """Every matrix of one step of any ``dt`` s (three matrix exponentials): the exact
        reference the grid's steps are compared with."""
        g = self.design
        a, b = zoh_matrices(g.a_m, g.predictor_input, dt)
        fm = g.matched_filter.zoh(dt)
        fu = g.unmatched_filter.zoh(dt)
        gain = g.adaptation_gain if dt == g.t_s else g.adaptation_gain_for(dt)
        return self._step_of(dt, a, b, gain, (fm.a, fm.b), (fu.a, fu.b))

    def _discretise_on_grid(self, dt: float) -> _Discrete:
        """The same matrices for a grid interval ``dt`` = m q (built once per m by
        :attr:`table`) from the binary powers of :class:`~.sample_grid.GridPowers`: no matrix
        exponential, a cost bounded whatever m (module doc, *irregular stamps*)."""
        g, grid = self.design, self.table.grid
        m = int(round(dt / grid.quantum_s))
        pred, fm, fu = (p.exp(m) for p in self._powers)
        n, n_in = g.a_m.shape[0], g.predictor_input.shape[1]
        a, b, phi = pred[:n, :n], pred[:n, n:n + n_in], pred[:n, n + n_in:]
        if dt == g.t_s:
            gain = g.adaptation_gain
        else:
            gain = -np.linalg.solve(np.hstack([g.b_m, g.b_um]), np.linalg.solve(phi, a))
        return self._step_of(dt, a, b, gain, _split(fm, g.matched_filter.a.shape[0]),
                             _split(fu, g.unmatched_filter.a.shape[0]))

    def _step_of(self, dt, a, b, gain, fm, fu) -> _Discrete:
        """A :class:`_Discrete` from e^{A_m Δ}, its input matrix, K(Δ) and the filters'
        (a, b) pairs."""
        g = self.design
        b_all = np.hstack([g.b_m, g.b_um])
        unbias = np.linalg.solve(b_all, np.linalg.solve(a, b_all))
        fm_b = fm[1][:, 0]
        return _Discrete(a, b, gain, unbias, fm[0], fm_b, fu[0], fu[1],
                         self._fuse(a, b, gain, fm[0], fm_b, fu[0], fu[1]))

    def _fuse(self, a, b, gain, fm_a, fm_b, fu_a, fu_b) -> np.ndarray:
        """The linear part of one step as one matrix F (``_Discrete.fused``).

        Let w = [x̂, z_m, z_u, σ̂, c, r] be what the previous sample left: the prediction,
        the two filters' states, σ̂, the control law's input c (U σ̂ bias-free, else σ̂) and
        the reference. Steps 1–3 of the module doc over one interval are then:

        * x̂' = e^{A_m Δ} x̂ + ``b`` [r, u + σ̂₁, σ̂₂], where ``b`` = ∫₀^Δ e^{A_m τ}dτ [B_r B_m
          B_um] and u is the augmentation applied over the interval. u is the output of the
          previous sample, u = −c_m z_m − c_u z_u (without c_u z_u when matched-only), a
          linear function of w; this is why u itself is not part of w;
        * z_m' = A_fm z_m + b_fm c₁ and z_u' = A_fu z_u + B_fu c₂: step 3's filters,
          advanced by the previous sample's input;
        * σ̂' = clamp(K x̂' − K x), with K the adaptation gain of the interval;
        * c' = U σ̂' (or σ̂'), and u' = −c_m z_m' − c_u z_u', the new output.

        F maps w to [x̂', z_m', z_u', K x̂', u']: every term that is linear in w, the
        output included. What is left for :meth:`step` is K x, the clamp, U σ̂' and the new
        w: three products a step (two without the bias-free input), where
        :meth:`_step_unfused` forms ten. F is built once per interval, with the rest of
        :class:`_Discrete`; the matched-only choice is built into it."""
        n, nm, nu = a.shape[0], fm_a.shape[0], fu_a.shape[0]
        mo = 0.0 if self._matched_only else 1.0
        iz_m, iz_u, i_s, i_c, i_r = n, n + nm, n + nm + nu, n + nm + nu + 4, n + nm + nu + 8
        z_rows = n + nm + nu
        f = np.zeros((z_rows + n + 1, i_r + 1))
        # x̂' = a x̂ + b[:, 0] r + b[:, 1] (u + σ̂₁) + b[:, 2:] σ̂₂, u = −c_m z_m − mo c_u z_u
        f[:n, :n] = a
        f[:n, iz_m:iz_u] = -np.outer(b[:, 1], self._fm_c)
        f[:n, iz_u:i_s] = -mo * np.outer(b[:, 1], self._fu_c)
        f[:n, i_s:i_c] = b[:, 1:5]
        f[:n, i_r] = b[:, 0]
        f[iz_m:iz_u, iz_m:iz_u] = fm_a
        f[iz_m:iz_u, i_c] = fm_b
        f[iz_u:z_rows, iz_u:i_s] = fu_a
        f[iz_u:z_rows, i_c + 1:i_r] = fu_b
        f[z_rows:z_rows + n] = gain @ f[:n]
        f[-1] = -(self._fm_c @ f[iz_m:iz_u]) - mo * (self._fu_c @ f[iz_u:z_rows])
        return f

    def step(self, x: np.ndarray, r: float, dt: float) -> float:
        """Advance over ``dt`` s (on the sample grid: module doc, *irregular stamps*) to the
        measured state ``x`` (4,) for reference ``r`` (rad); return u_a, N·m. Inputs
        unchecked: :meth:`L1Augmentation.update` checks them. After the first sample a step
        is :attr:`_Discrete.fused` applied to the axis state (:meth:`_fuse`)."""
        if not self._started:
            self.table.grid.reset()
            d = self.table.get(self.table.grid.steps_per_period)
            self.x_hat = x.copy()
            self._started = True
            # σ̂ = clamp(K (x̂ − x)) = 0 here: x̂ starts at x; u from the filters' state
            self.sigma = np.zeros(4)
            self._s_ctl = np.zeros(4)
            u = -float(self._fm_c @ self._z_m)
            if not self.matched_only:
                u -= float(self._fu_c @ self._z_u)
        else:
            d = self.table.advance(dt)
            y = d.fused @ self._w
            k = self._nz
            # np.clip's result, without its Python wrapper (NaN propagates through both alike)
            self.sigma = np.minimum(np.maximum(y[k:k + 4] - d.gain @ x, -self.sigma_limit),
                                    self.sigma_limit)
            self._s_ctl = d.unbias @ self.sigma if self.bias_free_control else self.sigma
            self.x_hat = y[:4]
            self._z_m, self._z_u = y[4:self._nzm], y[self._nzm:k]
            u = float(y[-1])
        self._w = np.concatenate((self.x_hat, self._z_m, self._z_u, self.sigma, self._s_ctl,
                                  (r,)))
        self._last = d
        self.u_a = u
        self._r = r
        return u

    def _step_unfused(self, x: np.ndarray, r: float, dt: float) -> float:
        """:meth:`step` as steps 1–3 of the module doc spell it, one product at a time: the
        reference the fused step is tested against."""
        if not self._started:
            return self.step(x, r, dt)
        d = self.table.advance(dt)
        s = self.sigma
        v = np.array([self._r, self.u_a + s[0], s[1], s[2], s[3]])
        self.x_hat = d.a @ self.x_hat + d.b @ v
        c = self._s_ctl
        self._z_m = d.fm_a @ self._z_m + d.fm_b * c[0]
        self._z_u = d.fu_a @ self._z_u + d.fu_b @ c[1:]
        self.sigma = np.minimum(np.maximum(d.gain @ (self.x_hat - x), -self.sigma_limit),
                                self.sigma_limit)
        self._s_ctl = d.unbias @ self.sigma if self.bias_free_control else self.sigma
        u = -float(self._fm_c @ self._z_m)
        if not self.matched_only:
            u -= float(self._fu_c @ self._z_u)
        self._w = np.concatenate((self.x_hat, self._z_m, self._z_u, self.sigma, self._s_ctl,
                                  (r,)))
        self._last = d
        self.u_a = u
        self._r = r
        return u

    @property
    def disturbance_nm(self) -> float:
        """Matched torque (N·m) of a constant disturbance consistent with σ̂: first component
        of [B_m B_um]⁻¹ e^{−A_m Δ} [B_m B_um] σ̂ (module doc, *bias*)."""
        return float(self._last.unbias[0] @ self.sigma)


class L1Augmentation:
    """L1 augmentation on the configured axes (roll, pitch, yaw), thesis 3.4.

    Parameters
    ----------
    axes : dict
        Axis name ('roll' | 'pitch' | 'yaw') → :class:`L1Axis`.
    """

    def __init__(self, axes: dict[str, L1Axis]) -> None:
        for name in axes:
            if name not in AXES:
                raise InputError(f'axis must be one of {AXES}, got {name!r}')
        self.axes = dict(axes)
        self._rows = [(AXES.index(name), name, ax) for name, ax in self.axes.items()]

    @classmethod
    def from_config(cls, cfg, *, matched_only: bool = False, bias_free_control: bool = True,
                    integrator_zero_rad_s: float | None = None,
                    inertia: str = 'vehicle',
                    design_payload_kg: float | None = None) -> 'L1Augmentation':
        """Design every axis of ``cfg.l1.axes`` from ``cfg.baseline_pi`` and J_0; raises
        StartupError with the reason if one fails.

        ``inertia='vehicle'`` (default): J_0 = √(J_lo J_hi), the geometric centre of the range
        the augmentation must cover — J_lo the whole vehicle's principal inertia with the arm
        hanging and the modelled payload (the plant the baseline was designed on), J_hi the
        same with ``design_payload_kg`` more at the tip (default
        :data:`~aerial_manipulator.control.sizing.DESIGN_PAYLOAD_KG`, the thesis' 25 g), both
        from :func:`~aerial_manipulator.model.vehicle_inertia.vehicle_inertia`. The model is
        then off by the same factor (1.65 on pitch) either way, and the loop's delay margin
        (:mod:`.l1_margins`) is balanced between the two ends. ``'airframe'``: the
        airframe's I_xx, I_yy, I_zz, as the thesis' model.
        """
        gains = PIGains.from_config(cfg)
        if inertia == 'vehicle':
            extra = DESIGN_PAYLOAD_KG if design_payload_kg is None else float(design_payload_kg)
            modelled = cfg.manipulator.modelled_payload_kg
            lo = np.diag(vehicle_inertia(cfg, (0.0, 0.0), modelled))
            hi = np.diag(vehicle_inertia(cfg, (0.0, 0.0), modelled + extra))
            j = dict(zip(AXES, (float(v) for v in np.sqrt(lo * hi))))
        elif inertia == 'airframe':
            a = cfg.quadrotor.inertia_kg_m2
            j = {'roll': a.xx, 'pitch': a.yy, 'yaw': a.zz}
        else:
            raise InputError(f"inertia must be 'vehicle' or 'airframe', got {inertia!r}")
        l1 = cfg.l1
        out = {}
        for name in l1.axes:
            a_m, b_r, b_m = closed_loop_matrices(j[name], **gains.axis(AXES.index(name)))
            design = design_l1_axis(a_m, b_r, b_m, sample_period_s=l1.adaptation_period_s,
                                    filter_bandwidth_rad_s=l1.filter_bandwidth_rad_s,
                                    filter_order=l1.filter_order,
                                    integrator_zero_rad_s=integrator_zero_rad_s)
            out[name] = L1Axis(design, sigma_limit_nm=l1.sigma_limit_nm, j0=j[name],
                               matched_only=matched_only, bias_free_control=bias_free_control)
        return cls(out)

    def reset(self) -> None:
        """Reset every axis (predictor restarts at the next measured state)."""
        for ax in self.axes.values():
            ax.reset()

    def update(self, states, references, dt: float) -> np.ndarray:
        """One step on every configured axis.

        Parameters
        ----------
        states : dict or (3, 4) array_like
            Axis name → x = [angle (rad), body rate (rad/s), x_I1 (rad), x_I2 (rad·s)], or an
            array whose rows are roll, pitch, yaw (rows of unconfigured axes are ignored).
        references : dict or (3,) array_like
            Axis name → commanded angle (rad), or (φ_c, θ_c, ψ_c).
        dt : float
            Time since the previous update, s (0 < dt ≤ 1).

        Returns
        -------
        numpy.ndarray
            u_a = (u_φ, u_θ, u_ψ), N·m, body frame; 0 on unconfigured axes.
        """
        dt = positive_scalar('dt', dt)
        if dt > 1.0:
            raise InputError(f'dt must be <= 1 s, got {dt!r}')
        arr = None if isinstance(states, dict) else finite_array('states', states, (3, 4))
        ref = None if isinstance(references, dict) else finite_array('references', references,
                                                                     (3,))
        u = [0.0, 0.0, 0.0]
        for i, name, ax in self._rows:
            x = arr[i] if arr is not None else self._pick(states, name, 'states', (4,))
            r = float(ref[i]) if ref is not None else finite_scalar(
                f'references[{name!r}]', self._pick(references, name, 'references', None))
            u[i] = ax.step(x, r, dt)
        return np.array(u)

    @staticmethod
    def _pick(mapping: dict, name: str, what: str, shape):
        if name not in mapping:
            raise InputError(f'{what} needs axis {name!r} (configured: l1.axes)')
        return mapping[name] if shape is None else finite_array(f'{what}[{name!r}]',
                                                                mapping[name], shape)

    @property
    def sigma_hat(self) -> dict[str, SigmaHat]:
        """Axis → :class:`SigmaHat` (σ̂₁ N·m, σ̂₂ (3,)) of the last update."""
        return {n: SigmaHat(float(a.sigma[0]), a.sigma[1:].copy(), a.disturbance_nm)
                for n, a in self.axes.items()}

    @property
    def disturbance_torque_nm(self) -> np.ndarray:
        """The bias-free matched disturbance per axis (``SigmaHat.disturbance_nm``) as a body
        torque (roll, pitch, yaw), N·m; 0 on unconfigured axes."""
        out = np.zeros(3)
        for n, a in self.axes.items():
            out[AXES.index(n)] = a.disturbance_nm
        return out


class PayloadEstimate(NamedTuple):
    """Payload mass (kg) and its 1-σ (kg), or None for both with ``reason`` saying why."""

    mass_kg: float | None
    sigma_kg: float | None
    reason: str


class PayloadEstimator:
    """Payload mass from the pitch σ̂₁ and the arm pose (beyond the thesis).

    A tip mass m_p adds m_p l_a g sin α and m_p l_b g sin β to G (eq. 2.1, lumping of 2.2.2),
    so with the arm held still the airframe gets τ_p = −m_p g (l_a sin α + l_b sin β)
    = m_p g x_tip about +y_B (conventions of :mod:`aerial_manipulator.model.manipulator`:
    inertial angles, x_tip > 0 forward, a forward payload pitches the nose down, τ_p > 0).
    With the known arm compensated (feedforward), σ̂₁ ≈ τ_p, and over a window of N samples
    the least-squares fit σ̂₁ − τ_known = m_p g x_tip gives

    .. math:: \\hat m_p = \\frac{\\sum σ_i x_i}{g \\sum x_i^2}, \\qquad
              s_m = \\frac{\\mathrm{std}(σ_i - g \\hat m_p x_i)}{g\\,\\mathrm{rms}(x_i)}

    s_m is the 1-σ of a single sample's estimate (σ̂ samples are strongly correlated, so the
    standard error of the mean would be optimistic). Undefined (None) while the window is not
    full or the lever arm rms(x_tip) is below ``min_lever_arm_m`` (arm near vertical).
    """

    def __init__(self, params: ArmParams, *, window_samples: int = 250,
                 min_lever_arm_m: float = 0.03) -> None:
        if int(window_samples) < 2:
            raise InputError(f'window_samples must be >= 2, got {window_samples!r}')
        self._arm = ArmModel(params, 0.0)
        self.min_lever_arm_m = positive_scalar('min_lever_arm_m', min_lever_arm_m)
        self._buf: deque[tuple[float, float]] = deque(maxlen=int(window_samples))
        self.gravity = params.gravity_m_s2

    @classmethod
    def from_config(cls, cfg, **kwargs) -> 'PayloadEstimator':
        """From a :class:`~aerial_manipulator.vehicle_config.VehicleConfig`."""
        return cls(ArmParams.from_config(cfg), **kwargs)

    def reset(self) -> None:
        """Empty the window."""
        self._buf.clear()

    def update(self, sigma1_nm: float, alpha_rad: float, beta_rad: float, *,
               known_torque_nm: float = 0.0) -> PayloadEstimate:
        """Add one sample: pitch σ̂₁ (N·m), inertial link angles α, β (rad), and any torque of
        the known arm that is *not* compensated (N·m about +y_B; 0 with full feedforward)."""
        s = finite_scalar('sigma1_nm', sigma1_nm) - finite_scalar('known_torque_nm',
                                                                   known_torque_nm)
        x_tip, _ = self._arm.tip_position(finite_scalar('alpha_rad', alpha_rad),
                                          finite_scalar('beta_rad', beta_rad))
        self._buf.append((s, x_tip))
        return self.estimate()

    def estimate(self) -> PayloadEstimate:
        """The estimate over the current window (see the class doc)."""
        n = len(self._buf)
        if n < self._buf.maxlen:
            return PayloadEstimate(None, None, f'window not full ({n}/{self._buf.maxlen})')
        data = np.array(self._buf)
        sig, x = data[:, 0], data[:, 1]
        rms_x = float(np.sqrt(np.mean(x * x)))
        if rms_x < self.min_lever_arm_m:
            return PayloadEstimate(None, None, f'lever arm {rms_x:.3f} m below '
                                   f'{self.min_lever_arm_m:.3f} m (arm near vertical)')
        g = self.gravity
        m = float(np.dot(sig, x) / (g * np.dot(x, x)))
        spread = float(np.std(sig - g * m * x, ddof=1))
        return PayloadEstimate(m, spread / (g * rms_x), 'ok')

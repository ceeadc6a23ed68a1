"""L1 adaptive augmentation of the geometric SE(3) controller on the rotational dynamics
(beyond the thesis: its 3.4 augments the PI cascade; structure after L1Quad, Wu et al. 2023,
arXiv 2302.07208, whose rotational L1 wraps the Lee controller of 3.2.2).

Plant (body frame, SI; Ω rad/s, moments N·m, 𝓘 kg·m²)::

    𝓘 Ω̇ = −Ω × 𝓘Ω + m + σ(t, x)

m is the moment the rotors apply; σ everything else about the body axes: the payload's
weight at the end effector, what the feedforward (3.3) leaves of the arm's reaction, the
inertia error. The input matrix of the moment channels, 𝓘⁻¹, is square and invertible, so
**all of σ is matched** here — the rotational system has no unmatched part. The unmatched
uncertainty of the vehicle sits in the translational dynamics m_v v̇ = −m_v g z_W + u_f z_B + f:
the payload's weight (u_f along z_B only: the other two directions are reached through the
attitude, not an input) and its pull off the centre of mass; this module leaves it to the
geometric position loop (K_x), which therefore keeps a droop of m_p g / K_x,z.

The applied moment is the commanded one (``control/moment`` minus the feedforward inside it,
i.e. the geometric law's u_m plus the applied u_a) through the rotors' first-order lag τ_m
(``quadrotor.motor_time_constant_s``), the known actuator model: m̂̇ = (u − m̂)/τ_m. With it in
the predictor, σ does not contain the lag's own moment error, which would otherwise close a
loop u_a → σ̂ → u_a of gain C(s)·τ_m s/(τ_m s + 1).

Per axis (𝓘 diagonal, J the design inertia), with A_s = −a_s I (a_s > 0, Hurwitz):

1. **Predictor** (L1Quad's, the analogue of thesis eq. 3.5), Ω̂ on the fixed grid t_k = k T_s
   of the sample stamps: Ω̂̇ = J⁻¹(−Ω × JΩ + m̂ + σ̂) + A_s(Ω̂ − Ω), integrated exactly over
   h with f = J⁻¹(−Ω×JΩ + m̂ + σ̂) held at its value of t_{k−1} and Ω the ramp from Ω_{k−1} to
   the measured Ω_k (what a held moment makes of it):
   Ω̂_k = e^{−a_s h} Ω̂_{k−1} + (1 − e^{−a_s h})(f_{k−1}/a_s + Ω_{k−1}) + ρ(h)(Ω_k − Ω_{k−1}),
   ρ(h) = 1 − (1 − e^{−a_s h})/(a_s h).
2. **Adaptation**, piecewise constant (eq. 3.6 with B = J⁻¹, A_m → A_s):
   σ̂_k = −J Φ(h)⁻¹ e^{A_s h} Ω̃_k, Φ(h) = A_s⁻¹(e^{A_s h} − I) = (1 − e^{−a_s h})/a_s,
   Ω̃ = Ω̂ − Ω. All exponentials are scalars: the cost of an update does not depend on h.
   *Bias*: for a constant σ = d, Ω̃ settles at −Φ J⁻¹ d and σ̂ at e^{−a_s h} d (the law
   cancels the error propagated over the next step). The bias-free d̂ = −J Φ(h)⁻¹ Ω̃
   = e^{a_s h} σ̂ equals d; it drives the filter and is the ``disturbance_nm`` estimate (as the
   PI form's σ̂_c, :mod:`.l1`); the predictor keeps σ̂.
3. **Control law** (eq. 3.7 with nothing unmatched): u_a = −C(s) d̂, C(s) = ω/(s + ω),
   stepped as its exact ZOH (d̂ piecewise constant), u_a at t_k from d̂ up to t_{k−1}.
   ``sigma_limit_nm`` clamps σ̂ and d̂ per axis.

A sample whose stamp falls in the grid cell of the previous one changes nothing (the
vehicle's 1 kHz imu under a 2 ms T_s adapts every other sample); one that skips n cells is
one step of h = n T_s, exact as any other; ``coarse_steps`` counts those longer than the
bandwidth condition below allows (1.5 ω h > 30°: samples too sparse for this ω).

Start-up conditions (:func:`design_geometric_l1`, StartupError with the reason):

* T_s > 0, a_s > 0 (A_s Hurwitz), ω > 0, J positive;
* **bandwidth vs T_s**: the piecewise-constant estimate reaches the filter a step late and
  held, an effective delay of 1.5 T_s; its phase at the filter's bandwidth,
  1.5 ω T_s, must stay within ``max_sampling_phase_rad`` (30°: ω ≤ 174.5 rad/s at 2 ms,
  34.9 rad/s at 10 ms);
* **L1 stability condition** (the reference system's small gain):
  ‖G‖_L1 L < 1, G(s) = H(s)(1 − C(s)), H(s) = 1/(J s² + k_Ω s + k_R) the geometric loop
  linearised about hover (Lee's 𝓘ė_Ω = −K_R e_R − K_Ω e_Ω + σ), L the bound on ∂σ/∂θ of
  the design payload, m_p g r at reach r.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from aerial_manipulator.checks import finite_array
from aerial_manipulator.control.pi_baseline import AXES
from aerial_manipulator.control.sizing import DESIGN_PAYLOAD_KG
from aerial_manipulator.errors import InputError, StartupError
from aerial_manipulator.model.manipulator import ArmParams
from aerial_manipulator.model.vehicle_inertia import vehicle_inertia

MAX_SAMPLING_PHASE_RAD = math.radians(30.0)


def l1_norm_h_one_minus_c(j: float, k_r: float, k_omega: float, omega: float) -> float:
    """‖H(s)(1 − C(s))‖_L1 (rad per N·m) of G(s) = s / ((s + ω)(J s² + k_Ω s + k_R)): the
    integral of |g(t)| of its impulse response, on a grid fine against its fastest mode and
    long against its slowest (their 1e-3 and 30 time constants)."""
    a = np.array([[-omega, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -k_r / j, -k_omega / j]])
    # states: filter z (ż = −ω z + u) and the plant fed by (u − ω z) (= s/(s+ω) u)
    a[2, 0] = -omega / j
    b = np.array([1.0, 0.0, 1.0 / j])
    c = np.array([0.0, 1.0, 0.0])
    rates = np.abs(np.linalg.eigvals(a).real)
    if np.any(rates <= 0.0):
        raise StartupError(f'H(s)(1 - C(s)) is not stable: poles {np.linalg.eigvals(a)}')
    dt = 1e-3 / rates.max()
    n = int(min(2_000_000, math.ceil(30.0 / rates.min() / dt)))
    dt = 30.0 / rates.min() / n
    step = expm(a * dt)
    x, total = b.copy(), 0.0
    block = 256                                  # powers of the step, applied in blocks
    pows = [np.eye(3)]
    for _ in range(block - 1):
        pows.append(step @ pows[-1])
    stack = np.array(pows)                       # (block, 3, 3)
    jump = step @ pows[-1]
    for _ in range(0, n, block):
        total += float(np.abs(np.einsum('i,kij,j->k', c, stack, x)).sum()) * dt
        x = jump @ x
    return total


@dataclass(frozen=True)
class GeometricL1Design:
    """A checked design (module doc): J (3,) kg·m², T_s s, a_s 1/s, ω rad/s, τ_m s (0: none),
    σ̂ limit N·m, the axes' mask (3,), and per axis the L1 condition's ‖G‖_L1 L."""

    inertia: np.ndarray
    t_s: float
    predictor_pole_1_s: float
    filter_bandwidth_rad_s: float
    actuator_time_constant_s: float
    sigma_limit_nm: float
    mask: np.ndarray
    l1_condition: np.ndarray


def design_geometric_l1(inertia, *, k_r, k_omega, t_s: float, predictor_pole_1_s: float,
                        filter_bandwidth_rad_s: float, sigma_limit_nm: float,
                        axes=AXES, actuator_time_constant_s: float = 0.0,
                        lipschitz_nm_per_rad=(0.0, 0.0, 0.0),
                        max_sampling_phase_rad: float = MAX_SAMPLING_PHASE_RAD
                        ) -> GeometricL1Design:
    """Check the start-up conditions of the module doc and return the design; raise
    StartupError naming the failed one. ``inertia``, ``k_r``, ``k_omega`` and
    ``lipschitz_nm_per_rad`` are per axis (roll, pitch, yaw)."""
    vals = {'T_s': t_s, 'a_s': predictor_pole_1_s, 'omega': filter_bandwidth_rad_s,
            'sigma_limit_nm': sigma_limit_nm}
    for name, v in vals.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            hint = ' (A_s = -a_s I must be Hurwitz)' if name == 'a_s' else ''
            raise StartupError(f'{name} must be a finite number > 0, got {v!r}{hint}')
    if not (math.isfinite(actuator_time_constant_s) and actuator_time_constant_s >= 0.0):
        raise StartupError(f'actuator_time_constant_s must be >= 0, got '
                           f'{actuator_time_constant_s!r}')
    j = np.asarray(inertia, dtype=float).reshape(3)
    if not np.all(np.isfinite(j)) or np.any(j <= 0.0):
        raise StartupError(f'inertia must be 3 positive values, got {j.tolist()}')
    phase = 1.5 * filter_bandwidth_rad_s * t_s
    if phase > max_sampling_phase_rad:
        raise StartupError(
            f'filter bandwidth {filter_bandwidth_rad_s:g} rad/s too high for T_s = {t_s:g} s: '
            f'the adaptation delay 1.5 T_s costs {math.degrees(phase):.1f} deg at the '
            f'bandwidth (limit {math.degrees(max_sampling_phase_rad):.1f} deg: omega <= '
            f'{max_sampling_phase_rad / (1.5 * t_s):.1f} rad/s)')
    unknown = [a for a in axes if a not in AXES]
    if unknown or not axes:
        raise StartupError(f'axes must be a non-empty subset of {AXES}, got {list(axes)}')
    cond = np.zeros(3)
    for i in range(3):
        lip = float(lipschitz_nm_per_rad[i])
        if lip > 0.0:
            cond[i] = lip * l1_norm_h_one_minus_c(j[i], float(k_r[i]), float(k_omega[i]),
                                                  filter_bandwidth_rad_s)
            if cond[i] >= 1.0:
                raise StartupError(
                    f'L1 stability condition fails on {AXES[i]}: ||H(1-C)||_L1 L = '
                    f'{cond[i]:.3f} >= 1 (omega {filter_bandwidth_rad_s:g} rad/s too low for '
                    f'a disturbance stiffness of {lip:.4g} N·m/rad)')
    mask = np.array([a in axes for a in AXES], dtype=float)
    return GeometricL1Design(j, float(t_s), float(predictor_pole_1_s),
                             float(filter_bandwidth_rad_s), float(actuator_time_constant_s),
                             float(sigma_limit_nm), mask, cond)


def design_from_config(cfg, *, design_payload_kg: float = DESIGN_PAYLOAD_KG,
                       **overrides) -> GeometricL1Design:
    """The design of ``cfg.l1_geometric`` (keyword ``overrides`` replace its values:
    t_s, predictor_pole_1_s, filter_bandwidth_rad_s, sigma_limit_nm, axes). J per axis is
    √(J_lo J_hi) of the whole vehicle with the arm hanging, J_lo with the modelled payload,
    J_hi with ``design_payload_kg`` more (as the PI form, :mod:`.l1`); L = m_p g (l_a + l_b)
    of that payload on pitch (the arm moves in the x–z plane: roll and yaw see none)."""
    g = cfg.l1_geometric
    modelled = cfg.manipulator.modelled_payload_kg
    lo = np.diag(vehicle_inertia(cfg, (0.0, 0.0), modelled))
    hi = np.diag(vehicle_inertia(cfg, (0.0, 0.0), modelled + design_payload_kg))
    arm = ArmParams.from_config(cfg)
    reach = arm.link1_length_m + arm.link2_length_m
    geo = cfg.geometric
    kw = dict(t_s=g.adaptation_period_s, predictor_pole_1_s=g.predictor_pole_1_s,
              filter_bandwidth_rad_s=g.filter_bandwidth_rad_s,
              sigma_limit_nm=g.sigma_limit_nm, axes=tuple(g.axes))
    kw.update(overrides)
    return design_geometric_l1(
        np.sqrt(lo * hi), k_r=geo.k_r_nm_per_rad, k_omega=geo.k_omega_nm_s_per_rad,
        actuator_time_constant_s=cfg.quadrotor.motor_time_constant_s,
        lipschitz_nm_per_rad=(0.0, design_payload_kg * arm.gravity_m_s2 * reach, 0.0), **kw)


class GeometricL1:
    """The L1 augmentation of the geometric controller (module doc, steps 1–3).

    Call :meth:`update` with every vehicle sample; it adapts once per T_s grid cell of the
    stamps. Output u_a (3,) N·m, body frame, zero on axes not in the design.
    """

    def __init__(self, design: GeometricL1Design, *, max_gap_s: float = 0.5) -> None:
        self.design = design
        d = design
        self._j = d.inertia.copy()
        self._inv_j = 1.0 / self._j
        self._a = d.predictor_pole_1_s
        self._t_ns = int(round(d.t_s * 1e9))
        if self._t_ns <= 0:
            raise StartupError(f'T_s = {d.t_s!r} s is below 1 ns')
        self._max_cells = max(1, int(max_gap_s / d.t_s))
        # the longest step the bandwidth condition allows (1.5 ω h ≤ 30°), in grid cells
        self._coarse_cells = int(MAX_SAMPLING_PHASE_RAD / (1.5 * d.filter_bandwidth_rad_s
                                                           * d.t_s))
        self.coarse_steps = 0
        self._lim = d.sigma_limit_nm
        self._one = self._coefficients(1)
        self.reset()

    @classmethod
    def from_config(cls, cfg, **kwargs) -> 'GeometricL1':
        """:func:`design_from_config` (keyword overrides pass through), then this object."""
        gap = kwargs.pop('max_gap_s', 0.5)
        return cls(design_from_config(cfg, **kwargs), max_gap_s=gap)

    def _coefficients(self, n: int) -> tuple[float, float, float, float, float]:
        """(e^{−a_s h}, J-free gain a_s/(1 − e^{−a_s h}), filter e^{−ω h}, lag e^{−h/τ_m},
        the ramp's weight 1 − (1 − e^{−a_s h})/(a_s h))."""
        h = n * self.design.t_s
        e = math.exp(-self._a * h)
        tau = self.design.actuator_time_constant_s
        return (e, self._a / (1.0 - e), math.exp(-self.design.filter_bandwidth_rad_s * h),
                math.exp(-h / tau) if tau > 0.0 else 0.0, 1.0 - (1.0 - e) / (self._a * h))

    def reset(self) -> None:
        """Forget the predictor, σ̂ and the filter; the next sample restarts at Ω̂ = Ω."""
        z = np.zeros(3)
        self.omega_hat, self.sigma, self.d_hat = z.copy(), z.copy(), z.copy()
        self._z, self._m_hat, self._m_cmd = z.copy(), z.copy(), z.copy()
        self._f, self._w = z.copy(), z.copy()
        self.u_a = z.copy()
        self._cell: int | None = None
        self.adaptations = 0

    def update(self, stamp_ns: int, omega, moment) -> np.ndarray:
        """One vehicle sample: stamp (int ns), Ω (3,) rad/s, the applied moment without the
        feedforward (3,) N·m (body frame, u_a included). Returns u_a (3,) N·m (a copy is not
        made: the array is replaced, never written, by the next adaptation)."""
        cell = int(stamp_ns) // self._t_ns
        if self._cell is not None and cell <= self._cell:
            if cell < self._cell:
                raise InputError(f'stamp {stamp_ns} ns lies before the last adaptation '
                                 f'(grid cell {self._cell} of {self._t_ns} ns)')
            return self.u_a
        w = np.asarray(omega, dtype=float)
        m = np.asarray(moment, dtype=float)
        if w.shape != (3,) or m.shape != (3,) or not (np.isfinite(w).all()
                                                       and np.isfinite(m).all()):
            finite_array('omega', omega, (3,))
            finite_array('moment', moment, (3,))
        if self._cell is None or cell - self._cell > self._max_cells:
            self.reset()
            self._start(cell, w, m)
            return self.u_a
        if cell - self._cell > self._coarse_cells:
            self.coarse_steps += 1
        self._step(cell - self._cell, w)
        self._cell = cell
        self._hold(w, m)
        return self.u_a

    def _start(self, cell: int, w: np.ndarray, m: np.ndarray) -> None:
        self._cell = cell
        self.omega_hat = w.copy()
        self._m_hat = m.copy()
        self._hold(w, m)

    def _step(self, n: int, w: np.ndarray) -> None:
        e, gain, ew, el, ramp = self._one if n == 1 else self._coefficients(n)
        lim = self._lim
        # the filter integrates the d̂ held over the step that just ended (u_a strictly proper)
        self._z = ew * self._z + (1.0 - ew) * self.d_hat
        self.omega_hat = (e * self.omega_hat + (1.0 - e) * (self._f / self._a + self._w)
                          + ramp * (w - self._w))
        d_hat = -gain * self._j * (self.omega_hat - w)
        self.d_hat = np.minimum(np.maximum(d_hat, -lim), lim)
        self.sigma = np.minimum(np.maximum(e * d_hat, -lim), lim)
        self._m_hat = el * self._m_hat + (1.0 - el) * self._m_cmd
        self.u_a = -self.design.mask * self._z
        self.adaptations += 1

    def _hold(self, w: np.ndarray, m: np.ndarray) -> None:
        """Inputs held over the next step: f = J⁻¹(−Ω × JΩ + m̂ + σ̂), Ω, the commanded m."""
        j = self._j
        jw0, jw1, jw2 = j[0] * w[0], j[1] * w[1], j[2] * w[2]
        gyro = np.array([w[1] * jw2 - w[2] * jw1, w[2] * jw0 - w[0] * jw2,
                         w[0] * jw1 - w[1] * jw0])
        m_eff = self._m_hat if self.design.actuator_time_constant_s > 0.0 else m
        self._f = self._inv_j * (m_eff + self.sigma - gyro)
        self._w = w
        self._m_cmd = m

    @property
    def disturbance_nm(self) -> np.ndarray:
        """d̂ (3,) N·m, body frame: the constant moment consistent with the prediction error
        (module doc, *bias*), all three axes (the mask applies to u_a only)."""
        return self.d_hat.copy()

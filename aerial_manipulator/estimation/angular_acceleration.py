"""Angular-acceleration estimate of thesis 3.5.1: model prediction fused with the gyro.

Model prediction (Euler's equation, full inertia, body frame)
------------------------------------------------------------
.. math:: \\dot ω_1 = \\mathcal I^{-1}\\big(u - Ω × \\mathcal I Ω\\big)

with u the total estimated moment on the airframe (N·m) and Ω = (p, q, r) the gyro rate.
With the aircraft inertia ``I = [[I_xx, 0, −I_xz], [0, I_yy, 0], [−I_xz, 0, I_zz]]``,
``IΩ = (I_xx p − I_xz r, I_yy q, I_zz r − I_xz p)`` and the y row of ``Ω × IΩ`` is
``r (I_xx p − I_xz r) − p (I_zz r − I_xz p) = (I_xx − I_zz) p r − I_xz (r² − p²)``;
the y row of I⁻¹ is ``e_y / I_yy``. Hence

.. math:: \\dot q_1 = \\frac{(I_{zz} - I_{xx}) p r + I_{xz} (r^2 - p^2) + \\hat M_q}{I_{yy}}

which is the thesis' printed pitch formula (it writes q̂ for the predicted q̇): its
``I_xz`` term is the pitch row of the full-inertia Euler equation, used here on all axes.

Complementary filter (per axis)
-------------------------------
With G(s) = 1/s and H(s) = K_P + K_I/s the thesis' filter is

.. math:: \\hat{\\dot ω} = \\frac{s^2}{s^2 + K_P s + K_I} \\dot ω_1
          + \\frac{K_P s + K_I}{s^2 + K_P s + K_I} (s ω_{gyro})

realised as the feedback observer that integrates the estimate and corrects it with the gyro
through a PI: state x = (ω̂, z),

.. math:: \\dot{\\hat ω} = \\dot ω_1 + K_P (ω_{gyro} - \\hat ω) + z, \\qquad
          \\dot z = K_I (ω_{gyro} - \\hat ω), \\qquad \\text{output } \\hat{\\dot ω} =
          \\dot{\\hat ω}

i.e. ``ẋ = A x + B u``, ``y = C x + D u`` with u = (ω̇₁, ω_gyro), A = [[−K_P, 1], [−K_I, 0]],
B = [[1, K_P], [0, K_I]], C = [−K_P, 1], D = [1, K_P]; eliminating x gives the transfer
functions above (the test checks them against python-control). The gyro needs no
differentiation: it enters through the PI only.

Discretisation: exact for inputs linear between samples (triangle hold, python-control's
``c2d(..., 'foh')``): ``x_k = Φ x_{k−1} + Γ₀ u_{k−1} + Γ₁ (u_k − u_{k−1})``, Φ = e^{A dt}.
The sample u_k is in hand when x_k is formed, so this is causal, and unlike a zero-order hold
it adds no half-sample lag to the gyro path (the ZOH equivalent is off by ≈ K_P dt / 2 in
gain at low frequency: 4 % at 500 Hz, 20 % at 100 Hz). Φ, Γ₀, Γ₁ come from a pure-Python
Taylor series in A dt (or a closed form for long intervals), recomputed only when dt
changes, so the filter equals the continuous design's triangle-hold equivalent at any rate
and with jittery sample times.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import finite_array, positive_scalar
from aerial_manipulator.errors import InputError

MAX_DT_S = 1.0
#: The oldest applied feedforward :func:`total_moment` holds in for a moment whose own is
#: missing, s: the firmware's augmentation timeout (``firmware.augmentation_timeout_s`` in
#: config/sim.yaml; an older answer is not in the moment).
HELD_APPLIED_S = 0.1


def total_moment(moment, *, applied=None, feedforward=None, held_applied=None):
    """û_c = u_m − û_ff: the total moment Euler's equation needs, from the commanded one.

    ``control/moment`` u_m contains the feedforward u_ff = −τ̂_m, so u_m − u_ff = u_m + τ̂_m
    (derivation: ``accel_estimator_node``'s doc). Which u_ff: ``applied``, the one the
    firmware applied with this moment (stamped like it); else ``feedforward``, the graph's
    latest answer before it; else ``held_applied`` = (age_s, torque), an earlier applied one
    at most :data:`HELD_APPLIED_S` old; else none — the moment alone, which counts the arm
    twice. Returns (û_c, which): which is 'applied', 'feedforward', 'held' or 'none'.
    """
    if applied is not None:
        return moment - applied, 'applied'
    if feedforward is not None:
        return moment - feedforward, 'feedforward'
    if held_applied is not None and held_applied[0] <= HELD_APPLIED_S:
        return moment - held_applied[1], 'held'
    return moment, 'none'


def _vec3(name: str, value) -> tuple[float, float, float]:
    """Three finite floats from a tuple, list or array (fast path for the update loop)."""
    try:
        x, y, z = value
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be 3 numbers, got {value!r}') from exc
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise InputError(f'{name} must be finite, got {[x, y, z]}')
    return x, y, z


def _dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError) as exc:
        raise InputError(f'dt must be a number, got {dt!r}') from exc
    if not 0.0 < dt <= MAX_DT_S:   # also rejects NaN
        raise InputError(f'dt must be in (0, {MAX_DT_S}] s, got {dt!r}')
    return dt


def _ecs(mu: float, delta: float, t: float) -> tuple[float, float]:
    """e^{μt} cosh(√δ t) and e^{μt} sinh(√δ t)/√δ, continued analytically to δ ≤ 0
    (series near δ t² = 0; exponentials combined so that nothing overflows for μ + √δ < 0)."""
    x = delta * t * t
    if abs(x) < 1e-2:
        e = math.exp(mu * t)
        c = 1.0 + x / 2.0 * (1.0 + x / 12.0 * (1.0 + x / 30.0 * (1.0 + x / 56.0)))
        s = t * (1.0 + x / 6.0 * (1.0 + x / 20.0 * (1.0 + x / 42.0 * (1.0 + x / 72.0))))
        return e * c, e * s
    if delta > 0.0:
        w = math.sqrt(delta)
        hi, lo = math.exp((mu + w) * t), math.exp((mu - w) * t)
        return 0.5 * (hi + lo), 0.5 * (hi - lo) / w
    w = math.sqrt(-delta)
    e = math.exp(mu * t)
    return e * math.cos(w * t), e * math.sin(w * t) / w


def observer_matrices(k_p: float, k_i: float) -> tuple[np.ndarray, ...]:
    """Continuous (A, B, C, D) of the observer, inputs (ω̇₁, ω_gyro), output ω̂̇."""
    A = np.array([[-k_p, 1.0], [-k_i, 0.0]])
    B = np.array([[1.0, k_p], [0.0, k_i]])
    return A, B, np.array([[-k_p, 1.0]]), np.array([[1.0, k_p]])


def _series(k_p: float, k_i: float, dt: float) -> tuple[float, ...]:
    """Φ, Ψ = ∫₀^T e^{As} ds, Ψ₁ = (1/T)∫₀^T e^{A(T−τ)} τ dτ (each row-major, 4 floats) by
    their Taylor series in A T, pure Python (used while ‖A‖ dt < 0.5: a dozen terms)."""
    a, b = k_p * dt, k_i * dt
    p00, p01, p10, p11 = 1.0, 0.0, 0.0, 1.0          # P_k = (A T)^k / k!
    f00 = f01 = f10 = f11 = s00 = s01 = s10 = s11 = t00 = t01 = t10 = t11 = 0.0
    for k in range(40):
        w1, w2 = dt / (k + 1), dt / ((k + 1) * (k + 2))
        f00 += p00
        f01 += p01
        f10 += p10
        f11 += p11
        s00 += w1 * p00
        s01 += w1 * p01
        s10 += w1 * p10
        s11 += w1 * p11
        t00 += w2 * p00
        t01 += w2 * p01
        t10 += w2 * p10
        t11 += w2 * p11
        n = 1.0 / (k + 1)
        p00, p01, p10, p11 = ((-a * p00 - b * p01) * n, dt * p00 * n,
                              (-a * p10 - b * p11) * n, dt * p10 * n)
        if abs(p00) + abs(p10) + (abs(p01) + abs(p11)) / dt < 1e-17:
            break
    return f00, f01, f10, f11, s00, s01, s10, s11, t00, t01, t10, t11


def _closed_form(k_p: float, k_i: float, dt: float) -> tuple[float, ...]:
    """Φ, Ψ, Ψ₁ in closed form: Φ = e^{μT}(cI + sN); Ψ = A⁻¹(Φ − I);
    Ψ₁ = Ψ − A⁻¹Φ + A⁻¹Ψ / T (used for ‖A‖ dt ≥ 0.5, where nothing cancels)."""
    c, s = _ecs(-0.5 * k_p, 0.25 * k_p * k_p - k_i, dt)     # both include e^{μT}
    phi = np.array([[c - s * 0.5 * k_p, s], [-s * k_i, c + s * 0.5 * k_p]])
    a_inv = np.array([[0.0, -1.0], [k_i, -k_p]]) / k_i
    psi = a_inv @ (phi - np.eye(2))
    psi1 = psi - a_inv @ phi + a_inv @ psi / dt
    return tuple(np.concatenate([phi.ravel(), psi.ravel(), psi1.ravel()]).tolist())


def _foh_flat(k_p: float, k_i: float, dt: float) -> tuple[float, ...]:
    """Φ, Γ₀ = Ψ B, Γ₁ = Ψ₁ B, row-major, 12 floats (B = [[1, K_P], [0, K_I]])."""
    rho = max(k_p, math.sqrt(k_i)) * dt
    m = (_series if rho < 0.5 else _closed_form)(k_p, k_i, dt)
    out = list(m[:4])
    for j in (4, 8):
        q00, q01, q10, q11 = m[j:j + 4]
        out += [q00, q00 * k_p + q01 * k_i, q10, q10 * k_p + q11 * k_i]
    return tuple(out)


def foh_matrices(k_p: float, k_i: float, dt: float) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """Exact triangle-hold discretisation of the observer over a sample interval dt (s).

    Inputs are taken linear between samples, so
    ``x_k = Φ x_{k−1} + Γ₀ u_{k−1} + Γ₁ (u_k − u_{k−1})`` with Γ₀ = Ψ B, Γ₁ = Ψ₁ B.
    Returns (Φ, Γ₀, Γ₁), each 2×2.
    """
    m = np.array(_foh_flat(k_p, k_i, dt))
    return m[:4].reshape(2, 2), m[4:8].reshape(2, 2), m[8:].reshape(2, 2)


class AngularAccelerationFilter:
    """Complementary angular-acceleration estimator on all three body axes (thesis 3.5.1).

    Parameters
    ----------
    inertia_matrix : (3, 3)
        Airframe inertia about its CoM, body frame, kg·m² (symmetric positive definite).
    k_p : float
        K_P of H(s), 1/s.
    k_i : float
        K_I of H(s), 1/s².
    """

    def __init__(self, inertia_matrix, k_p: float, k_i: float) -> None:
        inertia = finite_array('inertia_matrix', inertia_matrix, (3, 3))
        if not np.allclose(inertia, inertia.T, rtol=1e-12, atol=0.0):
            raise InputError('inertia_matrix must be symmetric')
        if np.linalg.eigvalsh(inertia).min() <= 0.0:
            raise InputError('inertia_matrix must be positive definite')
        self.inertia = inertia
        self.k_p = positive_scalar('k_p', k_p)
        self.k_i = positive_scalar('k_i', k_i)
        self._I = tuple(inertia.ravel().tolist())
        self._Iinv = tuple(np.linalg.inv(inertia).ravel().tolist())
        self._dt = None
        self._m: tuple[float, ...] = ()
        self.reset()

    @classmethod
    def from_config(cls, cfg) -> 'AngularAccelerationFilter':
        """Airframe inertia and ``estimator`` gains of a VehicleConfig."""
        return cls(cfg.quadrotor.inertia_kg_m2.matrix(), cfg.estimator.k_p_1_s,
                   cfg.estimator.k_i_1_s2)

    def reset(self, gyro=(0.0, 0.0, 0.0)) -> None:
        """Start at ω̂ = gyro (rad/s, body frame), z = 0, estimate 0."""
        g = _vec3('gyro', gyro)
        self._w = list(g)             # ω̂ per axis
        self._z = [0.0, 0.0, 0.0]      # PI integrator per axis
        self._u_gyro = g               # inputs held over the coming interval
        self._u_pred: tuple[float, float, float] | None = None
        self.prediction = np.zeros(3)
        self.estimate = np.zeros(3)

    @property
    def rate_estimate(self) -> np.ndarray:
        """ω̂, the observer's filtered body rate, rad/s."""
        return np.array(self._w)

    def predict(self, gyro, moment) -> tuple[float, float, float]:
        """ω̇₁ = I⁻¹(u − Ω × IΩ), rad/s², body frame (no checks)."""
        p, q, r = gyro
        i = self._I
        hx = i[0] * p + i[1] * q + i[2] * r
        hy = i[3] * p + i[4] * q + i[5] * r
        hz = i[6] * p + i[7] * q + i[8] * r
        ex = moment[0] - (q * hz - r * hy)
        ey = moment[1] - (r * hx - p * hz)
        ez = moment[2] - (p * hy - q * hx)
        j = self._Iinv
        return (j[0] * ex + j[1] * ey + j[2] * ez, j[3] * ex + j[4] * ey + j[5] * ez,
                j[6] * ex + j[7] * ey + j[8] * ez)

    def _matrices(self, dt: float) -> tuple[float, ...]:
        """(Φ, Γ₀ − Γ₁, Γ₁) flattened, for this dt; recomputed only when dt changes."""
        if dt != self._dt:
            m = _foh_flat(self.k_p, self.k_i, dt)
            self._m = m[:4] + tuple(g0 - g1 for g0, g1 in zip(m[4:8], m[8:])) + m[8:]
            self._dt = dt
        return self._m

    def update(self, gyro, moment, dt: float) -> np.ndarray:
        """New estimate from the gyro (rad/s) and the total moment (N·m), both body frame.

        ``dt`` (s, in (0, 1]) is the time since the previous sample (over the first interval
        after a reset the gyro runs linearly from the reset value and the model prediction
        is held at its first value). Returns ω̂̇ (3,), rad/s², body frame.
        """
        g = _vec3('gyro', gyro)
        u = _vec3('moment', moment)
        dt = _dt(dt)
        pred = self.predict(g, u)
        if self._u_pred is None:
            self._u_pred = pred
        f00, f01, f10, f11, d00, d01, d10, d11, e00, e01, e10, e11 = self._matrices(dt)
        kp, w, z, up, ug = self.k_p, self._w, self._z, self._u_pred, self._u_gyro
        out = [0.0, 0.0, 0.0]
        for k in range(3):
            wk, zk, pk, gk = w[k], z[k], pred[k], g[k]
            w[k] = f00 * wk + f01 * zk + d00 * up[k] + d01 * ug[k] + e00 * pk + e01 * gk
            z[k] = f10 * wk + f11 * zk + d10 * up[k] + d11 * ug[k] + e10 * pk + e11 * gk
            out[k] = pk + kp * (gk - w[k]) + z[k]
        self._u_pred, self._u_gyro = pred, g
        self.prediction = np.array(pred)
        self.estimate = np.array(out)
        return self.estimate


class BackwardDifference:
    """The comparison estimate of figs. 3.3/3.4: (ω_k − ω_{k−1}) / dt, rad/s², body frame."""

    def __init__(self) -> None:
        self.reset()

    def reset(self, gyro=None) -> None:
        """Forget the last sample (or start from ``gyro``, rad/s)."""
        self._last = None if gyro is None else _vec3('gyro', gyro)

    def update(self, gyro, dt: float) -> np.ndarray:
        """Difference quotient of the gyro (3,), rad/s, over dt (s); zeros on the first call."""
        g = _vec3('gyro', gyro)
        dt = _dt(dt)
        last, self._last = self._last, g
        if last is None:
            return np.zeros(3)
        return np.array([(g[0] - last[0]) / dt, (g[1] - last[1]) / dt, (g[2] - last[2]) / dt])

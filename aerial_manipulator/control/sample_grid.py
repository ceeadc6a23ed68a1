"""Irregular sample intervals on a fixed time grid: bounded discretisation cost per update.

What: a discrete-time law stepped over the interval Δ between two stamps needs matrices that
depend on Δ (e^{AΔ}, ∫₀^Δ e^{Aτ}dτ B, an adaptation gain of Δ). Computing them costs one or
more matrix exponentials (~50 µs each here); a cache keyed by Δ helps only while stamps sit on
an exact grid, which a simulator's do and a real clock's never do. :class:`SampleGrid` maps
every interval onto an integer number m of *quanta* q; :class:`StepTable` builds the matrices
once per m and keeps them. After the first visit of each m the per-update cost is a dict
look-up, whatever the pattern of Δ: the number of builds is bounded by the number of distinct
m (≤ ``max_steps``), not by the number of distinct Δ.

The grid clock (error diffusion)
--------------------------------
The law's own clock τ advances by whole quanta. With the true stamps t_i and τ_0 = t_0,

.. math:: m_i = \\mathrm{round}\\big((t_i - τ_{i-1}) / q\\big) \\ (\\text{clamped to } [1, M]),
          \\qquad τ_i = τ_{i-1} + m_i q

so the clock error ε_i = τ_i − t_i stays within ±q/2 at every sample and does **not**
accumulate (the residual of one step is carried into the next, like error diffusion). Only
the caller's Δ_i = t_i − t_{i−1} is needed: the residual r = t − τ is kept here. Two edges:
an interval shorter than q/2 is taken as one quantum (m ≥ 1: a law whose gain is ∝ 1/Δ has
none at Δ = 0), and the lead this creates is forgotten beyond q/2; an interval longer than
M q is taken as M quanta and the residual dropped (the caller treats such a gap as a restart
or a fault anyway).

Accuracy cost, for a sampled law ẋ = A x + B u with u held over the step (each user of this
module states it for its own law; :mod:`aerial_manipulator.control.l1` does for the L1
predictor and adaptation): the law integrates over Δ_q = Δ_i + ε_i − ε_{i−1} instead of Δ_i
and compares its prediction, made for τ_i, with a measurement taken at t_i. To first order
the prediction error it sees is ẋ(t_i) ε_i — bounded by |ẋ| q/2 and zero-mean (the carried
residual spreads ε uniformly over ±q/2) — and any gain computed for Δ_q instead of Δ_i is
off by O(|Δ_q − Δ_i|/Δ_i) ≤ q/Δ_i relative. With the default q = T_s/:data:`STEPS_PER_PERIOD`
that is ≤ 5 % at Δ = T_s, less at longer intervals, and nothing on an exact grid of T_s
multiples: there Δ_q = Δ and the law is the exact ZOH one.

Building an entry without a matrix exponential
----------------------------------------------
Intervals a stream visits beyond the start-up prefill (a 100 Hz stream on a 2 ms design, the
longer interval after a shed or stale sample) are built while the node runs, so a build must
be cheap and its cost must not depend on m. :class:`GridPowers` gives the ZOH block
exponential of m quanta from factors kept since start-up: powers of one matrix commute, so

.. math:: e^{G m q} = \\prod_{k:\\ \\text{bit } k \\text{ of } m} e^{G 2^k q}

exactly in exact arithmetic, with ⌈log₂(M + 1)⌉ factors e^{G 2^k q} (``scipy.linalg.expm``,
once each) and at most that many n×n products per m, whatever m; round-off adds ~n ε per
product (measured: within 3e-14 of ``expm`` up to m = 10 000, ``test_control_sample_grid.py``).
scipy's ``expm`` at run time was the cost to avoid: ~0.5 ms for the three of one build on a
quiet host, and 10–100× that with OpenBLAS' threads on a loaded one.

Memory: one table entry per distinct m visited; a stream with ±30 % jitter visits ~13 per
T_s, a 100 Hz stream on a 2 ms design one more band around m = 5 · STEPS_PER_PERIOD.
ROS-free; units seconds.
"""
from __future__ import annotations

import math
from typing import Callable, Generic, TypeVar

import numpy as np

from aerial_manipulator.errors import InputError

#: Quanta per design period T_s (q = T_s / 20: 100 µs at 500 Hz, the relative error bound
#: 2.5 % of the module doc at Δ = T_s).
STEPS_PER_PERIOD = 20

T = TypeVar('T')


class SampleGrid:
    """Intervals → whole quanta of ``period_s / steps_per_period``, with the residual carried.

    Parameters
    ----------
    period_s : float
        The law's design period T_s, s (> 0). m = ``steps_per_period`` is exactly T_s.
    max_interval_s : float
        Longest interval represented, s; longer ones are clamped (module doc).
    steps_per_period : int
        Quanta per T_s.
    """

    def __init__(self, period_s: float, max_interval_s: float, *,
                 steps_per_period: int = STEPS_PER_PERIOD) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise InputError(f'period_s must be > 0 s, got {period_s!r}')
        if int(steps_per_period) < 1:
            raise InputError(f'steps_per_period must be >= 1, got {steps_per_period!r}')
        if not (math.isfinite(max_interval_s) and max_interval_s >= period_s):
            raise InputError(f'max_interval_s must be >= period_s ({period_s} s), '
                             f'got {max_interval_s!r}')
        self.period_s = float(period_s)
        self.steps_per_period = int(steps_per_period)
        self.quantum_s = self.period_s / self.steps_per_period
        self.max_steps = int(math.ceil(max_interval_s / self.quantum_s - 1e-9))
        self._residual = 0.0    # t − τ, s

    def reset(self) -> None:
        """Restart the grid clock at the current sample (residual zero)."""
        self._residual = 0.0

    @property
    def residual_s(self) -> float:
        """t − τ after the last :meth:`steps`: the true time ahead of the grid clock, s."""
        return self._residual

    def steps(self, dt: float) -> int:
        """Advance by the true interval ``dt`` (s, > 0); return m, the quanta the law steps."""
        q = self.quantum_s
        r = self._residual + dt
        m = int(round(r / q))
        if m > self.max_steps:
            self._residual = 0.0
            return self.max_steps
        m = max(m, 1)
        self._residual = min(max(r - m * q, -0.5 * q), 0.5 * q)
        return m

    def interval_s(self, m: int) -> float:
        """The interval of m quanta, s (T_s · m / steps_per_period: exact for multiples)."""
        return self.period_s * m / self.steps_per_period


class StepTable(Generic[T]):
    """``build(interval_s)`` evaluated once per step count m and kept (module doc).

    ``builds`` counts the calls of ``build``: the cost a caller pays beyond the look-up.
    """

    def __init__(self, grid: SampleGrid, build: Callable[[float], T]) -> None:
        self.grid = grid
        self._build = build
        self._table: dict[int, T] = {}
        self.builds = 0

    def __len__(self) -> int:
        return len(self._table)

    def get(self, m: int) -> T:
        """The entry for m quanta, built on its first use."""
        entry = self._table.get(m)
        if entry is None:
            entry = self._build(self.grid.interval_s(m))
            self.builds += 1
            self._table[m] = entry
        return entry

    def prefill(self, max_m: int) -> None:
        """Build every entry for 1 … ``max_m`` quanta now (start-up), so that the intervals
        a stream visits most cost a look-up from its first sample on."""
        for m in range(1, min(int(max_m), self.grid.max_steps) + 1):
            self.get(m)

    def advance(self, dt: float) -> T:
        """:meth:`SampleGrid.steps` then :meth:`get`: the entry for the next interval ``dt``."""
        return self.get(self.grid.steps(dt))


class GridPowers:
    """e^{G m q} for every whole m in 1 … ``max_steps`` from the binary powers e^{G 2^k q}
    (module doc, *building an entry*).

    Parameters
    ----------
    generator : (n, n) array_like
        G (per second), e.g. the ZOH block [[A, B], [0, 0]].
    quantum_s : float
        q, s (> 0).
    max_steps : int
        Largest m asked for (≥ 1).

    ``products`` counts the matrix products :meth:`exp` has formed: the run-time cost.
    """

    def __init__(self, generator, quantum_s: float, max_steps: int) -> None:
        g = np.asarray(generator, dtype=float)
        if g.ndim != 2 or g.shape[0] != g.shape[1] or not np.all(np.isfinite(g)):
            raise InputError(f'generator must be a finite square matrix, got shape {g.shape}')
        if not (math.isfinite(quantum_s) and quantum_s > 0.0):
            raise InputError(f'quantum_s must be > 0 s, got {quantum_s!r}')
        if int(max_steps) < 1:
            raise InputError(f'max_steps must be >= 1, got {max_steps!r}')
        self.max_steps = int(max_steps)
        import scipy.linalg     # here: a process importing the L1 package needs no table
        self._factors = [scipy.linalg.expm(g * (quantum_s * 2 ** k))
                         for k in range(self.max_steps.bit_length())]
        self.products = 0

    def exp(self, m: int) -> np.ndarray:
        """e^{G m q} (a new array), m in 1 … ``max_steps``."""
        m = int(m)
        if not 1 <= m <= self.max_steps:
            raise InputError(f'm must be in 1 … {self.max_steps}, got {m}')
        out = None
        for k, factor in enumerate(self._factors):
            if m >> k & 1:
                if out is None:
                    out = factor.copy()
                else:
                    out = out @ factor
                    self.products += 1
        return out

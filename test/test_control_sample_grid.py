"""The sample grid (control/sample_grid.py): the grid clock tracks the true stamps within
±q/2 without accumulating, exact multiples map exactly, edges clamp as documented, and the
step table builds once per step count."""
import numpy as np
import pytest
import scipy.linalg

from aerial_manipulator.control.sample_grid import GridPowers, SampleGrid, StepTable
from aerial_manipulator.errors import InputError


def test_grid_clock_error_bounded_and_not_accumulating():
    """10 000 jittered intervals: |t − τ| ≤ q/2 at every sample (closed form: the residual
    carried), so after 20 s the clocks still agree within q/2."""
    g = SampleGrid(0.002, 1.0)
    rng = np.random.default_rng(0)
    t = tau = 0.0
    worst = 0.0
    for dt in 0.002 * rng.uniform(0.7, 1.3, 10_000):
        m = g.steps(dt)
        t += dt
        tau += m * g.quantum_s
        worst = max(worst, abs(t - tau))
        assert g.residual_s == pytest.approx(t - tau, abs=1e-12)
    print(f'after {t:.1f} s: worst clock error {worst * 1e6:.1f} µs (q/2 = '
          f'{g.quantum_s * 5e5:.0f} µs)')
    assert worst <= 0.5 * g.quantum_s + 1e-12


def test_exact_multiples_and_edges():
    g = SampleGrid(0.002, 0.05)
    assert [g.steps(0.002), g.steps(0.01), g.steps(0.004)] == [20, 100, 40]
    assert g.interval_s(20) == 0.002 and g.residual_s == 0.0
    assert g.steps(1e-6) == 1                    # shorter than q/2: one quantum, lead kept ≤ q/2
    assert g.residual_s == pytest.approx(-0.5 * g.quantum_s)
    g.reset()
    assert g.steps(0.3) == g.max_steps == 500    # a gap beyond max_interval: clamped, forgotten
    assert g.residual_s == 0.0
    for bad in (dict(period_s=0.0, max_interval_s=1.0), dict(period_s=0.002, max_interval_s=0.001),
                dict(period_s=0.002, max_interval_s=1.0, steps_per_period=0)):
        with pytest.raises(InputError):
            SampleGrid(**bad)


def test_step_table_builds_once_per_count():
    seen = []
    table = StepTable(SampleGrid(0.002, 1.0), lambda dt: seen.append(dt) or dt)
    for dt in (0.002, 0.00201, 0.00199, 0.002, 0.0021):
        table.advance(dt)
    assert table.builds == len(table) == len(seen) == 2     # 20 and 21 quanta
    assert sorted(seen) == [0.002, pytest.approx(0.0021)]


def test_grid_powers_equal_expm_at_every_step_count():
    """e^{G m q} from the binary powers against scipy's expm(G m q) (the closed form) for the
    ZOH block of a lightly damped 2nd-order system (20 rad/s, ζ 0.2) at every m in 1 … 2000
    and 300 random m up to 10 000 (1 s of 100 µs quanta): within 1e-12 entry by entry
    (absolute for entries below 1, relative above), and at most bit_length(m) − 1 products
    for each m."""
    a = np.array([[0.0, 1.0, 0.0], [-400.0, -8.0, 1.0], [0.0, 0.0, 0.0]])
    powers = GridPowers(a, 1e-4, 10_000)
    ms = np.concatenate([np.arange(1, 2001), np.random.default_rng(2).integers(2001, 10_001, 300)])
    worst = 0.0
    for m in ms:
        before = powers.products
        e = powers.exp(int(m))
        x = scipy.linalg.expm(a * (m * 1e-4))
        worst = max(worst, float(np.max(np.abs(e - x) / np.maximum(1.0, np.abs(x)))))
        assert powers.products - before <= int(m).bit_length() - 1
    print(f'worst deviation from expm over {ms.size} step counts: {worst:.1e}')
    assert worst < 1e-12
    for bad in (0, 10_001):
        with pytest.raises(InputError, match='m must be'):
            powers.exp(bad)
    with pytest.raises(InputError, match='square'):
        GridPowers(np.ones((2, 3)), 1e-4, 10)

"""The real-clock benchmark's verdict on its targets and its host figures (no run: the
benchmark itself is run by hand, docs/performance_realclock.md)."""
from __future__ import annotations

import time

from aerial_manipulator.bench import realclock


def _run(**over) -> dict:
    """A run that meets every target at 500 Hz; ``over``: node → figures to change."""
    node = {'answers_per_s': 500.0, 'median_ms': 1.0, 'p99_ms': 3.0, 'core_pct': 20.0,
            'cpu_ms_per_tick': 0.4}
    r = {who: dict(node) for who in (*realclock.NODES, 'echo')}
    r['echo'].update(median_ms=1.0, p99_ms=2.0, core_pct=30.0)
    for who, fig in over.items():
        r[who].update(fig)
    return r


def test_a_run_within_every_target_misses_none():
    assert realclock.missed_targets(500.0, _run()) == []


def test_each_target_missed_is_named_with_its_figure():
    r = _run(l1_node={'core_pct': 25.5}, feedforward_node={'answers_per_s': 498.0},
             accel_estimator_node={'median_ms': 2.6, 'p99_ms': 8.2})
    missed = realclock.missed_targets(500.0, r)
    assert missed == ['accel_estimator_node median 2.60 x echo > 2.5',
                      'accel_estimator_node p99 4.10 x echo > 4',
                      'feedforward_node answers 498.0/s < 499',
                      'l1_node 25.5 % of a core > 25']


def test_at_100_hz_only_the_latency_ratios_are_targets():
    r = _run(l1_node={'core_pct': 60.0, 'answers_per_s': 100.0, 'p99_ms': 9.0})
    assert realclock.missed_targets(100.0, r) == ['l1_node p99 4.50 x echo > 4']


def test_a_node_without_answers_misses_its_latency_targets():
    r = _run(l1_node={'median_ms': float('nan'), 'p99_ms': float('nan')})
    assert realclock.missed_targets(100.0, r) == ['l1_node median nan x echo > 2.5',
                                                 'l1_node p99 nan x echo > 4']


def test_host_jiffies_count_busy_time_and_grow():
    busy0, steal0, total0 = realclock._host_jiffies()
    end = time.monotonic() + 0.3
    while time.monotonic() < end:             # busy on one core for 0.3 s
        pass
    busy1, steal1, total1 = realclock._host_jiffies()
    assert 0 <= busy0 <= total0 and 0 <= steal0 <= total0
    assert total1 > total0 and busy1 > busy0 and steal1 >= steal0


def test_answers_and_cpu_are_targets_at_500_hz_only():
    r = _run(l1_node={'core_pct': 60.0, 'answers_per_s': 900.0})
    assert realclock.missed_targets(1000.0, r) == []


def test_the_summary_gives_each_nodes_median_and_range_and_the_runs_that_met_every_target():
    runs = [_run(), _run(l1_node={'core_pct': 27.0}), _run(l1_node={'core_pct': 24.0})]
    runs[2]['echo']['core_pct'] = 0.0            # an echo that did not run: no crash
    rows = realclock._summary(500.0, runs)
    assert rows[0] == '### 500 Hz over 3 runs: every target met in 2'
    l1 = next(row for row in rows if row.startswith('| l1_node'))
    assert l1.startswith('| l1_node | 24.0 | 20.0 – 27.0 | ')


def test_a_run_of_some_nodes_is_judged_on_those_alone():
    r = _run()
    del r['accel_estimator_node'], r['feedforward_node']
    r['l1_node']['core_pct'] = 26.0
    assert realclock.missed_targets(500.0, r) == ['l1_node 26.0 % of a core > 25']
    assert [row.split(' |')[0] for row in realclock._summary(500.0, [r])[4:]] == [
        '| l1_node', '| echo']


def test_the_run_header_gives_the_host_and_the_instruments_own_cost():
    r = _run()
    r['diagnostics'] = {}
    r.update(ticks=7500, window_s=15.0, host_busy_pct=93.0, host_steal_pct=1.0, bench_pct=92.0,
             instrument_pct={'vehicle': 20.4, 'probe': 33.0})
    head = realclock._table(500.0, r)[0]
    assert head.startswith('### 500 Hz: 7500 ticks in 15.0 s (500.0/s)')
    assert head.endswith("host 93 % busy (this benchmark's processes 92 %), steal 1 %; "
                         'vehicle 20 % of a core; probe 33 % of a core')

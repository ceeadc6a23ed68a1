"""The SITL benchmark's own arithmetic and its refusals of bad arguments (no firmware run:
the benchmark itself is measured by hand, docs/sitl.md)."""
from __future__ import annotations

import os
import time

import pytest

from aerial_manipulator.bench import sitl


def test_cpu_s_is_the_kernels_user_plus_system_time_of_the_process():
    end = time.process_time() + 0.2
    while time.process_time() < end:         # some CPU of our own, so neither side is zero
        pass
    t = os.times()
    got = sitl.cpu_s(f'/proc/{os.getpid()}/stat')
    # both are utime + stime of this process in clock ticks (os.times of the same counters,
    # read a moment apart): within two ticks; cutime / starttime fields would be far off
    assert got == pytest.approx(t.user + t.system, abs=2.0 / os.sysconf('SC_CLK_TCK'))
    assert got >= 0.2 - 2.0 / os.sysconf('SC_CLK_TCK')


def test_p5_is_the_nearest_rank_5th_percentile():
    assert sitl.p5(range(100, 0, -1)) == 5             # ceil(0.05 · 100) = rank 5
    assert sitl.p5([3.0, 1.0, 2.0]) == 1.0              # fewer than 20: the smallest
    assert sitl.p5(range(21)) == 1                      # ceil(1.05) = rank 2 of 0..20


@pytest.mark.parametrize('argv, says', [
    (['--rtf', '0'], '--rtf must be in (0, 1]'),
    (['--rtf', '1.5'], '--rtf must be in (0, 1]'),
    (['--seconds', '0.5'], '--seconds must be at least 1'),
    (['--graph', '--stock'], '--stock is for the hub alone'),
])
def test_bad_arguments_are_refused_naming_what_was_wrong(argv, says, capsys):
    with pytest.raises(SystemExit) as exc:
        sitl.main(argv)
    assert exc.value.code == 2
    assert says in capsys.readouterr().err


def test_host_busy_counts_at_least_our_own_cpu_and_at_most_every_cpu_of_the_wall_time():
    from aerial_manipulator.bench.sitl_graph import host_busy_s
    tick = 1.0 / os.sysconf('SC_CLK_TCK')
    own0, host0, wall0 = time.process_time(), host_busy_s(), time.monotonic()
    while time.process_time() < own0 + 0.2:
        pass
    own, host, wall = (time.process_time() - own0, host_busy_s() - host0,
                       time.monotonic() - wall0)
    # the host's busy time includes this loop (one CPU, 0.2 s) and cannot exceed all its
    # CPUs for the wall time; per-CPU tick accounting rounds each side by a tick per CPU
    n = os.cpu_count()
    assert own - n * tick <= host <= n * wall + n * tick

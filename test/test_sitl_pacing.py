"""The SITL hub's pacing against the wall clock (crazyflie.sitl_hub.pace), without a
firmware: a stall is caught up in bursts, a lag beyond the bound is dropped."""
from __future__ import annotations

from aerial_manipulator.crazyflie.sitl_hub import pace

DT = 1e-3


def _run(stall_at: float, stall_s: float, until: float, *, step_cost_s: float = 2e-4,
         max_burst: int = 3, max_lag_steps: int = 100):
    """Drive ``pace`` as the hub's loop does: wait while early, run the steps it asks
    for (each ``step_cost_s`` of wall time), the host stopping the loop once for ``stall_s``
    at ``stall_at``. Returns (steps run, the largest burst, lags seen, resyncs)."""
    now, due, steps, burst, lags, resyncs, stalled = 0.0, 0.0, 0, 0, [], 0, False
    while now < until:
        if not stalled and now >= stall_at:
            now += stall_s
            stalled = True
        if now < due:
            now = due
            continue
        n, lag, due = pace(now, due, DT, max_burst, max_lag_steps)
        resyncs += lag < 0
        lags.append(lag)
        steps += n
        burst = max(burst, n)
        now += n * step_cost_s
    return steps, burst, lags, resyncs


def test_on_time_the_hub_steps_once_per_period():
    assert pace(1.0, 1.0, DT, 3, 100) == (1, 0, 1.0 + DT)
    steps, burst, lags, resyncs = _run(stall_at=1.0, stall_s=0.0, until=0.5)
    assert burst == 1 and resyncs == 0 and set(lags) == {0}
    assert abs(steps - 500) <= 1


def test_a_stall_is_caught_up_in_bursts_and_no_time_is_lost():
    """20 ms stopped at 0.1 s: bursts of at most 3 close the lag within ~10 ms of wall time,
    and by 0.2 s the hub has run as many steps as the wall clock allows (one per ms)."""
    steps, burst, lags, resyncs = _run(stall_at=0.1, stall_s=0.020, until=0.2)
    assert resyncs == 0 and burst == 3 and max(lags) == 20
    assert abs(steps - 200) <= 1
    caught = lags.index(max(lags))
    assert 0 in lags[caught:caught + 15]        # back on time within 15 passes


def test_a_lag_beyond_the_bound_is_dropped_and_counted():
    """150 ms stopped with a 100-step bound: the lag is dropped once (the vehicle's time
    stops for that long), the hub then runs on time."""
    steps, burst, lags, resyncs = _run(stall_at=0.1, stall_s=0.150, until=0.4)
    assert resyncs == 1 and burst == 1
    assert abs(steps - (400 - 150)) <= 2


def test_a_host_too_slow_for_real_time_falls_behind_and_resyncs():
    """Each step costing 1.5 ms of wall time: the hub runs flat out, the lag grows past the
    bound and is dropped again and again (RTF 1/1.5)."""
    steps, _, _, resyncs = _run(stall_at=9.0, stall_s=0.0, until=1.0, step_cost_s=1.5e-3)
    assert resyncs >= 3
    assert abs(steps - 1000 / 1.5) < 20

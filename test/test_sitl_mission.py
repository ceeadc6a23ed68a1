"""The thesis mission through the real firmware against the same mission through the model:
the benefit of feedforward + L1, baseline / (ff + L1) RMS pitch error, agrees within 25 %.

Four flights of the flight-test mission (25 g at the tip from the window's start, the arm's
swing profile), each through ``bridge_node`` and the ground graph at half real time:
``firmware: model`` (:func:`crazyflie_flight.fly_bridge`) and ``firmware: sitl``
(:func:`sitl_flight.fly_bridge_sitl`, from the ground, the hub waiting for the firmware's
answer to each IMU sample), each without augmentation and with
feedforward + L1 (L1's filter at 30 rad/s, n 3, the setting for the graph behind the bridge:
``l1_node``'s docstring). Slow (~3 min). ``-s`` prints the figures::

    .venv/bin/python -m pytest -p no:cacheprovider test/test_sitl_mission.py -s
"""
from __future__ import annotations

import pytest

from aerial_manipulator.harness.procs import ProcessError
from aerial_manipulator.sim.scenarios import metrics
from crazyflie_flight import fly_bridge
from sitl_flight import LAST_FACTS, fly_bridge_sitl
from sitl_support import needs_sitl

pytestmark = [needs_sitl, pytest.mark.slow]
#: L1's filter behind the bridge (l1_node docstring: the delay margin of the committed
#: 50 rad/s is shorter than the bridge's loop delay).
L1_BEHIND_BRIDGE = {'filter_bandwidth_rad_s': 30.0}
RTF = 0.5
#: The hub waits for the firmware's answer to every IMU sample (at half real time there is
#: room for it): a firmware the host schedules late then slows the hub instead of missing
#: stabilizer steps (docs/sitl.md).
MOTOR_WAIT_S = 0.05


def _sitl(ros_context, out_dir, **kw):
    """One SITL flight; flown once more only if the first never reached hover (a stalled
    odometry on a loaded host keeps the vehicle down: docs/sitl.md)."""
    for attempt in range(2):
        try:
            traj, _ = fly_bridge_sitl(context=ros_context, out_dir=out_dir / str(attempt),
                                      real_time_factor=RTF, motor_wait_s=MOTOR_WAIT_S, **kw)
            return traj
        except ProcessError as exc:
            if attempt or 'take-off' not in str(exc):
                raise
            print(f'no hover on the first flight ({exc}); trace {LAST_FACTS.get("trace")}')


@pytest.mark.filterwarnings('ignore::DeprecationWarning', 'ignore::UserWarning')
def test_ff_l1_benefit_through_the_real_firmware_matches_the_model_path(ros_context,
                                                                        tmp_path):
    rms, lost = {}, {}
    for path in ('model', 'sitl'):
        for cfg, kw in (('baseline', dict(feedforward='off', l1=False)),
                        ('ffl1', dict(feedforward='full', l1=True, l1_params=L1_BEHIND_BRIDGE))):
            out = tmp_path / f'{path}_{cfg}'
            traj = (fly_bridge(context=ros_context, out_dir=out, real_time_factor=RTF, **kw)
                    if path == 'model' else _sitl(ros_context, out, **kw))
            m = metrics(traj)
            rms[path, cfg], lost[path, cfg] = m['rms_pitch_error_deg'], m['lost']
    ratio = {p: rms[p, 'baseline'] / rms[p, 'ffl1'] for p in ('model', 'sitl')}
    print(f'RMS pitch error (deg) {rms}; baseline / (ff + L1): {ratio}')
    # the augmentation never loses the vehicle, on either path
    assert not lost['sitl', 'ffl1'] and not lost['model', 'ffl1'], (rms, lost)
    # the bound: the firmware path's benefit within 25 % of the model path's
    # (measured 1.00-1.13 x the model's in four pairs, load 4.2-8.1: docs/sitl.md)
    assert abs(ratio['sitl'] / ratio['model'] - 1.0) <= 0.25, (ratio, rms)

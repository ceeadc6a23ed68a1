"""The thesis' flight test under the geometric baseline with 25 g at the tip that no
controller knows (aerial_manipulator.sim.l1_geometric_flight): baseline, + geometric L1,
+ feedforward + L1, + feedforward following the L1's payload estimate; headless and over
the ROS graph (sim_node lockstep, every node in this process)."""
from __future__ import annotations

import numpy as np
import pytest

from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.l1_geometric_flight import (geometric_flight_scenario,
                                                        run_geometric_flight)
from aerial_manipulator.sim.scenarios import metrics
from aerial_manipulator.harness.graph_run import Configuration, fly_in_process
from aerial_manipulator.vehicle_config import load_vehicle_config

KEYS = ('peak_pitch_error_deg', 'rms_pitch_error_deg', 'peak_position_error_m',
        'rms_position_error_m')
#: (ff, L1, follow) of each headless run.
RUNS = {'baseline': ('off', False, False), '+ L1': ('off', True, False),
        '+ ff + L1': ('full', True, False), '+ ff(follow) + L1': ('full', True, True)}
#: The 12 s flight's holds (mission.flight_test_scenario: 1 s moves at 0.5, 5.5, 10.5 s):
#: (arm still from, next move at), s.
HOLDS = ((1.5, 5.5), (6.5, 10.5))


def _fly(duration_s, ff, l1, follow):
    sc = geometric_flight_scenario(duration_s=duration_s, feedforward=ff)
    return run_geometric_flight(load_vehicle_config(), load_sim_config(), sc, l1=l1,
                                follow_payload=follow)


@pytest.fixture(scope='module')
def flights():
    out = {name: _fly(12.0, *spec) for name, spec in RUNS.items()}
    for name, (traj, _) in out.items():
        m = metrics(traj)
        print(f'{name:18s} ' + ' '.join(f'{k} {m[k]:.4f}' for k in KEYS) + f' lost {m["lost"]}')
    return out


def test_l1_keeps_control_and_lowers_attitude_and_position_errors(flights):
    """Every metric of KEYS lower with L1 than without (both attitude and position), the L1
    runs never lose control, and the feedforward lowers the pitch errors further."""
    base = metrics(flights['baseline'][0])
    for name in ('+ L1', '+ ff + L1'):
        m = metrics(flights[name][0])
        assert not m['lost'], name
        for k in KEYS:
            assert m[k] < base[k], (name, k, m[k], base[k])
    l1, ff_l1 = (metrics(flights[n][0]) for n in ('+ L1', '+ ff + L1'))
    assert ff_l1['rms_pitch_error_deg'] < l1['rms_pitch_error_deg']
    assert ff_l1['peak_pitch_error_deg'] < l1['peak_pitch_error_deg']


@pytest.mark.parametrize('name', ['+ L1', '+ ff + L1'])
def test_payload_estimate_is_25_g_within_1_g_1_5_s_after_the_arm_stops(flights, name):
    """In each hold (arm reaching fully forward, then fully backward) the estimate is
    defined from 1 s after the arm stopped (the window: 0.5 s of still arm at 500 Hz, after
    the servo has settled below 0.2 rad/s) and within 25 g ± 1 g from 1.5 s until the arm
    moves again (measured: ≤ 0.26 g; at 1 s up to 1.07 g while the vehicle still swings
    from the move), and its reported 1-σ covers the error (3 σ)."""
    est = np.array([(t, np.nan if m is None else m, np.nan if s is None else s)
                    for t, m, s in flights[name][1].estimates])
    for still, move in HOLDS:
        w = (est[:, 0] >= still + 1.0) & (est[:, 0] < move)
        t, m, s = est[w].T
        assert not np.any(np.isnan(m)), (still, t[np.isnan(m)][:3])
        late = t >= still + 1.5
        t, m, s = t[late], m[late], s[late]
        err = np.abs(m - 0.025)
        print(f'{name} hold from {still} s: max |m - 25 g| {err.max() * 1e3:.3f} g, '
              f'1-sigma <= {s.max() * 1e3:.3f} g')
        assert err.max() < 0.001
        assert np.all(err <= 3.0 * s)


def test_feedforward_following_the_estimate_cuts_the_residual_pitch(flights):
    """The feedforward modelling the estimated payload: peak and RMS pitch error below the
    feedforward + L1 run's (the L1 then only carries what the model misses)."""
    ff_l1, follow = (metrics(flights[n][0]) for n in ('+ ff + L1', '+ ff(follow) + L1'))
    assert not follow['lost']
    assert follow['peak_pitch_error_deg'] < ff_l1['peak_pitch_error_deg']
    assert follow['rms_pitch_error_deg'] < ff_l1['rms_pitch_error_deg']


@pytest.mark.parametrize('ff', ['off', 'full'])
def test_over_the_ros_graph_equals_headless(ros_context, ff):
    """The 6 s flight (sim_node mission ``flight_test_geometric``, l1_node choosing its
    geometric form as sim_node publishes no integrators): each metric of KEYS within 10 %
    of the headless run (the graph tests' tolerance), and L1's estimate acted."""
    ros = fly_in_process(Configuration('L1', ff, True), context=ros_context, duration_s=6.0,
                         mission='flight_test_geometric', executor='lean')
    assert not ros.crashed
    head, _ = _fly(6.0, ff, True, False)
    mr, mh = metrics(ros.trajectory), metrics(head)
    for k in KEYS:
        print(f'ff {ff} {k}: ROS {mr[k]:.4f} headless {mh[k]:.4f}')
        assert mr[k] == pytest.approx(mh[k], rel=0.10), k
    assert np.any(ros.trajectory.u_l1 != 0.0)

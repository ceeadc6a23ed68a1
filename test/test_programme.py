"""The flight programme (sim.programme): take-off and landing headless, and its segments
through the ROS graph (sim_node flying the mission, all nodes in this process, lockstep)
against the headless runs of the same scenarios."""
from __future__ import annotations

import numpy as np
import pytest

from aerial_manipulator.sim import programme as pg
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.scenarios import metrics, run_scenario
from aerial_manipulator.harness.graph_run import Configuration, fly_in_process
from aerial_manipulator.vehicle_config import load_vehicle_config
from headless_runs import trial_names, trial_run

_CACHE: dict = {}


def _landed() -> float:
    return load_sim_config().physics.landing_gear_height_m


def _headless(mission: str):
    """The headless run of ``mission``; a 5.2 trial's is the one test_thesis_ch5.py checks
    (:mod:`headless_runs`, flown once per session)."""
    sc = pg.programme_scenario(mission, _landed())
    if sc.name in trial_names():
        return trial_run(sc.name)
    if mission not in _CACHE:
        _CACHE[mission] = run_scenario(load_vehicle_config(), load_sim_config(), sc)
    return _CACHE[mission]


def _at(headless, t):
    """Headless rows at the ROS trajectory's times (both at 100 Hz on the same grid; the
    graph's first sample is at 10 ms)."""
    idx = np.round(t / 0.01).astype(int)
    idx = idx[idx < len(headless.t)]
    assert np.allclose(headless.t[idx], t[:len(idx)], atol=1e-9)
    return idx


def _ros(ctx, mission: str, stop_s: float | None = None, intra_process: bool = False):
    """``mission`` flown in this process on the lean executor (what the executables spin),
    every message over DDS unless ``intra_process`` (in-process delivery, as ``composed``).
    Lockstep: rclpy's SingleThreadedExecutor gives the same truth bit for bit
    (test_graph_lockstep.py), at several times the cost."""
    seg = {s.mission: s for s in pg.programme(_landed())}[mission]
    return fly_in_process(Configuration.of(seg.scenario), context=ctx, executor='lean',
                          intra_process=intra_process,
                          duration_s=seg.scenario.duration_s, stop_s=stop_s, mission=mission,
                          payload_kg=seg.scenario.payload_kg,
                          control_rate_hz=seg.control_rate_hz, stop_on_crash=False).trajectory


def test_programme_order():
    """Take-off, the six 5.2 trials in the thesis' order, the 5.1.3 L1 trial, landing."""
    segs = pg.programme()
    assert [s.mission for s in segs] == ['takeoff'] + [f'trial{i}' for i in range(1, 7)] + [
        'l1_pickup', 'land']
    assert segs[7].scenario.l1 and segs[7].scenario.payload_kg == 0.025
    assert segs[7].scenario.modelled_payload_kg == 0.0 and segs[7].scenario.payload_time_s > 0


def test_takeoff_from_rest_to_hover_within_5_s_without_overshoot():
    """From rest on the ground (disarmed, t = 0) to within 5 cm of 1 m: measured 4.04 s, no
    overshoot (0.000 m). Bounds: ≤ 5 s, overshoot ≤ 0.2 m; flown without tipping (|pitch|
    error < 1°, measured 0.10°)."""
    tr = _headless('takeoff')
    m = pg.takeoff_metrics(tr)
    assert not tr.motors_on[0] and tr.motors_on[-1]
    assert tr.position[0, 2] == pytest.approx(_landed(), abs=1e-3)
    assert m['time_to_hover_s'] <= 5.0 and m['overshoot_m'] <= 0.2, m
    assert metrics(tr)['peak_pitch_error_deg'] < 1.0, metrics(tr)


def test_landing_touchdown_slow_and_disarmed_within_1_s():
    """From the hover: touchdown at 0.146 m/s, disarmed 0.21 s later, motors off to the end.
    Bounds: ≤ 0.5 m/s, ≤ 1 s."""
    tr = _headless('land')
    m = pg.landing_metrics(tr, _landed())
    assert m['touchdown_speed_m_s'] <= 0.5 and m['disarm_delay_s'] <= 1.0, m
    off = np.flatnonzero(~tr.motors_on)
    assert off.size and not tr.motors_on[off[0]:].any()
    assert abs(tr.position[-1, 2] - _landed()) < 0.005


def test_touchdown_needs_the_height_held():
    td = pg.Touchdown(0.05)
    assert not td.update(0.0, 0.055) and not td.update(0.1, 0.07)   # bounced up: restarts
    assert not td.update(0.2, 0.05) and not td.update(0.35, 0.05)
    assert td.update(0.4, 0.05)


def test_landing_over_the_graph_equals_the_headless_landing(ros_context):
    """sim_node flies the landing mission (its own touchdown check disarms): the truth is the
    headless run's to 1e-9 m (no feedforward answer is used: the arm hangs), and the motors
    go off within 1 s of touchdown."""
    ros = _ros(ros_context, 'land')
    head = _headless('land')
    idx = _at(head, ros.t)
    assert len(idx) >= 690
    np.testing.assert_allclose(ros.position[:len(idx)], head.position[idx], rtol=0, atol=1e-9)
    m = pg.landing_metrics(ros, _landed())
    assert m['touchdown_speed_m_s'] <= 0.5 and m['disarm_delay_s'] <= 1.0, m


def test_baseline_trial_with_payload_over_the_graph_equals_the_headless_trial(ros_context):
    """Trial 4 (geometric baseline, 25 g modelled: the firmware's gains rescaled by sim_node
    from the mission as headless) through the graph, the first 10 s (the arm reaches forward
    at 2 s and swings back at 8 s): truth equal to 1e-9 m and rad."""
    ros = _ros(ros_context, 'trial4', stop_s=10.0)
    head = _headless('trial4')
    idx = _at(head, ros.t)
    assert len(idx) >= 990
    n = len(idx)
    np.testing.assert_allclose(ros.position[:n], head.position[idx], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ros.rpy[:n], head.rpy[idx], rtol=0, atol=1e-9)


def test_all_six_trials_over_the_graph_within_10_percent_of_headless(ros_context):
    """The six 5.2 trials through the graph (sim_node at the logs' 100 Hz, feedforward_node
    matching each sample with the mission's command of its tick; all nodes in this process,
    lockstep, the lean executor and in-process delivery as ``composed``) against the
    headless runs: RMS pitch error and peak position error each within 10 % (the flight
    table's tolerance). Measured: the baselines equal; static and full 0.96-0.99x on RMS
    pitch, 0.955-0.978x on peak position (ROS lower: sim_node publishes the log samples at
    once, the headless graph hears them after the 4 ms downlink)."""
    bad = []
    for i in range(1, 7):
        ros = metrics(_ros(ros_context, f'trial{i}', intra_process=True))
        head = metrics(_headless(f'trial{i}'))
        for key in ('rms_pitch_error_deg', 'peak_position_error_m'):
            ratio = ros[key] / head[key]
            print(f'trial{i} {key}: ROS {ros[key]:.4f} headless {head[key]:.4f} ({ratio:.3f})')
            if not 0.9 <= ratio <= 1.1:
                bad.append(f'trial{i} {key}: ROS {ros[key]:.4f} vs {head[key]:.4f}')
        assert not ros['lost'], f'trial{i}'
    assert not bad, bad


def test_report_and_figure_of_the_programme(tmp_path):
    """The main job's report lists the trial metrics and the take-off / landing checks, and
    each segment's figure is a three-panel PNG (headless trajectories stand in for the ROS
    ones here: the writer takes any Trajectory)."""
    from aerial_manipulator.tools.flight_programme import SegmentResult, report, write_figure
    segs = {s.mission: s for s in pg.programme(_landed())}
    results = [SegmentResult(segs[m], _headless(m), _headless(m), 0.0, None)
               for m in ('takeoff', 'land')]
    text = report(results)
    assert '| take-off | ROS | time to hover ±5 cm (s) | 4.04 |' in text, text
    assert '| landing | headless | disarmed after touchdown (s) | 0.21 |' in text, text
    png = tmp_path / 'land.png'
    write_figure(results[1], png)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 20_000

"""Closed loop over DDS with sim_node in lockstep, all nodes in this process (composed).

The graph — sim_node, mocap_node, accel_estimator_node, feedforward_node, l1_node — runs on
one executor on a private context and domain; the scenario is the payload swing (fig. 5.3b,
shortened to 4 s), flown tick-exact by sim_node's mission. Compared against the headless
reproduction of the same scenario (:func:`aerial_manipulator.sim.scenarios.run_scenario`).

The closed-loop runs spin the lean executor (what the executables spin) with every message
over DDS: the same ground truth, bit for bit, as rclpy's SingleThreadedExecutor
(:func:`test_same_run_twice_gives_the_same_ground_truth` shows it on each executor) in a
fifth of the time (the 4 s swing pair: 2.3 + 6.0 s against 15.7 + 20.2 s at load 6).
"""
from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np
import pytest

from aerial_manipulator.runtime.lockstep import LockstepGate
from aerial_manipulator.sim.mission import payload_swing_scenario
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.scenarios import metrics, run_scenario
from aerial_manipulator.harness.graph_run import CONFIGURATIONS, fly_in_process
from aerial_manipulator.vehicle_config import load_vehicle_config

DURATION_S = 4.0
BASELINE, FF_L1 = CONFIGURATIONS[0], CONFIGURATIONS[2]


@functools.lru_cache(maxsize=None)
def _headless(cfg):
    """The headless run of ``cfg`` (deterministic: flown once for the module)."""
    sc = payload_swing_scenario(duration_s=DURATION_S, feedforward=cfg.feedforward, l1=cfg.l1)
    return run_scenario(load_vehicle_config(), load_sim_config(), sc)


def _at(headless, t):
    """Headless rows at the ROS trajectory's times (both at 100 Hz on the same grid)."""
    idx = np.round(t / 0.01).astype(int)
    assert np.allclose(headless.t[idx], t, atol=1e-9)
    return idx


def _fly(ctx, cfg, stop_s=None, executor='lean'):
    """``cfg`` flown in this process, every message over DDS (no in-process delivery)."""
    return fly_in_process(cfg, context=ctx, duration_s=DURATION_S, stop_s=stop_s,
                          mission='payload_swing', executor=executor, intra_process=False)


# ------------------------------------------------------------------- the gate, ROS-free

def test_gate_waits_for_every_present_publisher_and_ignores_absent_ones():
    gate = LockstepGate(['/ff', '/l1'])
    gate.open(2_000_000, {'/ff': 1, '/l1': 0})     # no L1 node: not waited for
    assert gate.missing() == {'/ff': 1}
    gate.note('/ff', 0)                             # an answer to an older tick
    assert not gate.complete() and gate.stats.late == 1
    gate.note('/ff', 2_000_000)
    assert gate.complete()
    gate.open(4_000_000, {'/ff': 2, '/l1': 1})     # two feedforward publishers
    gate.note('/ff', 4_000_000)
    gate.note('/l1', 4_000_000)
    assert gate.missing() == {'/ff': 1}


# ------------------------------------------------------------------- closed loop

def test_baseline_over_dds_reproduces_the_headless_run(ros_context):
    """With the augmentation nodes answering zero, the ROS run is the headless run."""
    ros = _fly(ros_context, BASELINE, stop_s=1.0).trajectory
    head = _headless(BASELINE)
    idx = _at(head, ros.t)
    assert len(ros.t) >= 99
    np.testing.assert_allclose(ros.position, head.position[idx], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ros.rpy, head.rpy[idx], rtol=0, atol=1e-9)


def test_same_run_twice_gives_the_same_ground_truth(ros_context):
    """Three times, on executors that order callbacks differently, over DDS and delivered
    in-process (the lean executor, as ``composed`` runs): one ground truth."""
    a = fly_in_process(FF_L1, context=ros_context, duration_s=DURATION_S, stop_s=1.0,
                       mission='payload_swing', executor='events').trajectory
    for executor in ('single', 'lean'):
        b = fly_in_process(FF_L1, context=ros_context, duration_s=DURATION_S, stop_s=1.0,
                           mission='payload_swing', executor=executor).trajectory
        assert len(a.t) >= 60 and np.array_equal(a.t, b.t), executor
        assert np.array_equal(a.position, b.position), executor
        assert np.array_equal(a.rpy, b.rpy), executor
        assert np.array_equal(a.u_ff, b.u_ff) and np.array_equal(a.u_l1, b.u_l1), executor
    assert np.any(a.u_ff != 0.0) and np.any(a.u_l1 != 0.0)   # the augmentation did act


def test_feedforward_l1_beats_baseline_by_the_headless_ratio(ros_context):
    """RMS pitch error over the swing, baseline / (feedforward + L1): ROS within 10 % of
    headless, and above 1 (the augmentation helps). A run that loses control ends when the
    airframe nears the floor; the baseline's window is then cut there on both sides."""
    ros_b, ros_f = (_fly(ros_context, c) for c in (BASELINE, FF_L1))
    assert not ros_f.crashed, f'feedforward + L1 lost control at {ros_f.sim_s:.2f} s over DDS'
    head_b, head_f = _headless(BASELINE), _headless(FF_L1)
    lo, hi = head_b.window
    win_b = (lo, min(hi, ros_b.trajectory.t[-1]))
    key = 'rms_pitch_error_deg'
    ratio_ros = (metrics(ros_b.trajectory, win_b)[key] / metrics(ros_f.trajectory)[key])
    ratio_head = metrics(head_b, win_b)[key] / metrics(head_f)[key]
    assert ratio_ros > 1.0
    assert ratio_ros == pytest.approx(ratio_head, rel=0.10)


def test_the_hold_names_only_what_sim_node_publishes(ros_context):
    """graph_run.SIM_TOPICS (what hold_matched counts) are sim_node's own publishers when it
    flies a mission: a name it does not publish would make it refuse to start."""
    from rclpy.parameter import Parameter

    from aerial_manipulator.nodes.sim_node import SimNode
    from rclpy.qos import ReliabilityPolicy

    from aerial_manipulator.harness.graph_run import BEST_EFFORT_SIM_TOPICS, SIM_TOPICS
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('mission', value='hover'), Parameter('start_airborne', value=True)])
    try:
        published = {p.topic_name: p for p in sim.publishers}
        assert {sim.resolve_topic_name(t) for t in SIM_TOPICS} <= set(published)
        best_effort = {t for t in SIM_TOPICS if published[sim.resolve_topic_name(t)]
                       .qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT}
        assert best_effort == set(BEST_EFFORT_SIM_TOPICS)
    finally:
        sim.destroy_node()


def test_the_hold_counts_a_recorder_that_subscribes_later(ros_context):
    """A bag recorder subscribes a topic once it sees it published, after sim_node starts:
    the hold wants one more subscription on each sim topic it records, so its subscription
    cannot stand in for a graph node's that is still unmatched (the run would then differ from
    the in-process one). Nothing subscribed here: the counts are the recorder's."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from aerial_manipulator.bag.record import Recorder
    from aerial_manipulator.bag.storage import BagWriter
    from aerial_manipulator.harness.graph_run import SIM_TOPICS, hold_matched, recorded_sim_topics
    node = rclpy.create_node('hold_probe', namespace='/hold_test', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    try:
        assert hold_matched(node, spin, settle_s=0.05) == ''
        assert hold_matched(node, spin, settle_s=0.05, later=['imu', 'sim/ground_truth']) \
            == 'imu=1,sim/ground_truth=1'
        with tempfile.TemporaryDirectory() as d:
            writer = BagWriter(Path(d) / 'bag')
            writer.open()
            rec = Recorder(node, writer, topics=['imu', '/hold_test/control/moment', 'odom'])
            assert recorded_sim_topics(rec, node) == ['imu', 'control/moment']
            everything = Recorder(node, writer)
            assert recorded_sim_topics(everything, node) == list(SIM_TOPICS)
            writer.close()
    finally:
        ex.shutdown()
        node.destroy_node()

"""The lockstep closed loop through separate processes started from the console scripts.

sim_node, mocap_node, accel_estimator_node, feedforward_node and l1_node each run as their
own executable from ``lib/aerial_manipulator/`` under ``--ros-args -r __ns:=/cf1``, on this
test's domain (inherited through the environment). The ground truth must be the one the
same configuration gives with every node in one process, its messages delivered in-process
(``runtime/intra.py``, as ``composed`` does) — the lockstep makes the run
independent of how the processes are scheduled — and the namespace must hold every topic.
"""
from __future__ import annotations

import numpy as np

from aerial_manipulator.harness.graph_run import CONFIGURATIONS, fly, fly_in_process

STOP_S = 1.0
FF_L1 = CONFIGURATIONS[2]
_INPROC: list = []


def _in_process(ctx):
    """The in-process reference, as ``composed`` runs it (lean executor, delivered
    in-process); lockstep makes it one run whatever the context, so it flies once."""
    if not _INPROC:
        _INPROC.append(fly_in_process(FF_L1, context=ctx, duration_s=5.0, stop_s=STOP_S,
                                      mission='payload_swing', executor='lean'))
    return _INPROC[0]


def test_processes_give_the_in_process_ground_truth(ros_context, tmp_path):
    procs = fly(FF_L1, context=ros_context, out_dir=tmp_path, duration_s=5.0, stop_s=STOP_S,
                mission='payload_swing', namespace='/cf1', bag=True)
    inproc = _in_process(ros_context)
    _assert_same_flight(procs, inproc)
    assert any(v != 0.0 for v in procs.answers['control/l1'].values())
    # Every node's log exists and the bag holds the namespaced vehicle topics.
    logs = {p.stem for p in procs.log_dir.glob('*.log')}
    assert logs == {'sim_node', 'mocap_node', 'accel_estimator_node', 'feedforward_node',
                    'l1_node'}
    counts = procs.topic_counts
    for topic in ('/cf1/imu', '/cf1/control/feedforward', '/cf1/control/l1',
                  '/cf1/sim/ground_truth', '/cf1/angular_acceleration', '/cf1/odom'):
        assert counts.get(topic, 0) > 0, f'{topic} not recorded: {sorted(counts)}'
    # 500 Hz answers (the recorder joins late)
    assert counts['/cf1/control/l1'] >= 3 * len(procs.trajectory.t)


def _assert_same_flight(procs, inproc):
    """The same ground truth on the stamps both recorded, and the same answers."""
    a, b = procs.trajectory, inproc.trajectory
    # The recorder of a fresh process graph may join a few samples late: compare the stamps
    # both runs have (a run ends at its duration or when the vehicle comes down).
    common, ia, ib = np.intersect1d(np.round(a.t * 100), np.round(b.t * 100),
                                    return_indices=True)
    assert len(common) >= 60
    # The trajectories end at the stop, whatever the recorder drained after it.
    assert a.t[-1] <= STOP_S + 1e-9 and b.t[-1] <= STOP_S + 1e-9
    assert np.array_equal(a.position[ia], b.position[ib])
    assert np.array_equal(a.rpy[ia], b.rpy[ib])
    # Every answer both recorders received is the same number. A recorder is outside the
    # lockstep (the graph does not wait for it), so on a loaded host it can miss a few of the
    # 500 Hz answers (a reliable publisher keeps 10); those are counted, not compared (a
    # graph that answered differently would have moved the vehicle: the positions above).
    span = a.t[ia[0]] * 1e9, a.t[ia[-1]] * 1e9
    for topic in ('control/feedforward', 'control/l1'):
        ra, rb = procs.answers[topic], inproc.answers[topic]
        both = sorted(s for s in ra.keys() & rb.keys() if span[0] <= s <= span[1])
        ticks = (span[1] - span[0]) * 500e-9
        assert len(both) >= 0.5 * ticks, f'{topic}: {len(both)} common answers of {ticks:.0f}'
        differ = [(s, ra[s], rb[s]) for s in both if ra[s] != rb[s]]
        assert not differ, f'{topic}: {len(differ)} answers differ, first {differ[:3]}'


def test_composed_gives_the_in_process_ground_truth(ros_context, tmp_path):
    """All five nodes in one ``composed`` process (messages in-process), each with its own
    parameters (a per-node parameter file): the same flight. Its ``-p`` overrides reached
    every node before — sim_node's true ``payload_mass`` became feedforward_node's known one,
    and ``flight --composed`` flew another experiment (8.7° RMS pitch error with feedforward
    against 26.9° across processes)."""
    comp = fly(FF_L1, context=ros_context, out_dir=tmp_path, duration_s=5.0, stop_s=STOP_S,
               mission='payload_swing', namespace='/cf1', composed=True)
    _assert_same_flight(comp, _in_process(ros_context))

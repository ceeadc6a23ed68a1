"""The lockstep closed loop through separate processes started from the console scripts.

sim_node, mocap_node, accel_estimator_node, feedforward_node and l1_node each run as their
own executable from ``lib/aerial_manipulator/`` under ``--ros-args -r __ns:=/cf1``, on this
test's domain (inherited through the environment). The ground truth must be the one the
same configuration gives with every node in one process — the lockstep makes the run
independent of how the processes are scheduled — and the namespace must hold every topic.
"""
from __future__ import annotations

import numpy as np

from aerial_manipulator.tools.graph_run import CONFIGURATIONS, fly, fly_in_process

STOP_S = 1.0
FF_L1 = CONFIGURATIONS[2]


def test_processes_give_the_in_process_ground_truth(ros_context, tmp_path):
    procs = fly(FF_L1, context=ros_context, out_dir=tmp_path, duration_s=5.0, stop_s=STOP_S,
                mission='payload_swing', namespace='/cf1', bag=True)
    inproc = fly_in_process(FF_L1, context=ros_context, duration_s=5.0, stop_s=STOP_S,
                            mission='payload_swing')
    a, b = procs.trajectory, inproc.trajectory
    # The recorder of a fresh process graph may join a few samples late: compare the stamps
    # both runs have (a run ends at its duration or when the vehicle comes down).
    common, ia, ib = np.intersect1d(np.round(a.t * 100), np.round(b.t * 100),
                                    return_indices=True)
    assert len(common) >= 60
    assert np.array_equal(a.position[ia], b.position[ib])
    assert np.array_equal(a.rpy[ia], b.rpy[ib])
    ia, ib = ia[:-1], ib[:-1]    # the last tick's answers may still be in flight at the stop
    assert np.array_equal(a.u_ff[ia], b.u_ff[ib]) and np.array_equal(a.u_l1[ia], b.u_l1[ib])
    assert np.any(a.u_l1[ia] != 0.0)
    # Every node's log exists and the bag holds the namespaced vehicle topics.
    logs = {p.stem for p in procs.log_dir.glob('*.log')}
    assert logs == {'sim_node', 'mocap_node', 'accel_estimator_node', 'feedforward_node',
                    'l1_node'}
    counts = procs.topic_counts
    for topic in ('/cf1/imu', '/cf1/control/feedforward', '/cf1/control/l1',
                  '/cf1/sim/ground_truth', '/cf1/angular_acceleration', '/cf1/odom'):
        assert counts.get(topic, 0) > 0, f'{topic} not recorded: {sorted(counts)}'
    assert counts['/cf1/control/l1'] >= 3 * len(a.t)   # 500 Hz answers (recorder joins late)

"""Fleet: two vehicles /cf1 and /cf2 flown together, one /clock, no cross-talk.

/cf1 flies the flight-test mission (its arm swings fully forward and back); /cf2 hovers with its
arm hanging. Both run the same ground node set (static feedforward) from the same config, each
in its namespace, and one simulator process steps both in lockstep on one clock.
"""
from __future__ import annotations

import numpy as np
import pytest

from aerial_manipulator.tools.fleet import Vehicle, fleet_of, fly_fleet

STOP_S = 1.6   # cf1's arm is fully forward by 1.5 s (flight test: 1 s move from 0.5 s)


@pytest.fixture(scope='module')
def fleet_run(tmp_path_factory):
    import os

    import rclpy
    from domain_coordinator import domain_id
    from rclpy.context import Context
    with domain_id() as did:
        saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
        os.environ.update(ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        ctx = Context()
        rclpy.init(context=ctx, domain_id=did)
        try:
            yield fly_fleet([Vehicle('/cf1', mission='flight_test', feedforward='static'),
                             Vehicle('/cf2', mission='hover', feedforward='static', seed=1)],
                            context=ctx, out_dir=tmp_path_factory.mktemp('fleet'),
                            duration_s=4.0, stop_s=STOP_S)
        finally:
            rclpy.shutdown(context=ctx)
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def test_swinging_one_arm_leaves_the_other_vehicles_feedforward_at_zero(fleet_run):
    cf1, cf2 = fleet_run.trajectories['/cf1'], fleet_run.trajectories['/cf2']
    assert not any(fleet_run.crashed.values())
    assert np.min(cf1.arm_command) < -1.5                # cf1's arm went fully forward
    assert np.all(cf2.arm_command == 0.0)                # cf2 never saw cf1's commands
    peak1 = np.max(np.abs(cf1.u_ff))
    assert peak1 > 0.01                                  # cf1's feedforward answered its arm
    # cf2's is its own hanging arm's gravity moment at its small pitch: a tenth of cf1's at most
    assert np.max(np.abs(cf2.u_ff)) < 0.1 * peak1


def test_one_shared_clock_in_lockstep(fleet_run):
    cf1, cf2 = fleet_run.trajectories['/cf1'], fleet_run.trajectories['/cf2']
    assert fleet_run.clock_publishers == ['/cf1/sim_node']
    # both vehicles published every 100 Hz sample of the same run, stamp for stamp
    assert cf1.t.size == cf2.t.size >= round(STOP_S * 100) - 1
    assert np.array_equal(cf1.t, cf2.t)


def test_fleet_of_names_and_seeds():
    fleet = fleet_of(3, mission='hover')
    assert [v.namespace for v in fleet] == ['/cf1', '/cf2', '/cf3']
    assert [v.seed for v in fleet] == [0, 1, 2]
    with pytest.raises(ValueError, match='1 to 16'):
        fleet_of(0)

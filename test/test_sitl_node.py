"""``virtual_crazyflie`` with ``firmware: sitl`` as its own process: the room's outputs in
wall time, cflib through it, and the node's exit when the firmware process dies. Slow: one
firmware start (~5 s) and a cflib connection."""
from __future__ import annotations

import os
import re
import signal
import time

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.harness.procs import ProcessGroup, wait_until
from sitl_support import needs_sitl, stock_binary

pytestmark = [needs_sitl, pytest.mark.slow]
cflib.crtp.init_drivers()


def _from_log(proc, pattern: str, timeout_s: float) -> re.Match:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = re.search(pattern, proc.log_path.read_text(errors='replace'))
        if m:
            return m
        assert proc.alive(), proc.log_tail()
        time.sleep(0.1)
    raise AssertionError(f'no {pattern!r} in the log:\n{proc.log_tail()}')


def test_sitl_node_publishes_the_room_serves_cflib_and_exits_3_when_the_firmware_dies(
        ros_context, tmp_path):
    stock_binary()                             # build outside the node's start-up timeout
    with ProcessGroup(tmp_path / 'logs') as group:
        proc = group.start('virtual_crazyflie', params={
            'firmware': 'sitl', 'port': 0, 'sitl_log': str(tmp_path / 'fw.log')})
        uri = _from_log(proc, r'\(SITL firmware\) on (udp://\S+)', 90.0).group(1)
        pid = int(_from_log(proc, r'SITL firmware pid (\d+)', 1.0).group(1))
        probe = rclpy.create_node('probe', context=ros_context)
        ex = SingleThreadedExecutor(context=ros_context)
        ex.add_node(probe)
        got = {'clock': [], 'pose': [], 'truth': []}
        probe.create_subscription(Clock, '/clock', lambda m: got['clock'].append(
            m.clock.sec + 1e-9 * m.clock.nanosec), COMMAND_QOS)
        probe.create_subscription(PoseStamped, 'mocap/pose',
                                  lambda m: got['pose'].append(m.pose.position.z), SENSOR_QOS)
        probe.create_subscription(Odometry, 'sim/ground_truth',
                                  lambda m: got['truth'].append(m), COMMAND_QOS)
        spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
        try:
            wait_until(lambda: len(got['pose']) > 240, spin=spin, timeout_s=30.0,
                       what='a second of Vicon poses', group=group)
            wall0, sim0 = time.monotonic(), got['clock'][-1]
            wait_until(lambda: time.monotonic() > wall0 + 2.0, spin=spin, timeout_s=5.0,
                       what='two seconds', group=group)
            rtf = (got['clock'][-1] - sim0) / (time.monotonic() - wall0)
            # wall time: the hub never runs ahead of the wall clock (≤ 1.05: the 5 ms /clock
            # period over 2 s) and falls behind only by the host's stalls (0.43 was the worst
            # 1 s window of bench.sitl at load 14; 0.3 says it is stepping, not stopped)
            assert 0.3 < rtf <= 1.05, rtf
            assert got['truth'] and all(abs(z - got['pose'][0]) < 0.01 for z in got['pose'])
            with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=str(tmp_path / 'toc'))) as scf:
                assert 'supervisor' in scf.cf.log.toc.toc
            os.kill(pid, signal.SIGKILL)       # the firmware dies under the node
            deadline = time.monotonic() + 10.0
            while proc.alive() and time.monotonic() < deadline:
                spin(0.05)
            assert not proc.alive(), 'the node outlived its firmware'
            assert proc.popen.returncode == 3, proc.log_tail()
            assert re.search(r'SITL firmware \(pid \d+\) exited with status -9',
                             proc.log_path.read_text()), proc.log_tail()
        finally:
            ex.shutdown()
            probe.destroy_node()


@pytest.mark.parametrize('overrides, words', [
    ({'firmware': 'sitl', 'start_airborne': True}, 'start_airborne needs firmware: model'),
    ({'sitl_app': '/somewhere'}, 'are for firmware: sitl'),
    ({'firmware': 'beta'}, "one of \\['model', 'sitl'\\]")])
def test_node_refuses_parameter_combinations_the_firmware_cannot_fly(ros_context, overrides,
                                                                      words):
    from rclpy.parameter import Parameter

    from aerial_manipulator.errors import ConfigError
    from aerial_manipulator.nodes.virtual_crazyflie_node import VirtualCrazyflieNode
    with pytest.raises(ConfigError, match=words):
        VirtualCrazyflieNode(context=ros_context, parameter_overrides=[
            Parameter('port', value=0), *(Parameter(k, value=v) for k, v in overrides.items())])

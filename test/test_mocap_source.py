"""``mocap_source`` on libmotioncapture's own ``mock`` backend, and its ROS-free frame rules."""
import math
import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor

from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.lab.mocap_frames import Backoff, parse_bodies, to_world
from aerial_manipulator.runtime.common import EXIT_REFUSED, SENSOR_QOS
from aerial_manipulator.runtime.diagnostics import DIAGNOSTICS_QOS
from conftest import child_env, executable

S = math.sqrt(0.5)


def test_y_up_frame_is_rotated_into_z_up_world():
    """y-up (x right, y up, z toward the viewer) → world: (x, y, z) ↦ (x, −z, y); a body
    yawed 90° about the vertical (y-up's y) is yawed 90° about world z."""
    p, q = to_world((1.0, 2.0, 3.0), (S, 0.0, S, 0.0), 'y_up')
    np.testing.assert_allclose(p, (1.0, -3.0, 2.0), atol=1e-12)
    np.testing.assert_allclose(q, (0.0, 0.0, S, S), atol=1e-12)
    p, q = to_world((1.0, 2.0, 3.0), (2.0, 0.0, 0.0, 0.0), 'z_up')   # normalised, reordered
    np.testing.assert_allclose(q, (0.0, 0.0, 0.0, 1.0))
    with pytest.raises(InputError, match='quaternion'):
        to_world((0, 0, 0), (0, 0, 0, 0), 'z_up')
    with pytest.raises(ConfigError, match='axes'):
        to_world((0, 0, 0), (1, 0, 0, 0), 'x_up')


def test_bodies_filter_and_backoff():
    assert parse_bodies('cf1, cf2 cf3') == {'cf1', 'cf2', 'cf3'} and parse_bodies('') == set()
    with pytest.raises(ConfigError, match="'2cf'"):
        parse_bodies('cf1,2cf')
    b = Backoff(0.1, 0.5)
    assert [b.next() for _ in range(5)] == [0.1, 0.2, 0.4, 0.5, 0.5]
    b.reset()
    assert b.next() == 0.1


def _start(*params):
    args = [executable('mocap_source'), '--ros-args']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    return proc.returncode, err


class _Probe:
    def __init__(self, ctx):
        self.node = rclpy.create_node('probe', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def spin_until(self, cond, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not cond():
            self.ex.spin_once(timeout_sec=0.05)
        return cond()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


BODIES = 'cf1(0.5,-0.25,1.0,1,0,0,0);cf2(0,0,1,0.7071,0,0,0.7071);wand(1,1,1,1,0,0,0)'


def test_mock_bodies_appear_with_pose_frame_and_rate(ros_context):
    """Three mock bodies at 100 Hz, two asked for: /cf1 and /cf2/mocap/pose carry the mock's
    poses in ``world`` (float32 from the library: 1e-6), quaternion reordered to (x, y, z, w);
    the unasked body gets no topic; the rate is the mock's 100 Hz within [40, 115] (the mock
    sleeps a period per frame; a loaded 2-core host delivered 71 of 100 in the library's own
    loop, and above 115 would mean frames published twice)."""
    proc = _start('type:=mock', f'rigid_bodies:={BODIES}', 'frequency:=100', 'bodies:=cf1,cf2')
    probe = _Probe(ros_context)
    got = {'cf1': [], 'cf2': []}
    try:
        for name, msgs in got.items():
            probe.node.create_subscription(
                PoseStamped, f'/{name}/mocap/pose',
                lambda m, msgs=msgs: msgs.append((time.monotonic(), m)), SENSOR_QOS)
        assert probe.spin_until(lambda: all(got.values()), 30.0), proc.poll()
        t0 = time.monotonic()
        n0 = len(got['cf1'])
        probe.spin_until(lambda: False, 3.0)
        rate = (len(got['cf1']) - n0) / (time.monotonic() - t0)
        topics = {t for t, _ in probe.node.get_topic_names_and_types()}
    finally:
        probe.close()
        code, err = _stop(proc)
    assert code == 0, err
    assert '/wand/mocap/pose' not in topics
    m1, m2 = got['cf1'][-1][1], got['cf2'][-1][1]
    assert m1.header.frame_id == 'world' == m2.header.frame_id
    p, o = m1.pose.position, m1.pose.orientation
    np.testing.assert_allclose((p.x, p.y, p.z), (0.5, -0.25, 1.0), atol=1e-6)
    np.testing.assert_allclose((o.x, o.y, o.z, o.w), (0, 0, 0, 1), atol=1e-6)
    o = m2.pose.orientation
    np.testing.assert_allclose((o.x, o.y, o.z, o.w), (0, 0, S, S), atol=1e-6)
    # one stamp per frame, shared by its bodies (best-effort may drop a sample: 90 %)
    stamps = [{(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in got[b]} for b in got]
    assert len(stamps[0] & stamps[1]) >= 0.9 * min(map(len, stamps))
    assert 40.0 <= rate <= 115.0, rate


@pytest.mark.parametrize('params, named', [
    (('type:=vicon', 'hostname:=no-such-host.invalid'), "hostname 'no-such-host.invalid'"),
    (('type:=vicom', 'hostname:=127.0.0.1'), "type 'vicom'"),
    (('type:=vicon',), 'hostname: required'),
    (('type:=vicon', 'hostname:=127.0.0.1', 'connect_timeout_s:=1.0'), 'no connection within'),
])
def test_bad_hostname_or_type_refuses_naming_it(ros_domain, params, named):
    """Exit code 2 and one line on stderr naming what was wrong (a Vicon client on a host
    with no server blocks in native code: the child process is killed after the timeout)."""
    proc = _start(*params)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_REFUSED, err
    last = err.strip().splitlines()[-1]
    assert last.startswith('mocap_source: refused to start:') and named in last, last
    assert 'Traceback' not in err


def test_silent_system_counts_as_lost_and_is_reconnected(ros_context):
    """A mock at 1 Hz against a 0.5 s frame timeout: every connection goes silent before its
    first frame. The node stays up, reconnects with back-off and /diagnostics counts it."""
    proc = _start('type:=mock', 'rigid_bodies:=cf1(0,0,1,1,0,0,0)', 'frequency:=1',
                  'frame_timeout_s:=0.5', 'reconnect_backoff_s:=0.1',
                  'reconnect_backoff_max_s:=0.2', 'diagnostics_period_s:=0.5')
    probe = _Probe(ros_context)
    seen = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name.endswith('mocap_source'):
                seen.update({kv.key: kv.value for kv in st.values})
                seen['level'] = st.level
    try:
        probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)
        ok = probe.spin_until(lambda: int(seen.get('value.mocap.losses', 0)) >= 3, 30.0)
        alive = proc.poll() is None
    finally:
        probe.close()
        code, err = _stop(proc)
    assert ok and alive, (seen, err[-2000:])
    assert int(seen['event.mocap_lost']) >= 3 and int(seen['value.mocap.connects']) >= 3
    assert 'no frame for' in seen['value.mocap.last_error']
    assert code == 0 and 'Traceback' not in err


def test_mocap_node_takes_its_world_frame_id_from_a_parameter(ros_context):
    """world_frame_id:=mocap (motion_capture_tracking's frame): its poses become odom in
    ``world``; a pose in ``world`` is then refused as the wrong frame, and counted."""
    from nav_msgs.msg import Odometry

    from aerial_manipulator.runtime import convert as cv
    from aerial_manipulator.nodes.mocap_node import MocapNode
    from nodes_harness import Harness
    h = Harness(ros_context, MocapNode, {'diagnostics_period_s': 0.1, 'world_frame_id': 'mocap',
                                         'stale_after_s': 5.0, 'reset_after_s': 10.0},
                listen=[(Odometry, 'odom')])
    try:
        h.publisher(PoseStamped, 'mocap/pose', qos=SENSOR_QOS)
        h.connect(['mocap/pose'], ['odom'])
        t0, dt = 10**9, 4_166_667
        for k in range(5):
            out = h.step_for_stamp([('mocap/pose', cv.pose_msg(
                t0 + k * dt, (0.1, 0.2, 1.0), (0, 0, 0, 1), frame='mocap'))], 'odom', t0 + k * dt)
        assert out.header.frame_id == 'world'
        assert out.pose.pose.position.z == pytest.approx(1.0, abs=1e-3)
        h.send('mocap/pose', cv.pose_msg(t0 + 5 * dt, (0.1, 0.2, 1.0), (0, 0, 0, 1)))
        assert h.spin_until(lambda: h.diagnostics().get('rejected.mocap/pose.frame_id') == '1')
    finally:
        h.close()

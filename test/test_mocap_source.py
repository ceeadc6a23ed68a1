"""``mocap_source`` on libmotioncapture's own ``mock`` backend, and its ROS-free frame rules."""
import math
import signal
import subprocess
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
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


def test_optitrack_takes_an_ip_address_not_a_name():
    """The optitrack client parses its host with make_address: a name would fail in native
    code as 'Invalid argument'; refused up front, naming the host and what it must be."""
    from aerial_manipulator.nodes.mocap_source_node import check_hostname
    check_hostname('127.0.0.1', 'optitrack')
    for bad in ('localhost', '127.0.0.1:1510'):
        with pytest.raises(ConfigError, match=f"hostname '{bad}': the optitrack client takes"):
            check_hostname(bad, 'optitrack')
    check_hostname('localhost', 'vicon')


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


def _moving(n):
    """Frame n of a body that moves and turns: every field differs from frame to frame."""
    yaw = 0.02 * n
    return ((0.5 + 0.001 * n, -0.25 - 0.0005 * n, 1.0 + 0.0002 * n),
            (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def _optitrack(rate_hz=100.0):
    """The simulated OptiTrack system: cf1 moving, cf2 fixed and occluded in odd frames."""
    from natnet_server import Body, NatNetServer
    return NatNetServer([Body('cf1', 1, _moving),
                         Body('cf2', 2, lambda n: None if n % 2 else ((1.0, 2.0, 3.0),
                                                                      (0.0, 0.0, S, S)))],
                        rate_hz=rate_hz)


def _sent_frame(server, x):
    """The frame the server sent whose cf1 x was ``x`` (frame numbers are 0.001 m apart)."""
    frames = {n: poses for n, poses in server.sent}
    return frames[round((x - 0.5) / 0.001)]


def test_libmotioncapture_optitrack_client_decodes_the_simulated_system_exactly():
    """libmotioncapture's own NatNet client (in MocapStream's child process) against the
    NatNet 4.1 server: every decoded frame equals, float32 for float32, the frame that was
    sent (quaternion reordered w, x, y, z); a body streamed as untracked is left out."""
    from aerial_manipulator.lab.mocap_stream import MocapStream
    server = _optitrack().start()
    frames = []
    stream = MocapStream('optitrack', {'hostname': '127.0.0.1', 'port_command': str(server.port)},
                         lambda stamp, bodies: frames.append(bodies), connect_timeout_s=10.0,
                         backoff=Backoff(0.1, 0.2)).start()
    try:
        assert stream.wait_first(11.0) == ''
        end = time.monotonic() + 10.0
        while len(frames) < 30 and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        stream.stop()
        server.stop()
    assert len(frames) >= 30, (len(frames), stream.status)
    for bodies in frames:
        (p, q_wxyz) = bodies['cf1']
        sent = _sent_frame(server, p[0])
        assert p == sent['cf1'][0] and q_wxyz == (sent['cf1'][1][3], *sent['cf1'][1][:3])
        assert set(bodies) == set(sent)            # cf2 only in the frames it was tracked in
        if 'cf2' in bodies:
            assert bodies['cf2'] == ((1.0, 2.0, 3.0), (np.float32(S), 0.0, 0.0, np.float32(S)))
    assert sum('cf2' in b for b in frames) >= 0.3 * len(frames)


def _diagnostics(probe, seen):
    def on_diag(msg):
        for st in msg.status:
            if st.name.endswith('mocap_source'):
                seen.update({kv.key: kv.value for kv in st.values})
                seen['level'], seen['message'] = st.level, st.message
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, DIAGNOSTICS_QOS)


def test_poses_flow_again_after_the_system_goes_away_and_comes_back(ros_context):
    """mocap_source on the simulated OptiTrack: poses flow; the system is stopped → /diagnostics
    says lost (WARN, the reason), a reconnect against the absent system fails, the node keeps
    running and publishes nothing; the system is back on the same port → the node reconnects
    by itself, poses flow again and are the ones sent, the warning clears."""
    server = _optitrack().start()
    proc = _start('type:=optitrack', 'hostname:=127.0.0.1', f'options:=port_command={server.port}',
                  'bodies:=cf1', 'frame_timeout_s:=0.3', 'connect_timeout_s:=1.5',
                  'reconnect_backoff_s:=0.1', 'reconnect_backoff_max_s:=0.4',
                  'diagnostics_period_s:=0.2')
    probe = _Probe(ros_context)
    poses, seen = [], {}
    try:
        probe.node.create_subscription(PoseStamped, '/cf1/mocap/pose', poses.append, SENSOR_QOS)
        _diagnostics(probe, seen)
        assert probe.spin_until(lambda: len(poses) >= 20, 20.0), (proc.poll(), seen)
        server.stop()
        down = probe.spin_until(lambda: int(seen.get('value.mocap.failed_attempts', 0)) >= 1
                                and seen.get('value.mocap.state') == 'disconnected', 10.0)
        n_down, diag_down = len(poses), dict(seen)
        probe.spin_until(lambda: False, 0.3)
        quiet = len(poses) - n_down
        alive = proc.poll() is None
        server.start()
        n_back = len(poses)
        back = probe.spin_until(lambda: len(poses) >= n_back + 20
                                and seen.get('value.mocap.state') == 'connected'
                                and seen.get('level') == DiagnosticStatus.OK, 10.0)
    finally:
        probe.close()
        server.stop()
        code, err = _stop(proc)
    assert down and alive, (diag_down, err[-2000:])
    assert diag_down['level'] == DiagnosticStatus.WARN, diag_down
    assert 'mocap connect failed (no connection within' in diag_down['message'], diag_down
    assert int(diag_down['event.mocap_lost']) == 1 and int(diag_down['value.mocap.losses']) == 1
    assert quiet == 0, quiet
    assert back, (seen, err[-2000:])
    assert seen['value.mocap.connects'] == '2' and seen['value.mocap.losses'] == '1', seen
    for msg in poses[n_back:]:
        p, o = msg.pose.position, msg.pose.orientation
        (x, y, z), (qx, qy, qz, qw) = _sent_frame(server, p.x)['cf1']
        assert (p.x, p.y, p.z) == (x, y, z) and msg.header.frame_id == 'world'
        np.testing.assert_allclose((o.x, o.y, o.z, o.w), (qx, qy, qz, qw), atol=1e-7)
    assert code == 0 and 'Traceback' not in err, err[-2000:]
    assert err.count('mocap connection lost') == 1, err[-2000:]

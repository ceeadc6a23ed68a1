"""bridge_node (cflib) ↔ the virtual Crazyflie: topics, flight, link loss, stale torque.

The bridge always runs as its own process (its console script, as ``ros2 run`` would start
it); the virtual Crazyflie runs either as a process too or in-process so the test can pause
its link and look at the simulated vehicle. Every ROS participant is on the test's domain.
"""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState, Imu
from std_srvs.srv import SetBool

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.crazyflie.bridge_logic import (AugmentationMixer, ImuAssembler,
                                                       SentFeedforward, SetpointGuard,
                                                       VehicleClock)
from aerial_manipulator.errors import ConfigError
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.nodes.mocap_node import MocapNode
from aerial_manipulator.nodes.virtual_crazyflie_node import VirtualCrazyflieNode
from aerial_manipulator.sim.failsafe import FailsafeParams
from aerial_manipulator.harness.procs import ProcessError, ProcessGroup, wait_until


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Probe:
    """A listening/publishing node on its own executor (plus optional in-process nodes)."""

    def __init__(self, ctx, nodes=(), namespace: str = '') -> None:
        self.node = rclpy.create_node('probe', context=ctx, namespace=namespace)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.nodes = [self.node, *nodes]
        for n in self.nodes:
            self.ex.add_node(n)
        self.got: dict[str, list] = {}

    def listen(self, msg_type, topic: str, qos=SENSOR_QOS) -> None:
        self.got[topic] = []
        self.node.create_subscription(msg_type, topic, self.got[topic].append, qos)

    def spin(self, dt: float) -> None:
        self.ex.spin_once(timeout_sec=dt)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin(0.01)

    def diagnostics(self, name: str) -> dict[str, str]:
        for msg in reversed(self.got.get('/diagnostics', [])):
            for st in msg.status:
                if st.name.endswith(name):
                    return {kv.key: kv.value for kv in st.values} | {'_message': st.message}
        return {}

    def close(self) -> None:
        for n in reversed(self.nodes):
            n.destroy_node()


def test_mixer_drops_a_stale_torque_and_the_guard_a_lost_pose_feed():
    mixer = AugmentationMixer(torque_timeout_s=0.1)
    mixer.set_torque('feedforward', 1.0, (0.0, 0.02, 0.0))
    mixer.set_torque('l1', 1.05, (0.0, -0.005, 0.001))
    np.testing.assert_allclose(mixer.command(1.09).torque_nm, (0.0, 0.015, 0.001))
    np.testing.assert_allclose(mixer.command(1.12).torque_nm, (0.0, -0.005, 0.001))  # ff stale
    cmd = mixer.command(1.2)
    assert cmd.torque_nm == (0.0, 0.0, 0.0) and cmd.torque_valid and not cmd.servos_valid
    assert mixer.stale_drops == 2 and cmd.seq == 3
    guard = SetpointGuard(odom_timeout_s=0.3, failsafe=FailsafeParams(
        hold_s=1.0, land_rate_m_s=0.5, touchdown_confirm_s=0.2))
    assert not guard.set_target((0.0, 0.0, 0.5), 0.0, 0.0)      # no odom yet: refused
    guard.odom(0.0)
    assert guard.set_target((0.0, 0.0, 0.5), 0.0, 0.1)
    est, still = (0.1, 0.0, 0.45), (0.0, 0.0, 0.0)
    assert guard.due(0.2, est, still) == (0.0, 0.0, 0.5, 0.0) and guard.state(0.2) == 'nominal'
    assert guard.due(0.9, est, still) == (0.0, 0.0, 0.5, 0.0)   # odom lost: target held
    assert guard.state(0.9) == 'holding'
    x, y, z, _ = guard.due(1.5, est, still)                      # 1 s after the last odom:
    assert (x, y, z) == (0.1, 0.0, 0.45) and guard.state(1.5) == 'landing'   # from the estimate
    assert guard.due(2.1, est, (0.0, 0.0, -0.5))[2] == pytest.approx(0.45 - 0.5 * 0.6)
    guard.odom(2.2)                                               # the feed returns: latched
    assert not guard.set_target((0.0, 0.0, 1.0), 0.0, 2.25) and guard.state(2.25) == 'landing'
    assert guard.due(2.3, est, still) is not None                 # stalled: not yet confirmed
    assert guard.due(2.55, est, still) is None and guard.state(2.55) == 'landed'  # disarm
    assert guard.landings == 1
    guard.odom(2.55)
    guard.rearm()                                                 # the operator re-arms
    assert guard.state(2.6) == 'idle' and guard.set_target((0.0, 0.0, 0.5), 0.0, 2.6)
    with pytest.raises(ConfigError, match='hold_s'):
        SetpointGuard(odom_timeout_s=0.3, failsafe=FailsafeParams(hold_s=0.2))


def test_mixer_says_when_the_last_source_of_a_vehicle_tick_has_arrived():
    """The second torque of one tick completes it (a packet goes up at once, not a tick
    later); a source gone stale no longer holds the others back; a tick completes once."""
    mixer = AugmentationMixer(torque_timeout_s=0.1)
    ms = 1_000_000
    assert mixer.set_torque('feedforward', 0.990, (0, 0.01, 0), 0)   # the only source yet
    assert not mixer.set_torque('l1', 0.992, (0, 0.02, 0), 0)        # tick 0: done already
    assert not mixer.set_torque('feedforward', 1.000, (0, 0.01, 0), 10 * ms)  # l1 not yet in
    assert mixer.set_torque('l1', 1.002, (0, 0.02, 0), 10 * ms)       # both of tick 10 ms
    np.testing.assert_allclose(mixer.command(1.002).torque_nm, (0, 0.03, 0))
    assert not mixer.set_torque('l1', 1.003, (0, 0.02, 0), 10 * ms)   # a repeat: done already
    assert not mixer.set_torque('l1', 1.010, (0, 0.03, 0), 20 * ms)   # the ff of 20 ms is due
    assert mixer.set_torque('feedforward', 1.012, (0, 0.01, 0), 20 * ms)
    assert not mixer.set_torque('feedforward', 1.013, (0, 0.01, 0), 10 * ms)  # an older tick
    # l1 silent for longer than the timeout: the feedforward alone completes its ticks
    assert mixer.set_torque('feedforward', 1.2, (0, 0.01, 0), 30 * ms)
    assert not mixer.set_torque('feedforward', 1.21, (0, 0.01, 0))   # unstamped: the gate's


def test_sent_feedforward_by_seq_wraps_and_forgets_old_packets():
    sent = SentFeedforward(keep=4)
    for seq in (0xFFFE, 0xFFFF, 0, 1):                  # the 16-bit seq wraps
        sent.sent(seq, (0.0, seq * 1e-6, 0.0))
    assert sent.applied(0xFFFF)[1] == pytest.approx(0xFFFF * 1e-6)
    assert sent.applied(1)[1] == pytest.approx(1e-6)
    sent.sent(2, (0.0, 0.5, 0.0))                       # keep = 4: 0xFFFE is forgotten
    assert not sent.applied(0xFFFE).any() and sent.applied(2)[1] == 0.5
    assert not sent.applied(77).any()                    # never sent: zero
    with pytest.raises(ConfigError, match='keep'):
        SentFeedforward(keep=0)


def test_vehicle_clock_gives_one_stamp_per_vehicle_tick():
    clock = VehicleClock(period_ms=10)
    ms = 1_000_000
    # blocks of one tick (vehicle 1004, 1005 and 1008 ms), received 3, 9 and 5 ms later:
    # one stamp on the grid of the first sample's phase (4 ms), offset the least delay
    a = clock.stamp_ns(1004, 5_004 * ms + 3 * ms)
    b = clock.stamp_ns(1005, 5_004 * ms + 9 * ms)
    c = clock.stamp_ns(1008, 5_008 * ms + 5 * ms)
    assert a == b == c == 5_007 * ms
    late = clock.stamp_ns(1014, 5_014 * ms + 40 * ms)     # a delayed packet keeps its tick
    assert late - a == 10 * ms
    # 24-bit wrap of the vehicle's millisecond counter
    clock.reset()
    top = (1 << 24) * ms
    before = clock.stamp_ns((1 << 24) - 10, top - 8 * ms)
    after = clock.stamp_ns(0, top + 2 * ms)
    assert after - before == 10 * ms


def test_imu_pairs_the_gyro_with_the_attitude_of_its_own_tick():
    """The firmware sends one tick's blocks in a changing order: whichever part comes last,
    the sample carries that tick's attitude and accelerometer, stamped as the gyro."""
    imu = ImuAssembler()
    q = lambda k: (0.0, 0.01 * k, 0.0, 1.0)         # noqa: E731  (x, y, z, w) of tick k
    assert imu.add('quat', 0, q(0)) == [] and imu.add('gyro', 0, (0.0, 0, 0)) == []
    assert [s[0] for s in imu.add('acc', 0, (0, 0, 9.0))] == [0]
    # tick 1, the gyro's block first (gyro, acc), the attitude's block after it: not due
    # before the attitude of tick 1 (publishing on the gyro would carry tick 0's)
    assert imu.add('gyro', 10, (1.0, 0, 0)) == [] and imu.add('acc', 10, (0, 0, 9.1)) == []
    (stamp, quat, gyro, acc), = imu.add('quat', 10, q(1))
    assert stamp == 10 and quat[1] == 0.01 and gyro[0] == 1.0 and acc[2] == 9.1
    # tick 2, the attitude's block first: due on the accelerometer, the last part
    assert imu.add('quat', 20, q(2)) == [] and imu.add('gyro', 20, (2.0, 0, 0)) == []
    (stamp, quat, gyro, acc), = imu.add('acc', 20, (0, 0, 9.2))
    assert stamp == 20 and quat[1] == 0.02 and acc[2] == 9.2
    # tick 3's attitude never comes: released with the parts at hand on tick 4's gyro
    imu.add('gyro', 30, (3.0, 0, 0))
    assert imu.add('acc', 30, (0, 0, 9.3)) == []
    (stamp, quat, gyro, acc), = imu.add('gyro', 40, (4.0, 0, 0))
    assert (stamp, quat[1], gyro[0], imu.held) == (30, 0.02, 3.0, 1)
    # an attitude stamped on the next tick (its block sampled late) releases the sample
    assert imu.add('acc', 40, (0, 0, 9.4)) == []
    (stamp, quat, _, _), = imu.add('quat', 50, q(5))
    assert stamp == 40 and quat[1] == 0.05
    with pytest.raises(ConfigError, match='imu part'):
        imu.add('mag', 50, (0, 0, 0))


def test_vehicle_topics_appear_and_carry_data(ros_context, tmp_path):
    port, ns = _free_udp_port(), '/cf1'
    probe = Probe(ros_context, namespace=ns)
    for msg_type, topic in ((Imu, 'imu'), (WrenchStamped, 'control/moment'),
                            (PoseStamped, 'mocap/pose')):
        probe.listen(msg_type, topic)
    for topic in ('control/attitude_reference', 'control/rate_integral',
                  'control/attitude_integral'):
        probe.listen(Vector3Stamped, topic, COMMAND_QOS)
    probe.listen(BatteryState, 'battery', COMMAND_QOS)
    probe.listen(DiagnosticArray, '/diagnostics', COMMAND_QOS)
    with ProcessGroup(tmp_path / 'logs') as group:
        group.start('virtual_crazyflie', namespace=ns, params={'port': port})
        group.start('bridge_node', namespace=ns, params={
            'uri': f'udp://127.0.0.1:{port}', 'toc_cache_dir': str(tmp_path / 'toc')})
        try:
            wait_until(lambda: all(len(v) >= 3 for v in probe.got.values()), spin=probe.spin,
                       timeout_s=30.0, what='every vehicle topic', group=group)
            wait_until(lambda: probe.diagnostics('bridge_node').get('value.link.state')
                       == 'connected', spin=probe.spin, timeout_s=5.0, what='diagnostics')
            services = dict(probe.node.get_service_names_and_types())
            assert services.get(f'{ns}/arm') == ['std_srvs/srv/SetBool']
            assert services.get(f'{ns}/emergency_stop') == ['std_srvs/srv/Trigger']
        finally:
            probe.close()
    imu = probe.got['imu'][-1]
    # landed and level: specific force ≈ +g along body z, attitude ≈ identity
    assert imu.linear_acceleration.z == pytest.approx(9.81, abs=0.3)
    assert imu.orientation.w == pytest.approx(1.0, abs=1e-3)
    assert imu.header.frame_id == 'base_link'
    assert probe.got['battery'][-1].voltage == pytest.approx(11.1, abs=1e-3)
    assert probe.got['control/moment'][-1].wrench.force.z == 0.0        # disarmed: no thrust
    assert probe.got['mocap/pose'][-1].pose.position.z == pytest.approx(0.05, abs=0.01)


@pytest.fixture
def flight(ros_context, tmp_path):
    """In-process virtual Crazyflie + mocap_node, the bridge as a process, vehicle flying.

    The simulator runs at half real time: on a shared 2-core machine that keeps it, and the
    vehicle's supervisor timeouts, clear of scheduling stalls; the link (and the bridge's
    timeouts, on its wall clock) are unchanged.
    """
    vcf = VirtualCrazyflieNode(context=ros_context, parameter_overrides=[
        Parameter('port', value=0), Parameter('real_time_factor', value=0.5)])
    probe = Probe(ros_context, nodes=[vcf, MocapNode(context=ros_context)])
    probe.listen(Imu, 'imu')
    probe.listen(DiagnosticArray, '/diagnostics', COMMAND_QOS)
    try:
        with ProcessGroup(tmp_path / 'logs') as group:
            group.start('bridge_node', params={
                'uri': vcf.vcf.uri, 'toc_cache_dir': str(tmp_path / 'toc'),
                'torque_timeout_s': 0.3})
            _take_off(probe, vcf, group)
            yield probe, vcf, group
    finally:
        probe.close()


def _take_off(probe, vcf, group) -> None:
    arm = probe.node.create_client(SetBool, 'arm')
    wait_until(lambda: arm.service_is_ready(), spin=probe.spin, timeout_s=30.0,
               what='the arm service', group=group)
    future = arm.call_async(SetBool.Request(data=True))
    wait_until(future.done, spin=probe.spin, timeout_s=15.0, what='arming', group=group)
    assert future.result().success
    cmd = probe.node.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
    truth = vcf.backend.sim.ground_truth
    wait_until(lambda: cmd.get_subscription_count() > 0, spin=probe.spin, timeout_s=10.0,
               what='the bridge subscribing cmd/pose')
    last = [0.0]

    def climbing() -> bool:                 # a ground station repeats its target (a target
        if time.monotonic() - last[0] > 0.2:   # sent before odom is fresh is dropped)
            last[0] = time.monotonic()
            cmd.publish(convert.pose_msg(vcf.now_ns(), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
        return truth().position[2] > 0.4

    # The tests start from a settled hover: gone dark mid-climb (0.4 m/s at 0.4 m), the
    # vehicle overshot to 0.7 m on dead reckoning and the failsafe's floor timer disarmed it
    # 0.1-0.2 m up in 2 of 6 runs.
    def hovering() -> bool:
        g = truth()
        return abs(g.position[2] - 0.5) < 0.03 and abs(g.velocity[2]) < 0.05

    try:
        wait_until(climbing, spin=probe.spin, timeout_s=20.0, what='take-off', group=group)
        wait_until(hovering, spin=probe.spin, timeout_s=20.0, what='a settled hover',
                   group=group)
    except ProcessError as exc:
        raise ProcessError(f'{exc}: vehicle {vcf.backend.sim.firmware.state} at '
                           f'{truth().position}, {vcf.vcf.services.counts}; bridge '
                           f'{probe.diagnostics("bridge_node")}') from None


def test_link_pause_mid_flight_reconnects_and_resumes(flight):
    probe, vcf, group = flight
    backend, fw = vcf.backend, vcf.backend.sim.firmware
    n_before = len(probe.got['imu'])
    arrivals = []                                      # (sim time, firmware state) per setpoint
    forward = backend.setpoint
    backend.setpoint = lambda sp: (arrivals.append((backend.time_s(), fw.state)), forward(sp))
    vcf.vcf.pause(1.0)
    t_pause = backend.time_s()
    probe.spin_for(0.3)
    during = len(probe.got['imu'])
    wait_until(lambda: int(probe.diagnostics('bridge_node').get('value.link.connects', 0)) >= 2,
               spin=probe.spin, timeout_s=10.0, what='the bridge reconnecting', group=group)
    n_back = len(probe.got['imu'])
    wait_until(lambda: len(probe.got['imu']) - n_back >= 100, spin=probe.spin, timeout_s=10.0,
               what='imu after the reconnect', group=group)
    # setpoints flow again and the vehicle (levelling, if the outage outlasted its 0.5 s
    # supervisor timeout) is flying again
    try:
        wait_until(lambda: sum(t > t_pause for t, _ in arrivals) >= 10 and fw.state == 'flying',
                   spin=probe.spin, timeout_s=10.0, what='setpoints after the reconnect')
    except ProcessError as exc:
        raise ProcessError(f'{exc}: {fw.state}, {arrivals[-3:]}, {t_pause}, '
                           f'{probe.diagnostics("bridge_node")}') from None
    backend.setpoint = forward
    diag = probe.diagnostics('bridge_node')
    assert int(diag['value.link.losses']) == 1 and int(diag['event.link_lost']) == 1
    assert during - n_before < 40                    # the stream stopped during the pause
    stamps = [convert.stamp_to_ns(m.header.stamp) for m in probe.got['imu'][n_before:]]
    assert np.all(np.diff(stamps) > 0)               # one stream, never backwards
    assert 'timeout' not in {state for _, state in arrivals}    # motors never went off
    assert backend.sim.ground_truth().position[2] > 0.3


def test_a_stale_torque_command_goes_to_zero_within_its_timeout(flight):
    probe, vcf, _ = flight
    backend, seen = vcf.backend, []
    forward = backend.app_packet

    def record(data: bytes):
        seen.append((time.monotonic(), ap.decode_command(data).torque_nm[1]))
        return forward(data)

    backend.app_packet = record                       # look at what reaches the vehicle app
    pub = probe.node.create_publisher(WrenchStamped, 'control/feedforward', COMMAND_QOS)
    wait_until(lambda: pub.get_subscription_count() > 0, spin=probe.spin, timeout_s=5.0,
               what='the bridge subscribing control/feedforward')
    probe.spin_for(0.2)
    pub.publish(convert.wrench_msg(vcf.now_ns(), (0.0, 0.0, 0.0), (0.0, 0.01, 0.0)))
    probe.spin_for(1.0)
    backend.app_packet = forward
    on = [t for t, tau in seen if tau != 0.0]
    assert on, 'the torque never reached the vehicle'
    assert all(tau == pytest.approx(0.01, rel=1e-3) for t, tau in seen if tau != 0.0)
    # held (re-sent by the 50 Hz heartbeat) while fresh, then dropped: the last non-zero
    # packet left the bridge no later than its 0.3 s timeout after the message (the bound
    # allows for delivery jitter on a loaded machine; wall clock, as the bridge's own)
    assert len(on) >= 3
    assert on[-1] - on[0] <= 0.3 + 0.15
    after = [tau for t, tau in seen if t > on[-1]]
    assert len(after) > 10 and not any(after)        # zero from then on, still sent


def test_lost_odom_holds_then_lands_under_control_and_disarms(flight):
    """Vicon dark mid-hover (0.5 m): the bridge holds the target 1 s after the last odom,
    then descends at 0.3 m/s from the vehicle's own estimate; the vehicle reaches the floor
    with |v_z| < 1 m/s all the way down (a free fall from 0.5 m lands at 3.1 m/s) and the
    bridge disarms it; poses coming back and a new cmd/pose do not fly it again."""
    probe, vcf, group = flight
    backend = vcf.backend
    fw = backend.sim.firmware
    down: list[tuple[float, float, float]] = []       # truth (t, z, v_z) once the feed is gone
    publish_truth = backend._on_truth
    backend._on_truth = lambda g: (down.append((g.stamp, g.position[2], g.velocity[2])),
                                   publish_truth(g))
    setpoints: list[tuple[float, float]] = []         # (wall s, z) as the vehicle takes them
    take_setpoint = backend.setpoint

    def record_setpoint(sp) -> None:
        if sp.kind == 'position':
            setpoints.append((time.monotonic(), sp.values[2]))
        take_setpoint(sp)
    backend.setpoint = record_setpoint
    publish_mocap = backend._on_mocap
    backend._on_mocap = None                           # the room's Vicon goes dark
    t_dark = time.monotonic()
    counts = vcf.vcf.services.counts
    diag = lambda: probe.diagnostics('bridge_node')  # noqa: E731
    wait_until(lambda: diag().get('event.failsafe_landing') == '1', spin=probe.spin,
               timeout_s=15.0, what='the failsafe landing', group=group)
    sent = counts['setpoint_position']
    try:
        wait_until(lambda: fw.state == 'disarmed', spin=probe.spin, timeout_s=30.0,
                   what='touchdown and disarm', group=group)
    except ProcessError as exc:
        raise ProcessError(f'{exc}: {fw.state}, z {backend.sim.ground_truth().position}, '
                           f'{diag()}') from None
    assert counts['setpoint_position'] > sent          # the descent was flown on setpoints
    # held: the first setpoint below the target left ≈ 1 s after the last odom (wall time,
    # the bridge's clock; the vehicle's sim runs at half speed, so its time would say 0.5 s)
    descent = [t for t, z in setpoints if t > t_dark and z < 0.5 - 0.01]
    assert descent and descent[0] - t_dark > 0.7, (descent[:1], t_dark)
    rows = np.array(down)
    assert rows[-1, 1] < 0.1, rows[-5:]                # on the floor (gear 0.05 m)
    assert np.max(np.abs(rows[:, 2])) < 1.0            # no free fall at any time
    wait_until(lambda: diag().get('value.failsafe.state') == 'landed', spin=probe.spin,
               timeout_s=5.0, what='diagnostics saying landed', group=group)
    backend._on_mocap = publish_mocap                  # poses are back, an operator target:
    cmd = probe.node.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
    wait_until(lambda: cmd.get_subscription_count() > 0, spin=probe.spin, timeout_s=10.0,
               what='the bridge subscribing cmd/pose', group=group)
    sent = counts['setpoint_position']
    for _ in range(5):
        cmd.publish(convert.pose_msg(vcf.now_ns(), (0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
        probe.spin_for(0.2)
    # the refusals show in the bridge's next diagnostics (1 Hz)
    wait_until(lambda: int(diag().get('event.cmd_pose_refused', 0)) >= 1, spin=probe.spin,
               timeout_s=5.0, what='the bridge counting the refused targets', group=group)
    assert counts['setpoint_position'] == sent         # latched until re-armed
    assert fw.state == 'disarmed'
    print(f'failsafe: max |v_z| {np.max(np.abs(rows[:, 2])):.2f} m/s, '
          f'descent {descent[0] - t_dark:.2f} s (wall) after dark')

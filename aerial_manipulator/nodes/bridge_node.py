"""``bridge_node``: the real vehicle (or a virtual Crazyflie) through cflib.

Link: ``uri`` (``radio://0/80/2M/E7E7E7E7E7``, ``usb://0``, ``udp://127.0.0.1:19850``), TOC
cache in ``toc_cache_dir``, log blocks of :func:`aerial_manipulator.crazyflie.log_plan.
bridge_plan` (≤ 26 B, ≥ 10 ms each). cflib's callbacks only queue; a guard condition wakes
this node's executor, which drains the queues on its own thread.

Publishes from the logs, stamped with the vehicle's sample time mapped to the node clock
(:class:`~aerial_manipulator.crazyflie.bridge_logic.VehicleClock`: one stamp for every
topic of one vehicle tick, as the stamp matchers of the graph need): ``imu`` (best-effort;
one per vehicle tick, once its gyro, accelerometer and attitude are all in:
:class:`~aerial_manipulator.crazyflie.bridge_logic.ImuAssembler`),
``control/moment`` (force.z thrust N, torque N·m, augmentation included),
``control/feedforward_applied`` (torque N·m: the feedforward part of the app packet in force
in that tick's moment, from the logged ``amctl.seq``; see
:mod:`~aerial_manipulator.crazyflie.log_plan`), ``control/attitude_reference``,
``control/rate_integral`` (x_I1), ``control/attitude_integral`` (x_I2) — these two only with
``controller: pi``, the vehicle's baseline (no other controller owns them) —, ``battery``,
``arm/command_applied`` (JointState joint1, joint2, rad: the angles the app drives the servos
to, from its logged pulses ``amapp.s1Us/s2Us`` through ``servo_pwm``, at ``servo_rate_hz``;
the servos have no position feedback, so this is what shows a servo command arrived and was
not clamped); ``/diagnostics`` (link state, reconnects, log rates, app-channel RTT).

Sends: ``odom`` → extpose, at most ``extpose_rate_hz``; the latest ``cmd/pose`` → position
setpoint at ``setpoint_rate_hz``; ``control/feedforward`` + ``control/l1`` (torque) and
``arm/command`` (joint1, joint2) → one app-channel packet
(:mod:`aerial_manipulator.crazyflie.appchannel_packet`) per control output received (at most
``app_max_rate_hz``), one more when the last fresh source of a vehicle sample arrives (the
feedforward and L1 of one tick go up together, the second not held a tick by the gate the
first closed: :meth:`~aerial_manipulator.crazyflie.bridge_logic.AugmentationMixer.
set_torque`), and at ``app_rate_hz`` in between. Services ``arm`` (SetBool, through the
supervisor) and ``emergency_stop`` (Trigger) exist only while the link is up.

Safety: a torque source older than ``torque_timeout_s`` counts as zero. A ``cmd/pose`` is
taken only while ``odom`` is fresh (no older than ``odom_timeout_s``; an odom whose position
σ exceeds ``odom_max_position_std_m`` — a held pose during a mocap dropout — does not count).
Lost ``odom`` → the failsafe of :class:`~aerial_manipulator.crazyflie.bridge_logic.
SetpointGuard` (:class:`~aerial_manipulator.sim.failsafe.MocapFailsafe`): the target is held
until ``odom_loss_hold_s`` after the last odom, then a descent at ``odom_loss_land_rate_m_s``
from the vehicle's own estimate (log ``stateEstimate.x/y/z/vz``), latched — returning poses do
not resume the mission, and ``cmd/pose`` is refused until the ``arm`` service arms again;
touchdown (the estimated descent stalled for ``odom_loss_touchdown_s``) → setpoints stop and
the bridge disarms through the supervisor. (Stopping the setpoints instead would let the
vehicle's supervisor level and then cut the motors 2 s later, in mid-air.) Diagnostics:
``failsafe.state`` (idle, nominal, holding, landing, landed), events ``failsafe_*`` and
``cmd_pose_refused``. First contact (:mod:`~aerial_manipulator.crazyflie.link_status`): a malformed ``uri``
refuses to start (exit 2); a missing Crazyradio, a vehicle that does not answer and a
firmware without this package's app (``amapp.version`` absent or not
:data:`~aerial_manipulator.crazyflie.appchannel_packet.VERSION`) each log one line (what, why,
what to do) when the kind of failure changes, are counted on ``/diagnostics``
(``link.problem``, ``link.failed.<kind>``) and retried with back-off; cflib's stacks stay off
the console. Link loss → reconnect with backoff in the background, diagnostics saying
so; the thrust-lock zero setpoint on the first connect only, and only if the supervisor
answers that the vehicle is not flying (``link.thrust_lock``: the zero setpoint is a thrust
command, it would cut a flying vehicle's motors).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_srvs.srv import SetBool, Trigger

from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.crazyflie.bridge_logic import (AugmentationMixer, ImuAssembler,
                                                       RateGate, SentFeedforward,
                                                       SetpointGuard, VehicleClock,
                                                       vehicle_values)
from aerial_manipulator.crazyflie import link_status
from aerial_manipulator.crazyflie.link import CrazyflieLink
from aerial_manipulator.crazyflie.log_plan import CONTROLLERS, PI_ONLY_GROUPS, bridge_plan
from aerial_manipulator.crazyflie.vehicle_app import servo_angle_rad
from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS, GraphNode, main_for
from aerial_manipulator.runtime.params import NodeParams, param
from aerial_manipulator.sim.failsafe import FailsafeParams

#: ``arm``'s message when the supervisor did not answer the arming request within the link's
#: wait: the datagram or its answer was lost, or the vehicle was late (worth asking again).
NO_ANSWER = 'no answer from the vehicle'
_VECTOR_TOPICS = {'attitude_ref': 'control/attitude_reference',
                  'rate_integral': 'control/rate_integral',
                  'attitude_integral': 'control/attitude_integral'}


@dataclass(frozen=True)
class BridgeParams(NodeParams):
    uri: str = param('udp://127.0.0.1:19850', 'cflib URI: radio://…, usb://… or udp://…',
                     read_only=True)
    toc_cache_dir: str = param('', "cflib TOC cache directory; '' = ~/.cache/aerial_manipulator"
                               '/cf_toc.', read_only=True)
    log_rate_hz: float = param(100.0, 'Rate of the fast log blocks, Hz (≥ 10 ms period).',
                               lo=1.0, hi=100.0, read_only=True)
    battery_rate_hz: float = param(2.0, 'Rate of the battery log block, Hz.', lo=0.4, hi=10.0,
                                   read_only=True)
    servo_rate_hz: float = param(10.0, 'Rate of the servo-pulse log block '
                                 '(arm/command_applied), Hz.', lo=0.4, hi=50.0, read_only=True)
    extpose_rate_hz: float = param(100.0, 'Most extpose packets per second from odom, Hz.',
                                   lo=1.0, hi=250.0)
    setpoint_rate_hz: float = param(20.0, 'Position setpoint resend rate, Hz (the vehicle '
                                    'levels without one for 0.5 s).', lo=4.0, hi=100.0)
    app_rate_hz: float = param(50.0, 'App-channel packets per second without new control '
                               'outputs, Hz.', lo=5.0, hi=500.0)
    app_max_rate_hz: float = param(200.0, 'Most app-channel packets per second sent on a '
                                   'control output, Hz; the packet that completes a vehicle '
                                   'tick\'s sources goes regardless (at most one per log tick '
                                   'more).',
                                   lo=10.0, hi=1000.0)
    ack_every: int = param(10, 'Ask the vehicle app to ack every n-th packet (RTT in '
                           'diagnostics); 0 = never.', lo=0, hi=10000)
    torque_timeout_s: float = param(0.1, 'A torque command older than this counts as zero, s.',
                                    lo=0.005, hi=5.0)
    odom_timeout_s: float = param(0.3, 'odom older than this is lost: the target is held, '
                                  'then the failsafe lands; a cmd/pose without fresh odom is '
                                  'refused, s.', lo=0.02, hi=10.0)
    odom_loss_hold_s: float = param(1.0, 'After the last odom, hold the target this long, then '
                                    'land (latched until re-armed), s; > odom_timeout_s.',
                                    lo=0.05, hi=10.0)
    odom_loss_land_rate_m_s: float = param(0.3, 'Failsafe landing descent from the vehicle\'s '
                                           'own estimate, m/s.', lo=0.05, hi=1.0)
    odom_loss_touchdown_s: float = param(0.5, 'Failsafe touchdown: the estimated descent '
                                         'stalled this long, then disarm, s.', lo=0.05, hi=5.0)
    odom_max_position_std_m: float = param(
        0.02, 'odom whose position σ (from its covariance) exceeds this is not a measurement '
        '(e.g. a held pose during a mocap dropout): not sent, not fresh, m.', lo=1e-4, hi=10.0)
    controller: str = param('pi', "The vehicle's baseline controller: pi | geometric (then "
                            'the PI integrators are neither logged nor published).',
                            choices=CONTROLLERS, read_only=True)
    link_timeout_s: float = param(0.5, 'Silence on the link that counts as lost, s (wall).',
                                  lo=0.1, hi=10.0, read_only=True)
    reconnect_backoff_s: float = param(0.2, 'First reconnect delay, doubled up to 2 s, s.',
                                       lo=0.01, hi=2.0, read_only=True)

    def check(self) -> str | None:
        if self.app_max_rate_hz < self.app_rate_hz:
            return 'app_max_rate_hz must be >= app_rate_hz'
        if self.odom_loss_hold_s <= self.odom_timeout_s:
            return 'odom_loss_hold_s must be > odom_timeout_s'
        return None


class BridgeNode(GraphNode):
    """cflib ↔ ROS for one vehicle (see module docstring)."""

    PARAMS = BridgeParams

    def __init__(self, *, context=None, name: str = 'bridge_node', **kw) -> None:
        super().__init__(name, context=context, **kw)
        prm = self.params
        self.first_contact = self._first_contact(prm.uri)
        self.mixer = AugmentationMixer(torque_timeout_s=prm.torque_timeout_s)
        self.guard = SetpointGuard(odom_timeout_s=prm.odom_timeout_s, failsafe=FailsafeParams(
            hold_s=prm.odom_loss_hold_s, land_rate_m_s=prm.odom_loss_land_rate_m_s,
            touchdown_confirm_s=prm.odom_loss_touchdown_s))
        self._failsafe_state = 'idle'
        self._extpose_gate = RateGate(prm.extpose_rate_hz)
        self._app_gate = RateGate(prm.app_max_rate_hz)
        self._latest: dict[str, tuple] = {}
        self._imu = ImuAssembler()
        self._last_stamp: dict[str, int] = {}
        self.clock = VehicleClock(period_ms=round(1000.0 / prm.log_rate_hz))
        self._sent_at: dict[int, float] = {}
        self._rtt_ms: list[float] = []
        self._ff_sent = SentFeedforward()
        self._services: list = []
        self._make_publishers()
        self._make_subscriptions()
        self._wake = self.create_guard_condition(self.drain)
        cache = prm.toc_cache_dir or os.path.expanduser('~/.cache/aerial_manipulator/cf_toc')
        self.link = CrazyflieLink(
            prm.uri, bridge_plan(rate_hz=prm.log_rate_hz, battery_rate_hz=prm.battery_rate_hz,
                                 controller=prm.controller, servo_rate_hz=prm.servo_rate_hz),
            cache_dir=cache, link_timeout_s=prm.link_timeout_s,
            backoff_initial_s=prm.reconnect_backoff_s, notify=self._wake.trigger,
            check_vehicle=link_status.app_version_problem)
        self.diag.warning = f'connecting to {prm.uri}'
        self.create_timer(1.0 / prm.setpoint_rate_hz, self.send_setpoint)
        self.create_timer(1.0 / prm.app_rate_hz, self.send_app_heartbeat)
        self.create_timer(0.5, self.update_diagnostics)
        self.link.start()

    @staticmethod
    def _first_contact(uri: str) -> link_status.FirstContact:
        """Refuse a malformed URI; cflib's stacks off the console (:mod:`.link_status`)."""
        problem = link_status.uri_problem(uri)
        if problem:
            raise ConfigError(problem)
        link_status.quiet_cflib()
        return link_status.FirstContact(uri)

    def destroy_node(self) -> None:
        self.link.stop()
        super().destroy_node()

    def _make_publishers(self) -> None:
        self.pub_imu = self.create_publisher(Imu, 'imu', SENSOR_QOS)
        self.pub_moment = self.create_publisher(WrenchStamped, 'control/moment', COMMAND_QOS)
        self.pub_ff_applied = self.create_publisher(WrenchStamped, 'control/feedforward_applied',
                                                    COMMAND_QOS)
        self.pub_vec = {k: self.create_publisher(Vector3Stamped, t, COMMAND_QOS)
                        for k, t in _VECTOR_TOPICS.items()
                        if self.params.controller == 'pi' or k not in PI_ONLY_GROUPS}
        self.pub_battery = self.create_publisher(BatteryState, 'battery', COMMAND_QOS)
        self.pub_servos = self.create_publisher(JointState, 'arm/command_applied', COMMAND_QOS)

    def _make_subscriptions(self) -> None:
        self.subscribe(Odometry, 'odom', self.on_odom, stale_after_s=self.params.odom_timeout_s)
        self.subscribe(PoseStamped, 'cmd/pose', self.on_cmd_pose, qos=COMMAND_QOS)
        self.subscribe(JointState, 'arm/command', self.on_arm_command, qos=COMMAND_QOS)
        for topic, source in (('control/feedforward', 'feedforward'), ('control/l1', 'l1')):
            self.subscribe(WrenchStamped, topic,
                           lambda msg, s=source: self.on_torque(s, msg), qos=COMMAND_QOS)

    # --- inputs -------------------------------------------------------------------------
    def on_odom(self, msg: Odometry) -> None:
        pose = convert.pose_from_msg(PoseStamped(header=msg.header, pose=msg.pose.pose))
        var = max(msg.pose.covariance[0], msg.pose.covariance[7], msg.pose.covariance[14])
        if var > self.params.odom_max_position_std_m ** 2:   # 0 = not given: accepted
            self.diag.event('odom_too_uncertain')
            return
        t = self.now_ns() * 1e-9
        self.guard.odom(t)
        if self._extpose_gate.ready(t):
            self.link.send_extpose(pose.position, pose.quaternion)

    def on_cmd_pose(self, msg: PoseStamped) -> None:
        pose = convert.pose_from_msg(msg)
        previous = self.guard.target
        if not self.guard.set_target(pose.position, quat_to_euler_zyx(pose.quaternion)[2],
                                     self.now_ns() * 1e-9):
            self.diag.event('cmd_pose_refused')
            self.warn('cmd/pose refused: ' + ('failsafe landing latched, re-arm first'
                                              if self.guard.latched else 'odom is not fresh'))
        elif self.guard.target != previous:         # a new target goes out at once
            self.send_setpoint()

    def on_arm_command(self, msg: JointState) -> None:
        self.mixer.set_servos(convert.joint_state_from_msg(msg).position)

    def on_torque(self, source: str, msg: WrenchStamped) -> None:
        w = convert.wrench_from_msg(msg)
        completes = self.mixer.set_torque(source, self.now_ns() * 1e-9, w.torque, w.stamp_ns)
        if self._app_gate.ready(self.now_ns() * 1e-9) or completes:
            self.send_app_packet()

    # --- outputs to the vehicle ---------------------------------------------------------
    def send_setpoint(self) -> None:
        t = self.now_ns() * 1e-9
        est = self._latest.get('estimate')
        target = self.guard.due(t, None if est is None else est[:3],
                                None if est is None else (0.0, 0.0, est[3]))
        self._on_failsafe_state(self.guard.state(t), est is None)
        if target is not None:
            x, y, z, yaw = target
            self.link.send_position_setpoint(x, y, z, yaw * 57.29577951308232)
        elif self._failsafe_state == 'landed' and self.link.arm_reply != (True, False):
            self.link.request_arming_nowait(False)  # until the supervisor says disarmed

    def _on_failsafe_state(self, state: str, no_estimate: bool) -> None:
        if state == self._failsafe_state:
            return
        self._failsafe_state = state
        if state in ('holding', 'landing', 'landed'):
            self.diag.event(f'failsafe_{state}')
        if state == 'landing' and no_estimate:
            self.diag.event('failsafe_landing_without_estimate')
        self.diag.warning = {
            'holding': 'odom lost: holding the target',
            'landing': 'odom lost: failsafe landing from the vehicle estimate (latched)',
            'landed': 'odom lost: failsafe touchdown, disarming; re-arm to fly again',
        }.get(state, '' if self.link.connected else self.diag.warning)
        if state in ('landing', 'landed'):
            self.warn(self.diag.warning)

    def send_app_heartbeat(self) -> None:
        if self._app_gate.ready(self.now_ns() * 1e-9):
            self.send_app_packet()

    def send_app_packet(self) -> None:
        n = self.params.ack_every
        t = self.now_ns() * 1e-9
        cmd = self.mixer.command(t, ack=False)
        self._ff_sent.sent(cmd.seq, self.mixer.part('feedforward', t))
        if n and cmd.seq % n == 0:
            cmd = ap.AugmentationCommand(cmd.seq, cmd.torque_nm, cmd.servo_rad,
                                         cmd.torque_valid, cmd.servos_valid, True)
            self._sent_at[cmd.seq] = self.steady_ns() * 1e-9
        if self.link.send_app_packet(ap.encode_command(cmd)):
            self.diag.event('app_packets')

    # --- from the vehicle ---------------------------------------------------------------
    def drain(self) -> None:
        """Empty the link's queues (runs on the executor thread when cflib queued)."""
        while not self.link.events.empty():
            self.on_link_event(self.link.events.get_nowait())
        while not self.link.app_packets.empty():
            self.on_app_packet(*self.link.app_packets.get_nowait())
        while not self.link.samples.empty():
            sample = self.link.samples.get_nowait()
            now = self.now_ns()
            if now == 0:                            # use_sim_time before the first /clock
                self.diag.event('samples_before_clock')
                continue
            stamp = self.clock.stamp_ns(sample.vehicle_ms, now)
            for group, values in sample.values.items():
                if stamp > self._last_stamp.get(group, -1):   # never backwards on a topic
                    self._last_stamp[group] = stamp
                    self.on_log_group(group, vehicle_values(group, values), stamp)

    def on_log_group(self, group: str, v, now: int) -> None:
        """Publish one log group's values stamped ``now`` (ns). As CDR (``convert.*_cdr``):
        rclpy's conversion of a message object is the dearer part of a publish from Python
        (an Imu carries three 9-element covariances), the same bytes either way."""
        self._latest[group] = v
        if group in ImuAssembler.PARTS:
            for stamp, quat, gyro, acc in self._imu.add(group, now, v):
                self.pub_imu.publish(convert.imu_cdr(stamp, quat, gyro, acc))
        elif group == 'app_seq':                    # the feedforward inside this tick's moment
            self.pub_ff_applied.publish(convert.wrench_cdr(now, (0.0, 0.0, 0.0),
                                                           self._ff_sent.applied(v[0])))
        elif group == 'moment':
            self.pub_moment.publish(convert.wrench_cdr(now, (0.0, 0.0, v[0]), v[1:4]))
        elif group in self.pub_vec:
            self.pub_vec[group].publish(convert.vector3_cdr(now, v))
        elif group == 'servo_pulses':
            self.pub_servos.publish(convert.joint_state_cdr(
                now, [servo_angle_rad(self.vehicle, i, us) for i, us in enumerate(v)]))
        elif group == 'battery':
            self.pub_battery.publish(convert.battery_msg(
                now, float(v[0]), cells=self.vehicle.quadrotor.battery.cells))

    def on_app_packet(self, wall_s: float, data: bytes) -> None:
        try:
            ack = ap.decode_ack(data)
        except InputError as exc:
            self.diag.event('app_answers_unreadable')
            self.warn(f'app channel: unreadable answer ({exc})')
            return
        if ack.status & ap.ACK_REFUSED:
            self.diag.event('app_packets_refused')
        sent = self._sent_at.pop(ack.seq, None)
        if sent is not None:
            self._rtt_ms = (self._rtt_ms + [(wall_s - sent) * 1e3])[-50:]

    def on_link_event(self, event) -> None:
        self.diag.event(f'link_{event.kind}')
        if event.kind == 'connected':
            self.first_contact.connected()
            self.clock.reset()
            self.diag.warning = ''
            self._advertise(True)
            self.get_logger().info(f'connected to {event.detail}')
        elif event.kind == 'lost':
            self._advertise(False)
            self.diag.warning = f'link lost ({event.detail}); reconnecting'
            self.warn(f'link lost: {event.detail}; reconnecting with backoff')
        else:
            line = self.first_contact.failed(event.detail)
            self.diag.warning = f'connect failed ({event.detail}); retrying'
            if line:                                # said once per kind of failure
                self.get_logger().warning(f'{line}; retrying with back-off')

    def _advertise(self, up: bool) -> None:
        for srv in self._services:
            self.destroy_service(srv)
        self._services = [] if not up else [
            self.create_service(SetBool, 'arm', self.on_arm),
            self.create_service(Trigger, 'emergency_stop', self.on_emergency_stop)]

    def on_arm(self, request, response):
        if request.data and self.guard.latched:     # the operator takes over again
            self.guard.rearm()
        reply = self.link.request_arming(bool(request.data))
        if reply is None:
            response.success, response.message = False, NO_ANSWER
        else:
            response.success = reply[0] and reply[1] == bool(request.data)
            response.message = f'accepted={reply[0]} armed={reply[1]}'
        return response

    def on_emergency_stop(self, request, response):
        self.guard.target = None
        response.success = self.link.emergency_stop()
        response.message = 'sent' if response.success else 'link down'
        self.diag.event('emergency_stop')
        return response

    def update_diagnostics(self) -> None:
        s = self.link.status
        self.diag.values.update({
            'link.state': s.state, 'link.uri': self.link.uri, 'link.connects': str(s.connects),
            'link.losses': str(s.losses), 'link.failed_attempts': str(s.failed_attempts),
            'link.last_error': s.last_error, 'link.samples_dropped': str(s.samples_dropped),
            'augmentation.fresh_sources': ','.join(self.mixer.fresh_sources(
                self.now_ns() * 1e-9)) or 'none',
            'augmentation.stale_drops': str(self.mixer.stale_drops),
            'imu.held': str(self._imu.held),
            'setpoint.active': str(self.guard.target is not None and
                                   self._failsafe_state != 'landed'),
            'failsafe.state': self._failsafe_state, 'link.thrust_lock': s.thrust_lock,
            'link.problem': self.first_contact.kind or 'none'})
        for kind, n in self.first_contact.counts.items():
            self.diag.values[f'link.failed.{kind}'] = str(n)
        for block, n in s.block_samples.items():
            self.diag.values[f'log.{block}.samples'] = str(n)
        if self._rtt_ms:
            self.diag.values['app.rtt_ms_last50_max'] = f'{max(self._rtt_ms):.2f}'


main = main_for(BridgeNode, 'bridge_node')

if __name__ == '__main__':
    main()

"""sim_node: the simulated vehicle on the ROS graph, in wall-clock time or in lockstep.

Wraps :class:`~aerial_manipulator.sim.simulator.Simulator` (MuJoCo plant, onboard firmware,
IMU, Vicon, radio link) and stands in for ``bridge_node`` + the vehicle + the Vicon room.

Every control tick (``control_rate_hz``, 500 Hz: the firmware's attitude rate and the L1
adaptation period the in-process graph of :mod:`aerial_manipulator.sim.graph` uses), stamped
with the tick's sim time t_k, it publishes ``/clock`` and the vehicle topics from the
firmware's state at t_k: ``imu`` (onboard attitude estimate (x, y, z, w), gyro rad/s,
specific force m/s², ``base_link``), ``control/moment`` (thrust N in force.z, commanded body
moment N·m, augmentation included), ``control/feedforward_applied`` (torque N·m: the part of
that moment which is feedforward — the one the firmware applied at t_k, received a radio
latency earlier; what the moment minus the feedforward must subtract, see
:mod:`aerial_manipulator.sim.graph`), ``control/attitude_reference`` (roll, pitch, yaw rad),
``control/rate_integral`` x_I1 and ``control/attitude_integral`` x_I2 (only under
``firmware.controller: pi``: a geometric firmware's are owned by no controller); ``mocap/pose`` as
each Vicon pose comes out of its latency (stamped with its capture time, ``world``,
best-effort, 240 Hz); ``sim/ground_truth`` (Odometry: pose in ``world``, twist in
``base_link``) and ``sim/arm_joint_states`` (body-relative angles rad, rates rad/s, joint
torques N·m) at ``truth_rate_hz``; ``battery`` at 1 Hz; ``/diagnostics``.

It takes ``control/feedforward`` and ``control/l1`` (torque N·m, body frame) into the
firmware's augmentation input, ``cmd/pose`` (position setpoint, yaw from the orientation),
``arm/command`` (servo angles, body-relative), and ``sim/payload`` (std_msgs/Float64, kg, the
physical tip payload — unknown to the controllers); services ``arm`` (SetBool) and
``emergency_stop`` (Trigger). It starts landed and disarmed unless ``start_airborne``.

Time
----
``real_time_factor`` > 0: ticks are paced by a steady (wall) clock at that multiple of real
time; augmentation is used as it arrives: before each step the node takes the answers DDS
has already received (:meth:`~.intra.Input.take_received`), which the executor would
otherwise hand it only after the step — rclpy runs a ready timer before ready
subscriptions, so an answer that came while the tick's timer was due went into the tick
after (``bench_graph``: 68 % of feedforward answers were handled only after the next tick
had been stepped and published). ``real_time_factor`` 0: lockstep
(:mod:`aerial_manipulator.runtime.lockstep`): after publishing tick k the node waits — spinning
its executor — until every matched publisher of ``control/feedforward`` and ``control/l1``
has answered with stamp t_k (``lockstep_timeout_s`` of wall time at most), then steps on.
Nothing in the simulation depends on the wall clock (it only paces and measures latency),
so lockstep runs are deterministic across processes. The first tick (t_1) is held, its
samples republished every min(``lockstep_timeout_s``, 0.2 s), until each topic in
``lockstep_expect`` has answered it, ``start_hold_s`` of wall time has passed and every
publisher named in ``start_hold_matched`` has matched that many subscriptions (a subscriber
matched later misses the ticks before it), so a graph started alongside the simulator sees
the run from its first sample. While the matching holds it, a warning names each topic with
the subscriptions it has and wants (every ``lockstep_timeout_s``; ``value.hold.waiting`` in
``/diagnostics``).

Missions (``mission``): :mod:`aerial_manipulator.sim.mission`. A mission owns the commands:
sim_node then publishes ``cmd/pose`` / ``arm/command`` itself (those of tick t stamped t,
before the samples of t) and does not subscribe to them.
``/clock`` goes out at ``clock_rate_hz`` (100 Hz; the graph's nodes are driven by their inputs,
not by timers, and each ``/clock`` costs every ``use_sim_time`` node a callback).

Latency: the steady time from publishing ``imu`` of tick k to each answer stamped t_k
arriving here is kept per answer topic (``latency_s``, the last :data:`LATENCY_KEEP`: a
60 s benchmark at 500 Hz) and summarised on ``/diagnostics``. A tick whose answer has not
come :data:`ANSWER_WINDOW` ticks later (128 ms at 500 Hz, past the firmware's 0.1 s
augmentation timeout: an answer that late is as good as lost) counts as unanswered on that
topic (``value.unanswered.<topic>``), if the topic has a publisher.

Over 400 lines: one executable's ROS surface (its topics, two services, paced and lockstep
stepping); the simulation itself is :mod:`aerial_manipulator.sim`.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.runtime.common import (COMMAND_QOS, SENSOR_QOS, SUBSCRIBE_ANY_QOS,
                                             SUBSCRIBE_RELIABLE_QOS, GraphNode, main_for)
from aerial_manipulator.runtime.lockstep import LockstepGate
from aerial_manipulator.sim.mission import MISSIONS, mission_scenario, mission_vehicle
from aerial_manipulator.sim.scenarios import start as start_scenario, touchdown_detector
from aerial_manipulator.runtime.params import NodeParams, param
from aerial_manipulator.sim.config import default_sim_config_path, load_sim_config
from aerial_manipulator.sim.simulator import Simulator
from aerial_manipulator.vehicle_config import merge as _merge

ANSWERS = {'control/feedforward': 'ff', 'control/l1': 'l1'}
TRUTH_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=100)
#: Latency samples kept per answer topic: 60 s at 500 Hz (~1 MB each). With 200 000 the
#: soak saw sim_node's RSS grow 169.7 → 185.7 MB over its first ~600 s, then level off.
LATENCY_KEEP = 30_000
#: Ticks after which an unanswered tick counts as unanswered (and its send time is dropped).
ANSWER_WINDOW = 64
MAX_CATCH_UP = 2


@dataclass(frozen=True)
class SimNodeParams(NodeParams):
    """sim_node's parameters (see the module doc)."""

    sim_config: str = param('', 'Simulation YAML; empty = the package\'s config/sim.yaml.',
                            read_only=True)
    payload_mass: float = param(0.0, 'Physical tip payload at start, kg (unknown to the '
                                'controllers).', lo=0.0, hi=1.0, read_only=True)
    real_time_factor: float = param(1.0, 'Sim time per wall time; 0 = lockstep, as fast as '
                                    'the graph answers.', lo=0.0, hi=1000.0, read_only=True)
    seed: int = param(0, 'Seed of every noise stream (same seed, same run).', lo=0,
                      hi=2 ** 31 - 1, read_only=True)
    firmware_impl: str = param('python', 'The vehicle law the simulator flies: python (the firmware model) or c (firmware/src/law compiled for the host).',
                               choices=('python', 'c'), read_only=True)
    control_rate_hz: float = param(500.0, 'Rate of the vehicle topics and of the lockstep '
                                   'ticks, Hz (must divide the physics rate).', lo=10.0,
                                   hi=1000.0, read_only=True)
    clock_rate_hz: float = param(100.0, 'Rate of /clock, Hz (must divide control_rate_hz); every '
                                 'use_sim_time node takes each one, so it costs in lockstep.',
                                 lo=1.0, hi=1000.0, read_only=True)
    publish_clock: bool = param(True, 'Publish /clock; false on every simulator of a fleet but '
                                'the one that owns the shared clock.', read_only=True)
    truth_rate_hz: float = param(100.0, 'Rate of sim/ground_truth and sim/arm_joint_states, '
                                 'Hz (must divide control_rate_hz).', lo=1.0, hi=1000.0,
                                 read_only=True)
    lockstep_timeout_s: float = param(1.0, 'Longest wall-clock wait for the answers to one '
                                      'tick, s.', lo=1e-3, hi=60.0)
    lockstep_expect: str = param('', 'Comma-separated answer topics that must answer the '
                                 'first tick before the run goes on (lockstep only).', read_only=True)
    start_hold_s: float = param(0.0, 'Lockstep: hold the first tick at least this long (wall s) '
                                'so late subscribers (recorders) join before the run.',
                                lo=0.0, hi=60.0, read_only=True)
    start_hold_matched: str = param(
        '', 'Lockstep: hold the first tick until these publishers have matched this many '
        'subscriptions, "topic=n,..." (names as the node publishes them, e.g. imu=4,'
        'sim/ground_truth=2): a subscriber matched after tick 1 misses the ticks before it.',
        read_only=True)
    start_airborne: bool = param(False, 'Start hovering at the mission\'s hold point (else '
                                 'landed, disarmed).', read_only=True)
    mission: str = param('none', 'Scripted ground-station mission flown tick-exact.',
                         choices=MISSIONS, read_only=True)
    mission_duration_s: float = param(6.0, 'Mission length, s of sim time (then the node '
                                      'keeps holding).', lo=4.0, hi=3600.0, read_only=True)

    def check(self) -> str | None:
        for name in ('truth_rate_hz', 'clock_rate_hz'):
            ratio = self.control_rate_hz / getattr(self, name)
            if abs(ratio - round(ratio)) > 1e-9:
                return f'{name}: must divide control_rate_hz'
        if self.start_airborne and self.mission == 'none':
            return 'start_airborne: needs a mission (it gives the hold point)'
        try:
            parse_hold_matched(self.start_hold_matched)
        except ValueError as exc:
            return f'start_hold_matched: {exc}'
        return None


def parse_hold_matched(text: str) -> dict[str, int]:
    """``'imu=4, sim/ground_truth=2'`` → {topic: count}; ValueError naming a bad item."""
    out: dict[str, int] = {}
    for item in (i.strip() for i in text.split(',')):
        if not item:
            continue
        topic, sep, n = item.partition('=')
        if not sep or not topic.strip() or not n.strip().isdigit() or int(n) < 1:
            raise ValueError(f'{item!r} is not topic=count (count >= 1)')
        if topic.strip() in out:
            raise ValueError(f'{topic.strip()!r} given twice')
        out[topic.strip()] = int(n)
    return out


class SimNode(GraphNode):
    """The simulated vehicle (see the module doc)."""

    PARAMS = SimNodeParams

    def __init__(self, **kw) -> None:
        super().__init__('sim_node', **kw)
        p = self.params
        self._build_simulator(p)
        self.period_ns = int(round(1e9 / p.control_rate_hz))
        self._truth_every = int(round(p.control_rate_hz / p.truth_rate_hz))
        self._clock_every = int(round(p.control_rate_hz / p.clock_rate_hz))
        self.tick = 0
        self.gate = LockstepGate(self._answer_topics())
        self.latency_s = {t: deque(maxlen=LATENCY_KEEP) for t in self.gate.topics}
        self._sent_at: dict[int, float] = {}
        self._answered: dict[str, set[int]] = {t: set() for t in self.gate.topics}
        self.unanswered: dict[str, int] = {t: 0 for t in self.gate.topics}
        self._last_aug_ns = {'ff': -1, 'l1': -1}
        self._pending_mocap = ()
        self._advance_due = False   # a step queued behind the in-process deliveries
        self._arm_cmd_cdr = None    # the mission's latest arm/command (the held first tick's)
        self._make_io()
        self._expect = [self.resolve_topic_name(t.strip())
                        for t in p.lockstep_expect.split(',') if t.strip()]
        self._hold_matched = {self.resolve_topic_name(t): n
                              for t, n in parse_hold_matched(p.start_hold_matched).items()}
        self._hold_pubs = {pub.topic_name: pub for pub in self.publishers
                           if pub.topic_name in self._hold_matched}
        unknown = sorted(set(self._hold_matched) - set(self._hold_pubs))
        if unknown:
            self.destroy_node()
            raise ConfigError(f'start_hold_matched: sim_node publishes no {", ".join(unknown)}')
        self._hold_warned = time.perf_counter()
        self._started = not (self.lockstep and (self._expect or p.start_hold_s > 0.0
                                                or self._hold_matched))
        self._wall0 = self._wall_start = time.perf_counter()   # pacing reference; start
        # "Step again as soon as the executor is free": a steady timer armed per use (works
        # with every executor; rclpy's EventsExecutor has no guard conditions).
        self._kick = self.steady_timer(1e-6, self._kicked, autostart=False)
        if self.lockstep:
            self.steady_timer(min(p.lockstep_timeout_s, 0.2), self._watchdog)
        else:
            self.steady_timer(self.period_ns * 1e-9 / p.real_time_factor, self._paced)
        self._mission_commands()   # t = 0: to the vehicle only (a zero stamp is invalid)
        self._step_and_publish()   # the first published tick is t_1

    # ------------------------------------------------------------------ set-up
    def _build_simulator(self, p: SimNodeParams) -> None:
        self.scenario = mission_scenario(p.mission, duration_s=p.mission_duration_s,
                                         payload_kg=p.payload_mass)
        over = None
        if self.scenario is not None:   # the mission's firmware controller and sim overrides
            over = _merge({'firmware': {'controller': self.scenario.controller}},
                          self.scenario.sim_overrides)
        scfg = load_sim_config(p.sim_config or default_sim_config_path(), overrides=over)
        self._steps = self._steps_per_tick(scfg, p.control_rate_hz)
        vehicle, payload = self.vehicle, p.payload_mass
        self._touchdown = None
        if self.scenario is not None:   # its modelled payload (the firmware's), its pick-up
            vehicle = mission_vehicle(self.vehicle, self.scenario)
            payload = self.scenario.payload_kg if self.scenario.payload_time_s <= 0.0 else 0.0
        self.sim = Simulator(vehicle, scfg, seed=p.seed, payload_kg=payload,
                             firmware_impl=p.firmware_impl)
        if self.scenario is not None:
            if self.scenario.start_landed:
                start_scenario(self.sim, self.scenario)
            else:
                self.sim.reset(airborne=p.start_airborne, position=self.scenario.hold,
                               arm_angles=self.scenario.arm(0.0))
            self._touchdown = touchdown_detector(self.sim, self.scenario)

    @staticmethod
    def _steps_per_tick(scfg, rate_hz: float) -> int:
        steps = 1.0 / (rate_hz * scfg.physics.timestep_s)
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ConfigError(f'control_rate_hz: {rate_hz} must divide the physics rate '
                             f'{1.0 / scfg.physics.timestep_s:g} Hz')
        return int(round(steps))

    @property
    def lockstep(self) -> bool:
        return self.params.real_time_factor == 0.0

    def _answer_topics(self) -> list[str]:
        return [self.resolve_topic_name(t) for t in ANSWERS]

    def _make_io(self) -> None:
        pub = self.create_publisher
        self.pub_clock = pub(Clock, '/clock', COMMAND_QOS) if self.params.publish_clock else None
        self.pub_imu = pub(Imu, 'imu', SENSOR_QOS)
        self.pub_moment = pub(WrenchStamped, 'control/moment', COMMAND_QOS)
        self.pub_ff_applied = pub(WrenchStamped, 'control/feedforward_applied', COMMAND_QOS)
        self.pub_ref = pub(Vector3Stamped, 'control/attitude_reference', COMMAND_QOS)
        # the PI integrators only where the PI baseline is the controller (a geometric
        # firmware's are idle: no controller owns them, and l1_node reads their absence)
        self.pub_xi1 = self.pub_xi2 = None
        if self.sim.firmware.controller == 'pi':
            self.pub_xi1 = pub(Vector3Stamped, 'control/rate_integral', COMMAND_QOS)
            self.pub_xi2 = pub(Vector3Stamped, 'control/attitude_integral', COMMAND_QOS)
        self.pub_mocap = pub(PoseStamped, 'mocap/pose', SENSOR_QOS)
        # Reliable and 100 deep: test rigs and recorders that stall for a moment under load
        # still get every ground-truth sample (lockstep does not wait for them).
        self.pub_truth = pub(Odometry, 'sim/ground_truth', TRUTH_QOS)
        self.pub_joints = pub(JointState, 'sim/arm_joint_states', TRUTH_QOS)
        self.pub_battery = pub(BatteryState, 'battery', COMMAND_QOS)
        if self.scenario is not None:   # a mission publishes the commands it flies
            self.pub_cmd_pose = pub(PoseStamped, 'cmd/pose', COMMAND_QOS)
            self.pub_arm_cmd = pub(JointState, 'arm/command', COMMAND_QOS)
        self.answer_subs = {}
        for rel, source in ANSWERS.items():
            topic = self.resolve_topic_name(rel)
            self.answer_subs[topic] = self.subscribe(
                WrenchStamped, rel, self._answer_handler(topic, source),
                qos=SUBSCRIBE_RELIABLE_QOS,
                raw=True)
        if self.scenario is None:   # a mission owns (and publishes) the commands itself
            self.subscribe(PoseStamped, 'cmd/pose', self._on_cmd_pose, qos=COMMAND_QOS)
            self.subscribe(JointState, 'arm/command', self._on_arm_command, qos=COMMAND_QOS)
        # Best-effort: matches a reliable and a best-effort publisher alike.
        self.subscribe(Float64, 'sim/payload', self._on_payload, qos=SUBSCRIBE_ANY_QOS)
        self.create_service(SetBool, 'arm', self._srv_arm)
        self.create_service(Trigger, 'emergency_stop', self._srv_estop)

    # ------------------------------------------------------------------ inputs
    def _answer_handler(self, topic: str, source: str):
        def handler(data: bytes) -> None:
            w = cv.wrench_from_cdr(data)
            sent = self._sent_at.get(w.stamp_ns)
            if sent is not None:
                self.latency_s[topic].append(time.perf_counter() - sent)
                self._answered[topic].add(w.stamp_ns)
            if w.stamp_ns > self._last_aug_ns[source]:
                self._last_aug_ns[source] = w.stamp_ns
                self.sim.set_augmentation(w.torque, w.stamp_ns * 1e-9, source=source)
            self.gate.note(topic, w.stamp_ns)
            if self.lockstep and self.gate.complete() and not self._advance_due:
                bus = self._bus
                if bus is not None and bus.draining:   # after what is queued (intra.call_soon)
                    self._advance_due = True
                    bus.call_soon(self._advance_if_due)
                else:
                    self._advance()
        return handler

    def _on_cmd_pose(self, msg: PoseStamped) -> None:
        pose = cv.pose_from_msg(msg)
        yaw = quat_to_euler_zyx(pose.quaternion)[2]
        self.sim.set_position_setpoint(pose.position, yaw, pose.stamp_ns * 1e-9)

    def _on_arm_command(self, msg: JointState) -> None:
        joints = cv.joint_state_from_msg(msg)
        self.sim.set_arm_command(joints.position, self.tick * self.period_ns * 1e-9)

    def _on_payload(self, msg: Float64) -> None:
        kg = float(msg.data)
        if not (math.isfinite(kg) and 0.0 <= kg <= 1.0):
            raise cv.RejectedMessage('out_of_range', f'sim/payload = {kg!r} kg')
        self.sim.set_payload(kg)

    def _srv_arm(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        self.sim.arm(bool(req.data))
        res.success, res.message = True, f'state {self.sim.firmware.state}'
        return res

    def _srv_estop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.sim.emergency_stop()
        res.success, res.message = True, f'state {self.sim.firmware.state}'
        return res

    # ------------------------------------------------------------------ ticking
    def _advance(self) -> None:
        """Close the open tick t_k: physics to t_{k+1}, its mission commands, publish it."""
        self._advance_due = False
        if self._started:
            self._step_and_publish()

    def _advance_if_due(self) -> None:
        if self._advance_due:   # not stepped meanwhile (the watchdog, a kick)
            self._advance()

    def _kicked(self) -> None:
        self._kick.cancel()
        self._advance()

    def _step_and_publish(self) -> None:
        """Step to the next tick t, then the mission's commands of t (to the vehicle, and
        ``arm/command`` stamped t), then the samples of t: the graph answering the samples of
        t knows the command the ground station issued at t, as a real one would."""
        self._pending_mocap = self.sim.step(self._steps).mocap
        self.tick += 1
        self._mission_commands()
        self._publish_tick()

    def _publish_tick(self) -> None:
        stamp_ns = self.tick * self.period_ns
        self._publish_samples(stamp_ns)
        if self.lockstep:
            self.gate.open(stamp_ns, {t: s.get_publisher_count()
                                      for t, s in self.answer_subs.items()})
            if self._started and self.gate.complete():
                self._kick.reset()

    def _subscribers_matched(self) -> bool:
        """Every publisher named in ``start_hold_matched`` has its subscriptions matched."""
        short = {t: (self._hold_pubs[t].get_subscription_count(), n)
                 for t, n in self._hold_matched.items()}
        short = {t: c for t, c in short.items() if c[0] < c[1]}
        waiting = ', '.join(f'{t} {have}/{want}' for t, (have, want) in short.items())
        self.diag.values['hold.waiting'] = waiting or 'none'
        now = time.perf_counter()
        if short and now - self._hold_warned >= self.params.lockstep_timeout_s:
            self._hold_warned = now
            self.warn(f'first tick held: subscriptions matched / wanted: {waiting}')
        return not short

    def _watchdog(self) -> None:
        """Lockstep: start once the first tick is answered; give up on a tick after the timeout."""
        if not self._started:
            first = self.period_ns
            held = (time.perf_counter() - self._wall0 >= self.params.start_hold_s
                    and self._subscribers_matched())
            if held and all(self.gate.arrived(t, first) > 0 for t in self._expect):
                self._started = True
                if self.gate.complete():
                    self._kick.reset()
            else:   # late subscribers get the first tick again, its command first
                if self._arm_cmd_cdr is not None:
                    self.pub_arm_cmd.publish(self._arm_cmd_cdr)
                self._publish_samples(first)
            return
        sent = self._sent_at.get(self.tick * self.period_ns)
        if sent is not None and time.perf_counter() - sent > self.params.lockstep_timeout_s:
            self.gate.give_up()
            self.diag.event('lockstep_timeout')
            self.warn(f'lockstep: no answer from {self.gate.missing()} for tick {self.tick}')
            self._advance()

    def _paced(self) -> None:
        """real_time_factor > 0: step when the wall clock says the next tick is due.

        At most :data:`MAX_CATCH_UP` ticks per call: when the graph cannot keep up, the run
        slips (its achieved real-time factor, on /diagnostics, drops below the target) rather
        than publishing bursts that a subscriber's depth-10 queue would drop."""
        rtf = self.params.real_time_factor
        for _ in range(MAX_CATCH_UP):
            due = (time.perf_counter() - self._wall0) * rtf
            if (self.tick + 1) * self.period_ns * 1e-9 > due:
                return
            for inp in self.answer_subs.values():   # what came before the step goes into it
                inp.take_received()
            self._advance()
        lag = (time.perf_counter() - self._wall0) * rtf - (self.tick + 1) * self.period_ns * 1e-9
        if lag > 0.0:
            self._wall0 += lag / rtf
            self.diag.event('slipped_behind_wall_clock')

    def _mission_commands(self) -> None:
        sc = self.scenario
        if sc is None:
            return
        t = self.tick * self.period_ns * 1e-9
        stamp_ns = self.tick * self.period_ns
        cmd = sc.arm(t)
        if self.tick % round(0.01 * 1e9 / self.period_ns) == 0:   # 100 Hz to the vehicle
            self.sim.set_arm_command(cmd, t)
            hold = sc.setpoint_at(t)
            if sc.setpoint == 'position':
                self.sim.set_position_setpoint(hold, 0.0, t)
                if stamp_ns > 0:
                    self.pub_cmd_pose.publish(cv.pose_cdr(stamp_ns, hold,
                                                          (0.0, 0.0, 0.0, 1.0)))
            else:   # zero attitude reference, altitude hold (the thesis' 5.1 simulations)
                self.sim.set_attitude_setpoint((0.0, 0.0, 0.0), hold[2], t)
            td = self._touchdown   # the ground station disarms once landed
            if td is not None and not td.done and td.update(t, self.sim.ground_truth().position[2]):
                self.sim.arm(False)
        if stamp_ns > 0:   # a zero stamp is "unstamped" to the graph
            self._arm_cmd_cdr = cv.joint_state_cdr(stamp_ns, cmd)
            self.pub_arm_cmd.publish(self._arm_cmd_cdr)
        if sc.payload_kg > 0.0 and abs(t - sc.payload_time_s) < 0.5 * self.period_ns * 1e-9:
            self.sim.set_payload(sc.payload_kg)

    # ------------------------------------------------------------------ outputs
    def _publish_samples(self, stamp_ns: int) -> None:
        sim = self.sim
        t = stamp_ns * 1e-9
        tel = sim.firmware.telemetry(t)
        stamp = cv.ns_to_stamp(stamp_ns)
        if self.pub_clock is not None and (self.tick % self._clock_every == 0 or self.tick == 1):
            self.pub_clock.publish(Clock(clock=stamp))
        # the control path's samples as CDR bytes (runtime/cdr.py: no Python message objects)
        self.pub_moment.publish(cv.wrench_cdr(stamp_ns, (0.0, 0.0, tel.thrust_n), tel.moment))
        self.pub_ff_applied.publish(cv.wrench_cdr(stamp_ns, (0.0, 0.0, 0.0), tel.feedforward))
        self.pub_ref.publish(cv.vector3_cdr(stamp_ns, tel.attitude_ref))
        if self.pub_xi1 is not None:
            self.pub_xi1.publish(cv.vector3_cdr(stamp_ns, tel.rate_integral))
            self.pub_xi2.publish(cv.vector3_cdr(stamp_ns, tel.attitude_integral))
        if self.tick % self._truth_every == 0:
            self._publish_truth(stamp_ns)
        if stamp_ns % 1_000_000_000 == 0:
            self._publish_battery(stamp_ns)
            self._diag_values()
        # imu last of what the graph answers (the latency runs from here), then the Vicon
        # poses, which nothing in the answer path reads: in a composed process their
        # mocap_node work then comes after the answers, not before them
        self._sent_at[stamp_ns] = time.perf_counter()
        self._expire(stamp_ns - ANSWER_WINDOW * self.period_ns)
        self.pub_imu.publish(cv.imu_cdr(stamp_ns, tel.quaternion, tel.gyro, tel.accel))
        for pose in self._pending_mocap:
            self.pub_mocap.publish(cv.pose_cdr(cv.s_to_ns(pose.stamp), pose.position,
                                               pose.quaternion))
        self._pending_mocap = ()

    def _expire(self, old_ns: int) -> None:
        """Tick ``old_ns`` leaves the answer window: count the topics that did not answer."""
        if self._sent_at.pop(old_ns, None) is None:
            return
        for topic, answered in self._answered.items():
            if old_ns in answered:
                answered.discard(old_ns)
            elif self.answer_subs[topic].get_publisher_count() > 0:
                self.unanswered[topic] += 1

    def _publish_truth(self, stamp_ns: int) -> None:
        if not (self.pub_truth.has_subscribers() or self.pub_joints.has_subscribers()):
            return
        g = self.sim.ground_truth()
        self.pub_truth.publish(cv.odometry_from_world(stamp_ns, g.position, g.quaternion,
                                                      g.velocity, g.body_rates))
        self.pub_joints.publish(cv.joint_state_msg(stamp_ns, g.arm_angles, g.arm_rates,
                                                   self.sim.plant.joint_torques()))

    def _publish_battery(self, stamp_ns: int) -> None:
        # The simulator models no discharge: the pack reads its nominal voltage, charge unknown.
        b = self.vehicle.quadrotor.battery
        self.pub_battery.publish(cv.battery_msg(stamp_ns, b.nominal_voltage_v, cells=b.cells))

    def _diag_values(self) -> None:
        v = self.diag.values
        wall = time.perf_counter() - self._wall_start
        v['sim_time_s'] = f'{self.tick * self.period_ns * 1e-9:.3f}'
        v['wall_time_s'] = f'{wall:.6f}'   # steady s since start, read with sim_time_s
        v['real_time_factor_achieved'] = f'{self.tick * self.period_ns * 1e-9 / wall:.2f}'
        v['vehicle_state'] = self.sim.firmware.state
        s = self.gate.stats
        v['lockstep.ticks'], v['lockstep.timeouts'] = str(s.ticks), str(s.timeouts)
        v['lockstep.late_answers'] = str(s.late)
        v['ticks_published'] = str(self.tick + 1)
        for topic, n in s.answers.items():
            v[f'answers.{topic}'] = str(n)
        for topic, n in self.unanswered.items():
            v[f'unanswered.{topic}'] = str(n)
        for topic, lat in self.latency_s.items():
            if lat:
                a = np.fromiter(lat, float)
                v[f'latency_ms.{topic}.median'] = f'{np.median(a) * 1e3:.3f}'
                v[f'latency_ms.{topic}.p99'] = f'{np.percentile(a, 99) * 1e3:.3f}'


def make(**kw) -> SimNode:
    """Factory for :func:`aerial_manipulator.runtime.common.run` and the composed executable."""
    return SimNode(**kw)


main = main_for(make, 'sim_node')

if __name__ == '__main__':
    main()

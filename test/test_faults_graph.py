"""Faults over the ROS graph: nodes killed mid-flight, a node restarted, arming.

One lockstep flight (module fixture, private DDS domain): ``sim_node`` runs in this process
(so every tick's firmware state can be read), the ground nodes run as processes from their
console scripts. While it hovers, at sim times:

* 0.3 s ``l1_node`` is SIGKILLed; 0.8 s a new ``l1_node`` is started (rejoin);
* 1.2 s ``accel_estimator_node`` is SIGKILLed (``feedforward_node`` must fall back);
* 2.2 s ``feedforward_node`` is SIGKILLed (after its 2 s diagnostics); the flight goes on to 2.6 s.

The children get a Fast DDS profile with a 1 s participant lease, so a killed process leaves
the graph after ~1 s (default 20 s); until then the stamp matchers and the lockstep gate wait
their timeouts, which slows the run but does not stall it.

``feedforward_node`` runs in mode ``full``; the hover keeps the arm hanging, so its torque
is small (the arm-extended loss is the headless case
``test_faults_sim.py::test_ff_loss_with_arm_extended``).
"""
from __future__ import annotations

import os
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime.common import COMMAND_QOS
from aerial_manipulator.nodes.sim_node import SimNode
from aerial_manipulator.harness.procs import ProcessGroup, graph_ready

NS = '/cf1'
FF_MODE = 'full'
LEASE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="short_lease" is_default_profile="true"><rtps><builtin>
    <discovery_config><leaseDuration><sec>1</sec></leaseDuration>
      <leaseAnnouncement><nanosec>200000000</nanosec></leaseAnnouncement></discovery_config>
  </builtin></rtps></participant>
</profiles>
"""
KILL_L1, RESTART_L1, KILL_ACCEL, KILL_FF, END = 0.3, 0.8, 1.2, 2.2, 2.6
NODE_PARAMS = {'mocap_node': {},
               'accel_estimator_node': {'match_timeout_s': 0.2},
               'feedforward_node': {'mode': FF_MODE, 'accel_timeout_s': 0.2},
               'l1_node': {'match_timeout_s': 0.2}}
STEP_SLACK_NM = 1e-3


class Flight:
    """Per-tick firmware record and the stamps each answer topic carried."""

    def __init__(self) -> None:
        # (t, L1 part, feedforward part, pitch moment, state, pitch, z): N·m, rad, m
        self.ticks: list[tuple] = []
        self.after_end: list[tuple] = []     # the same, flown on until a restarted L1 shows
        self.stamps = {'control/l1': [], 'control/feedforward': []}
        self.diag: dict[str, dict[str, str]] = {}
        self.events: dict[str, float] = {}
        self.gate_timeouts = 0


def _wait(ex, pred, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        ex.spin_once(timeout_sec=0.05)


def _probe(node: Node, flight: Flight) -> None:
    for topic, stamps in flight.stamps.items():
        node.create_subscription(WrenchStamped, topic, lambda m, s=stamps: s.append(
            m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), COMMAND_QOS)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            flight.diag[st.name.rsplit('/', 1)[-1]] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, COMMAND_QOS)


def _record(sim: SimNode, flight: Flight, into: list | None = None) -> None:
    s, g = sim.sim, sim.sim.ground_truth()
    fw = s.firmware
    (flight.ticks if into is None else into).append((sim.tick * sim.period_ns * 1e-9,
                         fw.augmentation[1] - fw.feedforward[1], fw.feedforward[1], fw.moment[1],
                         fw.state, quat_to_euler_zyx(g.quaternion)[1], g.position[2]))


def _fly(ex, sim: SimNode, flight: Flight, group: ProcessGroup, procs: dict) -> None:
    schedule = [(KILL_L1, 'kill', 'l1_node'), (RESTART_L1, 'start', 'l1_node'),
                (KILL_ACCEL, 'kill', 'accel_estimator_node'), (KILL_FF, 'kill', 'feedforward_node')]
    last = sim.tick
    deadline = time.monotonic() + 150.0
    while sim.tick * sim.period_ns * 1e-9 < END:
        assert time.monotonic() < deadline, f'flight stuck at tick {sim.tick}'
        ex.spin_once(timeout_sec=0.05)
        if sim.tick == last:
            continue
        last = sim.tick
        _record(sim, flight)
        t = sim.tick * sim.period_ns * 1e-9
        while schedule and t >= schedule[0][0]:
            _, action, name = schedule.pop(0)
            if action == 'kill':
                procs[name].popen.send_signal(signal.SIGKILL)
            else:
                procs[name] = group.start(name, name=f'{name}_2', namespace=NS,
                                          params={'use_sim_time': True, **NODE_PARAMS[name]})
            flight.events[f'{action} {name}'] = t
    # The restarted l1_node needs wall seconds to start and discover the vehicle while the
    # lockstep sim goes on without it (its first answer can come after END): fly on, recorded
    # apart, until its torque is applied (20 s at most).
    t_restart = flight.events['start l1_node']
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and not any(
            r[1] != 0.0 for r in flight.ticks + flight.after_end if r[0] > t_restart):
        ex.spin_once(timeout_sec=0.05)
        if sim.tick != last:
            last = sim.tick
            _record(sim, flight, flight.after_end)
    end = time.monotonic() + 3.0        # one more /diagnostics round from the survivors
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    flight.gate_timeouts = sim.gate.stats.timeouts


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    import rclpy
    from domain_coordinator import domain_id
    from rclpy.context import Context
    tmp = tmp_path_factory.mktemp('faults_graph')
    (tmp / 'lease.xml').write_text(LEASE_XML)
    with domain_id() as did:
        env = dict(os.environ, ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   FASTRTPS_DEFAULT_PROFILES_FILE=str(tmp / 'lease.xml'))
        ctx = Context()
        rclpy.init(args=['--ros-args', '-r', f'__ns:={NS}'], context=ctx, domain_id=did)
        ex = SingleThreadedExecutor(context=ctx)
        probe = Node('probe', namespace=NS, context=ctx)
        ex.add_node(probe)
        rec = Flight()
        _probe(probe, rec)
        group = ProcessGroup(tmp / 'logs', env=env)
        sim = None
        try:
            procs = {n: group.start(n, namespace=NS, params={'use_sim_time': True, **p})
                     for n, p in NODE_PARAMS.items()}
            _wait(ex, lambda: graph_ready(probe, publishers={'control/l1': 1,
                                                             'control/feedforward': 1,
                                                             'angular_acceleration': 1},
                                          subscribers={'imu': 3}), 120.0, 'the ground nodes')
            params = {'real_time_factor': 0.0, 'mission': 'hover', 'start_airborne': True,
                      'mission_duration_s': 4.0, 'lockstep_timeout_s': 1.0,
                      'lockstep_expect': 'control/feedforward,control/l1'}
            sim = SimNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                            for k, v in params.items()])
            ex.add_node(sim)
            _fly(ex, sim, rec, group, procs)
            yield rec
        finally:
            group.stop()
            ex.shutdown()
            for n in (sim, probe):
                if n is not None:
                    n.destroy_node()
            rclpy.shutdown(context=ctx)


def _ticks(flight: Flight, lo: float, hi: float = float('inf')) -> list[tuple]:
    return [r for r in flight.ticks if lo - 1e-9 <= r[0] <= hi + 1e-9]


def _times_out(flight: Flight, topic: str, part: int, t_kill: float, t_until: float) -> None:
    """The source's part of the augmentation goes to exactly 0 within the firmware's timeout
    of its last message, in one step no larger than its last value, and stays 0."""
    last = max(s for s in flight.stamps[topic] if s <= t_kill + 0.1)
    rows = _ticks(flight, t_kill - 0.1, t_until)
    zero = next(i for i, r in enumerate(rows) if r[0] > last and r[part] == 0.0)
    assert rows[zero][0] - last <= 0.1 + 0.004 + 0.006 + 1e-9   # timeout + radio + 3 ticks
    step = abs(rows[zero][3] - rows[zero - 1][3])
    assert step <= abs(rows[zero - 1][part]) + STEP_SLACK_NM
    assert all(r[part] == 0.0 for r in rows[zero:])


def test_l1_killed_torque_times_out_to_zero_without_a_spike(flight):
    _times_out(flight, 'control/l1', 1, flight.events['kill l1_node'],
               flight.events['start l1_node'] + 0.05)


def test_feedforward_killed_torque_times_out_to_zero_without_a_spike(flight):
    _times_out(flight, 'control/feedforward', 2, flight.events['kill feedforward_node'], END)


def test_restarted_l1_node_rejoins_and_its_torque_resumes(flight):
    t0 = flight.events['start l1_node']
    after = [s for s in flight.stamps['control/l1'] if s > t0]
    assert len(after) >= 50                                     # answers again, every tick
    # The new process needs wall seconds to start and discover the vehicle topics while the
    # lockstep sim goes on without it, so its torque may resume after the later kills, or
    # after END (the flight goes on, recorded apart, until it does).
    applied = [r[0] for r in _ticks(flight, t0) + flight.after_end if r[1] != 0.0]
    assert applied, (f'no L1 torque applied after the restart at {t0:.3f} s: answers stamped '
                     f'{after[0]:.3f}-{after[-1]:.3f} s ({len(after)})')


def test_accel_estimator_killed_feedforward_falls_back_and_keeps_answering(flight):
    t0 = flight.events['kill accel_estimator_node']
    ff = flight.diag['feedforward_node']
    assert int(ff.get('event.accel_fallback', 0)) > 0
    answered = [s for s in flight.stamps['control/feedforward']
                if t0 + 0.3 < s < flight.events['kill feedforward_node']]
    assert len(answered) >= 0.9 * (flight.events['kill feedforward_node'] - t0 - 0.3) * 500


def test_flight_goes_on_after_every_kill(flight):
    """Lockstep did not stall (the gate gave up on the dead nodes' ticks), the vehicle kept
    flying level at its hold point on the baseline."""
    t_ff = flight.events['kill feedforward_node']
    assert not [s for s in flight.stamps['control/feedforward'] if s > t_ff + 0.2]
    assert flight.ticks[-1][0] >= END - 1e-9 and flight.ticks[-1][4] == 'flying'
    assert max(abs(r[5]) for r in flight.ticks) < 0.05           # rad, |pitch|
    assert min(r[6] for r in flight.ticks) > 0.95                 # m, altitude held
    assert flight.gate_timeouts >= 1                              # it did wait for the dead


# ------------------------------------------------------------------------ arming gate
def _pose(stamp, z: float) -> PoseStamped:
    m = PoseStamped()
    m.header.stamp, m.header.frame_id = stamp, 'world'
    m.pose.position.z, m.pose.orientation.w = z, 1.0
    return m


@pytest.fixture
def landed(ros_context):
    sim = SimNode(context=ros_context, parameter_overrides=[   # the probe's torque publisher
        Parameter('real_time_factor', value=0.0),                # never answers: short waits
        Parameter('lockstep_timeout_s', value=0.005)])
    probe = Node('probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    ex.add_node(probe)
    yield ex, sim, probe
    ex.shutdown()
    sim.destroy_node()
    probe.destroy_node()


def _send_for(ex, sim, pub, make, ticks: int) -> None:
    for _ in range(ticks // 5):
        pub.publish(make())
        n = sim.tick
        _wait(ex, lambda: sim.tick >= n + 5, 30.0, 'sim ticks')


def test_commands_fly_only_once_armed_through_the_service(landed):
    ex, sim, probe = landed
    pose = probe.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
    torque = probe.create_publisher(WrenchStamped, 'control/feedforward', COMMAND_QOS)
    _wait(ex, lambda: pose.get_subscription_count() and torque.get_subscription_count(), 30.0,
          'sim_node subscriptions')
    stamp = lambda: sim.get_clock().now().to_msg()              # noqa: E731
    _send_for(ex, sim, pose, lambda: _pose(stamp(), 1.0), 250)  # 0.5 s of setpoints, disarmed
    w = WrenchStamped()
    w.wrench.torque.y = 0.05
    _send_for(ex, sim, torque, lambda: w, 50)
    probe.destroy_publisher(torque)
    gear = sim.sim.scfg.physics.landing_gear_height_m
    assert sim.sim.firmware.state == 'disarmed'
    assert max(sim.sim.plant.rotor_speed) == 0.0
    assert sim.sim.ground_truth().position[2] == pytest.approx(gear, abs=0.005)
    client = probe.create_client(SetBool, 'arm')
    assert client.wait_for_service(timeout_sec=10.0)
    fut = client.call_async(SetBool.Request(data=True))
    _wait(ex, fut.done, 30.0, 'arm service')
    assert fut.result().success and sim.sim.firmware.state == 'idle'
    _send_for(ex, sim, pose, lambda: _pose(stamp(), 1.0), 500)   # 1 s of setpoints, armed
    assert sim.sim.firmware.state == 'flying'
    assert sim.sim.ground_truth().position[2] > gear + 0.2


def test_servo_commands_are_ignored_while_disarmed(landed):
    ex, sim, probe = landed
    pub = probe.create_publisher(JointState, 'arm/command', COMMAND_QOS)
    _wait(ex, lambda: pub.get_subscription_count(), 30.0, 'sim_node subscription')

    def command() -> JointState:
        m = JointState()
        m.header.stamp = sim.get_clock().now().to_msg()
        m.name, m.position = ['joint1', 'joint2'], [-1.0, -1.0]
        return m
    _send_for(ex, sim, pub, command, 250)
    assert sim.sim.firmware.state == 'disarmed'
    assert max(abs(a) for a in sim.sim.plant.joint_angles()) < 0.05

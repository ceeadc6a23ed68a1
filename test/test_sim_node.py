"""sim_node on a private context: landed start, arming, take-off, services, payload, clocks.

Each test runs sim_node in this process on its own domain (``ros_context``) with a probe node
on the same executor, and asserts on what comes out of the topics and services.
"""
from __future__ import annotations

import time

import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS
from aerial_manipulator.runtime.convert import ns_to_stamp
from aerial_manipulator.errors import ConfigError
from aerial_manipulator.nodes.sim_node import MAX_CATCH_UP, SimNode

G = 9.80665


def _sim(ctx, **params) -> SimNode:
    return SimNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                     for k, v in params.items()])


def _spin_until(ex, pred, timeout_s=30.0):
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, 'condition not reached'
        ex.spin_once(timeout_sec=0.01)


def _call(ex, client, req):
    assert client.wait_for_service(timeout_sec=10.0)
    fut = client.call_async(req)
    _spin_until(ex, fut.done)
    return fut.result()


@pytest.fixture
def rig(ros_context):
    ex = SingleThreadedExecutor(context=ros_context)
    made = []

    def build(**params):
        sim = _sim(ros_context, **params)
        probe = Node('probe', context=ros_context)
        ex.add_node(sim)
        ex.add_node(probe)
        made.extend([sim, probe])
        return sim, probe
    yield ex, build
    ex.shutdown()
    for n in made:
        n.destroy_node()


def test_landed_disarmed_then_arm_and_setpoint_take_it_up(rig):
    ex, build = rig
    sim, probe = build(real_time_factor=0.0)
    truth, clock = [], []
    probe.create_subscription(Odometry, 'sim/ground_truth', truth.append, COMMAND_QOS)
    probe.create_subscription(Clock, '/clock', clock.append, COMMAND_QOS)
    pose_pub = probe.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
    _spin_until(ex, lambda: len(truth) >= 20)
    assert sim.sim.firmware.state == 'disarmed'
    z0 = truth[-1].pose.pose.position.z
    assert z0 == pytest.approx(sim.sim.scfg.physics.landing_gear_height_m, abs=0.01)
    res = _call(ex, probe.create_client(SetBool, 'arm'), SetBool.Request(data=True))
    assert res.success and 'idle' in res.message
    t_clock = [c.clock.sec + c.clock.nanosec * 1e-9 for c in clock]
    assert t_clock == sorted(t_clock) and t_clock[-1] > t_clock[0]       # /clock advances
    msg = PoseStamped()
    msg.header.frame_id = 'world'
    msg.pose.position.z = 1.0
    msg.pose.orientation.w = 1.0
    for _ in range(150):                                               # 1.5 s of setpoints
        msg.header.stamp = ns_to_stamp(sim.tick * sim.period_ns)   # the sim time now
        pose_pub.publish(msg)
        n = sim.tick
        _spin_until(ex, lambda: sim.tick >= n + 5)
    assert sim.sim.firmware.state == 'flying'
    assert truth[-1].pose.pose.position.z > 0.3


def test_emergency_stop_latches_motors_off(rig):
    ex, build = rig
    sim, probe = build(real_time_factor=0.0, mission='hover', start_airborne=True)
    _spin_until(ex, lambda: sim.tick >= 50)
    assert sim.sim.firmware.state == 'flying'
    res = _call(ex, probe.create_client(Trigger, 'emergency_stop'), Trigger.Request())
    assert res.success and sim.sim.firmware.state == 'stopped'
    z = sim.sim.ground_truth().position[2]
    _spin_until(ex, lambda: sim.tick >= 250)
    assert sim.sim.ground_truth().position[2] < z - 0.1                 # falls


def test_payload_topic_changes_hover_thrust_by_its_weight(rig):
    ex, build = rig
    sim, probe = build(real_time_factor=0.0, mission='hover', start_airborne=True,
                       mission_duration_s=3600.0)
    pub = probe.create_publisher(Float64, 'sim/payload', COMMAND_QOS)
    thrust = []
    probe.create_subscription(WrenchStamped, 'control/moment',
                              lambda m: thrust.append(m.wrench.force.z), COMMAND_QOS)
    _spin_until(ex, lambda: pub.get_subscription_count() >= 1 and sim.tick >= 250)
    before = sum(thrust[-100:]) / 100
    pub.publish(Float64(data=0.05))
    _spin_until(ex, lambda: sim.sim.plant.payload_kg > 0.0)
    n = sim.tick
    _spin_until(ex, lambda: sim.tick >= n + 1000)                      # 2 s to settle
    after = sum(thrust[-100:]) / 100
    assert sim.sim.plant.payload_kg == pytest.approx(0.05)
    assert after - before == pytest.approx(0.05 * G, rel=0.3)


def test_real_time_factor_one_follows_the_wall_clock(rig):
    """real_time_factor 1 for a wall second: sim time never ahead of the wall clock (one tick
    of slack), and not far behind it — at least half of the wall time since the node started
    (its step costs ~1/45 of real time on CPU, bench_sim, so even a loaded host keeps up;
    a simulator stepping once per timer wake-up or once a second falls far short), and
    within a tick of the pacing reference right after a paced call."""
    ex, build = rig
    sim, _ = build(real_time_factor=1.0)
    t0 = time.perf_counter()
    end = t0 + 1.0
    while time.perf_counter() < end:
        ex.spin_once(timeout_sec=0.01)
    sim._paced()                                   # the timer's callback, as it would run
    now = time.perf_counter()
    sim_s = sim.tick * sim.period_ns * 1e-9
    period_s = sim.period_ns * 1e-9
    wall = now - sim._wall0                        # since the pacing reference (slips moved it)
    assert 0.0 < sim_s <= wall + 2 * period_s
    assert sim_s >= wall - (MAX_CATCH_UP + 1) * period_s
    assert sim_s >= 0.5 * (now - sim._wall_start), (sim_s, now - sim._wall_start)


def test_paced_step_takes_the_answers_that_came_before_it(rig):
    """real_time_factor > 0: an answer DDS already holds goes into the next step — taken in
    the pacing timer's callback, before it steps, not left for the executor's pass after it
    (rclpy runs a ready timer before ready subscriptions). The executor is not spun here."""
    ex, build = rig
    sim, probe = build(real_time_factor=1.0, mission='hover', start_airborne=True)
    pub = probe.create_publisher(WrenchStamped, 'control/l1', COMMAND_QOS)
    topic = sim.resolve_topic_name('control/l1')
    _spin_until(ex, lambda: sim.answer_subs[topic].get_publisher_count() >= 1
                and pub.get_subscription_count() >= 1)
    stamp_ns = sim.tick * sim.period_ns          # the open tick's: what the graph answers
    out = WrenchStamped()
    out.header.stamp = ns_to_stamp(stamp_ns)
    out.header.frame_id = 'base_link'
    out.wrench.torque.y = 1e-4
    pub.publish(out)
    time.sleep(0.05)                             # in DDS, not taken: nothing spins
    tick0, n_lat = sim.tick, len(sim.latency_s[topic])
    assert sim._last_aug_ns['l1'] < stamp_ns
    at_step = []                                 # the answer the firmware had at each step
    step = sim._advance
    sim._advance = lambda: (at_step.append(sim._last_aug_ns['l1']), step())
    sim._paced()                                 # the timer's callback, called as it would be
    del sim._advance
    assert sim.tick > tick0                      # 50 ms due: it stepped
    assert at_step and at_step[0] == stamp_ns    # in the firmware before the first step
    assert len(sim.latency_s[topic]) == n_lat + 1 and stamp_ns in sim._answered[topic]


def test_lockstep_waits_for_a_present_publisher_until_timeout(rig):
    ex, build = rig
    sim, probe = build(real_time_factor=0.0, lockstep_timeout_s=0.2)
    silent = probe.create_publisher(WrenchStamped, 'control/l1', COMMAND_QOS)  # never answers
    sub = sim.answer_subs[sim.resolve_topic_name('control/l1')]
    _spin_until(ex, lambda: sub.get_publisher_count() >= 1)
    tick0, timeouts0 = sim.tick, sim.gate.stats.timeouts
    _spin_until(ex, lambda: sim.gate.stats.timeouts >= timeouts0 + 3)
    # While a silent publisher is matched, the sim steps only when a wait times out.
    assert sim.tick - tick0 <= sim.gate.stats.timeouts - timeouts0 + 1
    silent.destroy()


def test_lockstep_steps_on_each_answer(rig):
    ex, build = rig
    sim, probe = build(real_time_factor=0.0, lockstep_timeout_s=5.0)
    pub = probe.create_publisher(WrenchStamped, 'control/l1', COMMAND_QOS)
    answered = []

    def answer(msg: Imu) -> None:
        out = WrenchStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'base_link'
        pub.publish(out)
        answered.append(msg.header.stamp.nanosec)
    probe.create_subscription(Imu, 'imu', answer, SENSOR_QOS)
    _spin_until(ex, lambda: pub.get_subscription_count() >= 1)
    n0 = sim.tick
    _spin_until(ex, lambda: sim.tick >= n0 + 100)
    assert sim.gate.stats.timeouts == 0
    assert len(answered) >= 99      # every tick but the first (published before matching)


def test_a_tick_without_an_answer_in_the_window_counts_as_unanswered(rig):
    """Every 10th tick left unanswered on control/l1 (the lockstep gives up on it after its
    timeout): once out of the 64-tick window each counts, answered ones do not, and a topic
    without a publisher (control/feedforward) counts nothing."""
    from aerial_manipulator.nodes.sim_node import ANSWER_WINDOW
    ex, build = rig
    sim, probe = build(real_time_factor=0.0, lockstep_timeout_s=0.02)
    pub = probe.create_publisher(WrenchStamped, 'control/l1', COMMAND_QOS)
    skipped = set()

    def answer(msg: Imu) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if (stamp // sim.period_ns) % 10 == 0:
            skipped.add(stamp)
            return
        out = WrenchStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'base_link'
        pub.publish(out)
    probe.create_subscription(Imu, 'imu', answer, SENSOR_QOS)
    _spin_until(ex, lambda: pub.get_subscription_count() >= 1)
    n0 = sim.tick
    _spin_until(ex, lambda: sim.tick >= n0 + ANSWER_WINDOW + 200)
    expired = (sim.tick - ANSWER_WINDOW) * sim.period_ns
    due = sum(1 for s in skipped if s <= expired)
    l1, ff = sim.resolve_topic_name('control/l1'), sim.resolve_topic_name('control/feedforward')
    assert due >= 15
    # the first ticks, published before the probe matched, were not answered either
    assert due <= sim.unanswered[l1] <= due + n0 + 2
    assert sim.unanswered[ff] == 0


def test_lockstep_holds_the_first_tick_until_the_recorders_subscribe(rig):
    """start_hold_matched: the run does not leave its first tick until the named publishers
    have that many matched subscriptions (a recorder then sees the run from its start), and
    the held tick is published again for them; a topic sim_node does not publish, or a
    malformed list, refuses to start."""
    ex, build = rig
    for bad, why in (('sim/nothing=1', 'publishes no'), ('imu', 'not topic=count'),
                     ('imu=0', 'not topic=count'), ('imu=1, imu=2', 'given twice')):
        with pytest.raises(ConfigError, match=why):
            build(real_time_factor=0.0, start_hold_matched=bad)
    sim, probe = build(real_time_factor=0.0, start_hold_matched='sim/ground_truth=1')
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    assert sim.tick <= 1 and not sim._started          # no subscriber yet: held at tick 1
    assert sim.diag.values['hold.waiting'].endswith('sim/ground_truth 0/1')   # and says why
    truth = []
    probe.create_subscription(Odometry, 'sim/ground_truth', truth.append, 10)
    _spin_until(ex, lambda: sim.tick >= 100)
    assert truth and truth[0].header.stamp.sec == 0 and truth[0].header.stamp.nanosec <= 10_000_000

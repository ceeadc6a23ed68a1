"""In-process delivery between the nodes of one process (``runtime/intra.py``).

Real rclpy nodes on a private context: two stand-in graph nodes publish and subscribe one
topic through an :class:`IntraProcessBus`; a plain rclpy node in the same process stands for
everything outside it (it has no bus, so it is reached over DDS only).
"""
from __future__ import annotations

import time
from contextlib import contextmanager

import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message

from aerial_manipulator.runtime import cdr, convert
from aerial_manipulator.runtime.common import COMMAND_QOS, SENSOR_QOS, GraphNode
from aerial_manipulator.runtime.executor import LeanExecutor
from aerial_manipulator.runtime.intra import DRAIN_S, IntraProcessBus

TOPIC = '/intra_test/v'


class Source(GraphNode):
    def __init__(self, *, qos=COMMAND_QOS, **kw) -> None:
        super().__init__('source', **kw)
        self.pub = self.create_publisher(Vector3Stamped, TOPIC, qos)


class Sink(GraphNode):
    def __init__(self, name: str, *, raw: bool, qos=COMMAND_QOS, **kw) -> None:
        super().__init__(name, **kw)
        self.got = []
        self.input = self.subscribe(Vector3Stamped, TOPIC, self.got.append, qos=qos, raw=raw)


def _msg(stamp_ns: int, x: float) -> Vector3Stamped:
    return convert.vector3_msg(stamp_ns, (x, 0.0, 0.0))


def _spin_until(ex, cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.01)
    return cond()


@contextmanager
def _spinning(ctx, *nodes):
    """A lean executor over ``nodes``; on leaving it is shut down and the nodes destroyed."""
    ex = LeanExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    try:
        yield ex
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()


def _vector_x(item) -> float:
    if isinstance(item, (bytes, cdr.Encoded)):
        return float(convert.vector3_from_cdr(item, limit=1e9).vector[0])
    return item.vector.x


@pytest.mark.parametrize('source_first', [True, False])
def test_a_topic_published_in_the_process_is_delivered_without_dds(ros_context, source_first):
    bus = IntraProcessBus()
    make_src = lambda: Source(context=ros_context, intra_process=bus)  # noqa: E731
    if source_first:
        src = make_src()
    raw = Sink('raw_sink', raw=True, context=ros_context, intra_process=bus)
    obj = Sink('msg_sink', raw=False, context=ros_context, intra_process=bus)
    if not source_first:
        src = make_src()
    with _spinning(ros_context, src, raw, obj) as ex:
        # Served by the bus: no DDS reader left, the publisher knows its two local readers.
        for sink in (raw, obj):
            assert sink.input.in_process and sink.input.subscription is None
            assert all(s.topic_name != TOPIC for s in sink.subscriptions)
            assert sink.input.get_publisher_count() == 1
        assert src.pub.intra_process_subscription_count() == 2
        assert bus.topics() == {TOPIC: 2}
        # Encoded CDR and message objects, alternately: each sink gets every one, in order,
        # in the form it asked for (the same Encoded / the same message where the forms
        # agree: a graph node's raw subscription decodes an Encoded without its bytes);
        # 10 = the sinks' depth (COMMAND_QOS), all queued before the first drain.
        sent = []
        for k in range(1, 11):
            m = _msg(k * 2_000_000, float(k))
            item = convert.vector3_cdr(k * 2_000_000, (float(k), 0.0, 0.0)) if k % 2 else m
            sent.append(item)
            src.pub.publish(item)
        assert _spin_until(ex, lambda: len(raw.got) == 10 and len(obj.got) == 10)
        assert all(isinstance(g, cdr.Encoded) for g in raw.got[0::2])
        assert all(isinstance(g, bytes) for g in raw.got[1::2])
        assert all(isinstance(g, Vector3Stamped) for g in obj.got)
        assert [_vector_x(g) for g in raw.got] == [float(k) for k in range(1, 11)]
        assert [g.vector.x for g in obj.got] == [float(k) for k in range(1, 11)]
        assert raw.got[0] is sent[0] and obj.got[1] is sent[1]
        assert raw.got[1] == serialize_message(sent[1])
        assert obj.got[0] == deserialize_message(bytes(sent[0]), Vector3Stamped)
        assert bus.delivered == 20


def test_a_raw_callback_that_is_not_a_graph_input_gets_bytes(ros_context):
    """A raw subscription made with create_subscription (a recorder's, writing what it gets
    to a bag) is handed the bytes of an Encoded, not the Encoded."""
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    node = GraphNode('plain_raw', context=ros_context, intra_process=bus)
    got = []
    node.create_subscription(Vector3Stamped, TOPIC, got.append, COMMAND_QOS, raw=True)
    with _spinning(ros_context, src, node) as ex:
        assert bus.topics() == {TOPIC: 1}              # served in-process, not over DDS
        m = convert.vector3_cdr(3_000_000, (3.0, 0.0, 0.0))
        src.pub.publish(m)
        assert _spin_until(ex, lambda: len(got) == 1)
        assert got == [bytes(m)] and type(got[0]) is bytes


def test_subscribers_outside_the_process_still_receive_every_message(ros_context):
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=True, context=ros_context, intra_process=bus)
    outside = rclpy.create_node('outside', context=ros_context)
    heard = []
    outside.create_subscription(Vector3Stamped, TOPIC, heard.append, COMMAND_QOS)
    with _spinning(ros_context, src, sink, outside) as ex:
        assert _spin_until(ex, lambda: src.pub.get_subscription_count() == 1)
        for k in range(1, 11):
            src.pub.publish(convert.vector3_cdr(k * 1_000_000, (float(k), 0.0, 0.0)))
        assert _spin_until(ex, lambda: len(heard) == 10 and len(sink.got) == 10)
        assert [m.vector.x for m in heard] == [float(k) for k in range(1, 11)]
        # get_subscription_count stays rclpy's (DDS readers): the local one is not in it.
        assert src.pub.get_subscription_count() == 1


def test_a_subscription_dds_would_not_match_stays_on_dds(ros_context):
    """A reliable reader never matches a best-effort writer; in-process it must not either."""
    bus = IntraProcessBus()
    src = Source(qos=SENSOR_QOS, context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, qos=COMMAND_QOS, context=ros_context, intra_process=bus)
    try:
        assert not sink.input.in_process
        assert src.pub.intra_process_subscription_count() == 0
        assert bus.topics() == {}
    finally:
        src.destroy_node()
        sink.destroy_node()


def test_when_the_local_publisher_goes_the_subscription_returns_to_dds(ros_context):
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, context=ros_context, intra_process=bus)
    assert sink.input.in_process
    src.destroy_node()
    assert not sink.input.in_process and bus.topics() == {}
    outside = rclpy.create_node('outside', context=ros_context)
    pub = outside.create_publisher(Vector3Stamped, TOPIC, COMMAND_QOS)
    ex = LeanExecutor(context=ros_context)
    ex.add_node(sink)
    ex.add_node(outside)
    try:
        assert _spin_until(ex, lambda: pub.get_subscription_count() == 1)
        pub.publish(_msg(5_000_000, 7.0))
        assert _spin_until(ex, lambda: len(sink.got) == 1)
        assert sink.got[0].vector.x == 7.0
    finally:
        ex.shutdown()
        sink.destroy_node()
        outside.destroy_node()


def test_a_publisher_outside_the_process_is_reported_unheard(ros_context):
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, context=ros_context, intra_process=bus)
    outside = rclpy.create_node('outside', context=ros_context)
    outside.create_publisher(Vector3Stamped, TOPIC, COMMAND_QOS)
    key = f'intra_process.unheard.{TOPIC}'
    with _spinning(ros_context, src, sink, outside) as ex:
        assert _spin_until(ex, lambda: sink.count_publishers(TOPIC) == 2)
        status = {kv.key: kv.value for kv in sink.diag.status().values}
        assert status[key] == '1'
        assert 'unheard' in sink.diag.status().message


class Echo(GraphNode):
    """Answers every message on ``inp`` with one on ``out``: two of them chain forever."""

    def __init__(self, name: str, inp: str, out: str, **kw) -> None:
        super().__init__(name, **kw)
        self.pub = self.create_publisher(Vector3Stamped, out, COMMAND_QOS)
        self.n = 0
        self.subscribe(Vector3Stamped, inp, self.on_msg, qos=COMMAND_QOS, raw=True)

    def on_msg(self, data: bytes) -> None:
        self.n += 1
        self.pub.publish(convert.vector3_cdr(self.n, (0.0, 0.0, 0.0)))


def test_an_endless_chain_of_local_messages_leaves_the_executor_its_timers(ros_context):
    bus = IntraProcessBus()
    a = Echo('echo_a', '/intra_test/a', '/intra_test/b', context=ros_context,
             intra_process=bus)
    b = Echo('echo_b', '/intra_test/b', '/intra_test/a', context=ros_context,
             intra_process=bus)
    fired = []
    a.steady_timer(0.01, lambda: fired.append(time.monotonic()))
    with _spinning(ros_context, a, b) as ex:
        a.pub.publish(convert.vector3_cdr(1, (0.0, 0.0, 0.0)))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.5:
            ex.spin_once(timeout_sec=0.01)
        assert a.n + b.n > 1000 and bus.pending > 0    # the chain never ran dry
        assert len(fired) >= 5                         # and the 100 Hz timer still ran
        assert DRAIN_S <= 0.01


def test_composed_delivers_in_process_unless_told_not_to(ros_context):
    """``composed`` says what it delivers in-process; ``--intra-process off`` sends it through
    DDS; a wrong value is refused, naming the flag."""
    import signal
    import subprocess

    from conftest import child_env, executable
    from diagnostic_msgs.msg import DiagnosticArray
    probe = rclpy.create_node('intra_probe', context=ros_context)
    seen = []
    probe.create_subscription(DiagnosticArray, '/diagnostics',
                              lambda m: seen.extend(s.name for s in m.status), COMMAND_QOS)
    ex = LeanExecutor(context=ros_context)
    ex.add_node(probe)

    def run(*flags) -> str:
        seen.clear()
        p = subprocess.Popen([executable('composed'), '--nodes',
                              'accel_estimator_node,feedforward_node', *flags],
                             env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        try:   # spinning once its nodes publish /diagnostics (a SIGINT before is no clean stop)
            assert _spin_until(ex, lambda: '/feedforward_node' in seen, 30.0), \
                'composed did not start'
        finally:
            p.send_signal(signal.SIGINT)
            _, err = p.communicate(timeout=30)
        assert p.returncode == 0, err
        _spin_until(ex, lambda: probe.count_publishers('/control/feedforward') == 0, 10.0)
        return err

    try:
        assert 'in-process delivery: /angular_acceleration (x1)' in run()
        assert 'in-process delivery' not in run('--intra-process', 'off')
        bad = subprocess.run([executable('composed'), '--intra-process', 'maybe'],
                             env=child_env(), capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and '--intra-process' in bad.stderr
    finally:
        ex.shutdown()
        probe.destroy_node()


class Relay(GraphNode):
    """Logs each message on ``/intra_test/x`` and publishes one on ``/intra_test/y``."""

    def __init__(self, log: list, **kw) -> None:
        super().__init__('relay', **kw)
        self.log = log
        self.pub = self.create_publisher(Vector3Stamped, '/intra_test/y', COMMAND_QOS)
        self.subscribe(Vector3Stamped, '/intra_test/x', self.on_x, qos=COMMAND_QOS)

    def on_x(self, msg) -> None:
        self.log.append(('relay', msg.vector.x))
        self.pub.publish(msg)


def test_what_a_callback_publishes_is_delivered_before_the_rest_of_the_queue(ros_context):
    bus = IntraProcessBus()
    log = []
    src = Source(context=ros_context, intra_process=bus)   # publishes TOPIC; unused here
    x_pub = src.create_publisher(Vector3Stamped, '/intra_test/x', COMMAND_QOS)
    relay = Relay(log, context=ros_context, intra_process=bus)
    sink = GraphNode('y_sink', context=ros_context, intra_process=bus)
    sink.subscribe(Vector3Stamped, '/intra_test/y', lambda m: log.append(('sink', m.vector.x)),
                   qos=COMMAND_QOS)
    with _spinning(ros_context, src, relay, sink) as ex:
        x_pub.publish(_msg(1, 1.0))
        x_pub.publish(_msg(2, 2.0))
        assert _spin_until(ex, lambda: len(log) == 4)
        # depth first; breadth first would give relay 1, relay 2, sink 1, sink 2
        assert log == [('relay', 1.0), ('sink', 1.0), ('relay', 2.0), ('sink', 2.0)]


def test_a_destroyed_node_gets_nothing_more_and_its_publisher_delivers_nothing(ros_context):
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, context=ros_context, intra_process=bus)
    other = Sink('other', raw=False, context=ros_context, intra_process=bus)
    ex = LeanExecutor(context=ros_context)
    for n in (src, sink, other):
        ex.add_node(n)
    try:
        src.pub.publish(_msg(1, 1.0))          # queued for both sinks
        sink.destroy_node()
        assert _spin_until(ex, lambda: len(other.got) == 1)
        ex.spin_once(timeout_sec=0.05)
        assert sink.got == [] and bus.pending == 0
        pub = src.pub
        src.destroy_node()
        assert pub._local == () and bus.topics() == {}
    finally:
        ex.shutdown()
        other.destroy_node()


def test_an_input_keeps_its_depth_as_keep_last_would(ros_context):
    """More published than the input's depth before it is drained: the oldest go, counted."""
    from rclpy.qos import QoSProfile
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, qos=QoSProfile(depth=5), context=ros_context,
                intra_process=bus)
    with _spinning(ros_context, src, sink) as ex:
        for k in range(1, 21):
            src.pub.publish(_msg(k, float(k)))
        assert _spin_until(ex, lambda: bus.pending == 0)
        assert [m.vector.x for m in sink.got] == [16.0, 17.0, 18.0, 19.0, 20.0]
        assert sink.input.dropped == 15
        assert sink.diag.events[f'intra_process_dropped.{TOPIC}'] == 15


def test_a_publish_from_another_thread_is_delivered_and_wakes_the_executor(ros_context):
    import threading

    from rclpy.qos import QoSProfile
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=True, qos=QoSProfile(depth=1000), context=ros_context,
                intra_process=bus)
    with _spinning(ros_context, src, sink) as ex:
        src.pub.publish(_msg(1, 0.0))         # a first drain on this (the executor) thread
        assert _spin_until(ex, lambda: len(sink.got) == 1)

        def burst():
            for k in range(2, 202):
                src.pub.publish(convert.vector3_cdr(k, (float(k), 0.0, 0.0)))
        t = threading.Thread(target=burst)
        t.start()
        end = time.monotonic() + 10.0
        while (t.is_alive() or len(sink.got) < 201) and time.monotonic() < end:
            ex.spin_once(timeout_sec=1.0)     # a long wait: only the guard can end it early
        t.join()
        assert [_vector_x(g) for g in sink.got[1:]] == [float(k) for k in range(2, 202)]
        assert bus._guard is not None          # the other thread's posts took the guard path


def test_wrong_message_type_is_refused_as_by_rclpy(ros_context):
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, context=ros_context, intra_process=bus)
    try:
        with pytest.raises(TypeError, match='Vector3Stamped'):
            src.pub.publish('not a message')
        assert bus.pending == 0
    finally:
        src.destroy_node()
        sink.destroy_node()


def test_use_sim_time_off_and_on_again_leaves_one_clock_input(ros_context):
    """rclpy's TimeSource destroys and re-creates its /clock subscription when use_sim_time
    changes; served in-process, the node must end with exactly one /clock input."""
    from rosgraph_msgs.msg import Clock as ClockMsg
    from rclpy.parameter import Parameter

    from aerial_manipulator.runtime.common import COMMAND_QOS as QOS
    bus = IntraProcessBus()
    clock_src = GraphNode('clock_src', context=ros_context, intra_process=bus)
    clock_pub = clock_src.create_publisher(ClockMsg, '/clock', QOS)
    node = GraphNode('timed', context=ros_context, intra_process=bus,
                     parameter_overrides=[Parameter('use_sim_time', value=True)])

    def clocks():
        return [i for i in node.inputs if i.topic_name == '/clock']
    with _spinning(ros_context, clock_src, node) as ex:
        assert len(clocks()) == 1 and clocks()[0].in_process
        node.set_parameters([Parameter('use_sim_time', value=False)])
        assert clocks() == [] and bus.topics().get('/clock') is None
        node.set_parameters([Parameter('use_sim_time', value=True)])
        assert len(clocks()) == 1 and clocks()[0].in_process
        clock_pub.publish(ClockMsg(clock=convert.ns_to_stamp(7_000_000_000)))
        assert _spin_until(ex, lambda: node.now_ns() == 7_000_000_000)


def test_what_a_timer_publishes_is_delivered_in_the_same_executor_pass(ros_context):
    """The lean executor drains what a callback posted right after it, not after another
    wait (that round trip was ~0.1 ms a tick between sim_node's publishing and the graph)."""
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink', raw=False, context=ros_context, intra_process=bus)
    fired = []

    def tick() -> None:
        if not fired:
            fired.append(True)
            src.pub.publish(_msg(1, 3.0))
    src.steady_timer(0.01, tick)
    with _spinning(ros_context, src, sink) as ex:
        end = time.monotonic() + 5.0
        while not fired and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.5)
        assert fired and [m.vector.x for m in sink.got] == [3.0]   # no second spin needed


def test_composed_lockstep_delivers_every_vicon_pose(ros_context):
    """sim_node steps the next lockstep tick after what is queued, not ahead of it: stepping
    inside the answer's callback would leave the poses it publishes after the imu queued for
    good."""
    from rclpy.parameter import Parameter

    from aerial_manipulator.runtime import registry
    from aerial_manipulator.harness.graph_run import CONFIGURATIONS, node_params
    params = node_params(CONFIGURATIONS[2], lockstep_timeout_s=1.0)
    params['sim_node'] = {'real_time_factor': 0.0, 'mission': 'hover',
                          'start_airborne': True, 'mission_duration_s': 4.0}
    bus = IntraProcessBus()
    nodes = [registry.load(name)(context=ros_context, intra_process=bus,
                                 parameter_overrides=[Parameter(k, value=v)
                                                      for k, v in p.items()])
             for name, p in params.items()]
    mocap, sim = nodes[0], nodes[-1]
    with _spinning(ros_context, *nodes) as ex:
        assert _spin_until(ex, lambda: sim.tick >= 500, 60.0)
        got = mocap.diag._inputs['mocap/pose'].received
        sent = sim.tick * sim.period_ns * 1e-9 * 240.0     # Vicon at 240 Hz
        assert got >= sent - 5, (got, sent)
        assert bus.pending < 20
        assert sim.gate.stats.timeouts == 0


def test_a_volatile_publisher_with_no_subscriber_skips_dds(ros_context, monkeypatch):
    """Nobody in the process or outside: a volatile publisher does not hand the message to
    DDS (no reader to send it to, nor a history for a later one); a transient-local one
    does (its late joiners get it); once a DDS reader matches, the volatile one publishes."""
    from rclpy.publisher import Publisher
    from rclpy.qos import DurabilityPolicy, QoSProfile
    handed = []
    real = Publisher.publish
    ours = (TOPIC, '/intra_test/latched')
    monkeypatch.setattr(Publisher, 'publish', lambda self, msg: (
        handed.append(self.topic_name) if self.topic_name in ours else None, real(self, msg)))
    node = GraphNode('lonely', context=ros_context)
    volatile = node.create_publisher(Vector3Stamped, TOPIC, COMMAND_QOS)
    latched = node.create_publisher(Vector3Stamped, '/intra_test/latched',
                                     QoSProfile(depth=1,
                                                durability=DurabilityPolicy.TRANSIENT_LOCAL))
    outside = rclpy.create_node('outside', context=ros_context)
    try:
        volatile.publish(convert.vector3_cdr(1, (0.0, 0.0, 0.0)))
        latched.publish(convert.vector3_cdr(1, (0.0, 0.0, 0.0)))
        assert handed == ['/intra_test/latched']
        with pytest.raises(TypeError):                 # the type is checked all the same
            volatile.publish('not a message')
        heard = []
        outside.create_subscription(Vector3Stamped, TOPIC, heard.append, COMMAND_QOS)
        end = time.monotonic() + 5.0
        while volatile.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.01)
        volatile.publish(convert.vector3_cdr(2, (2.0, 0.0, 0.0)))
        assert handed == ['/intra_test/latched', TOPIC]
    finally:
        outside.destroy_node()
        node.destroy_node()


def test_take_received_runs_the_callback_on_what_dds_already_holds(ros_context):
    """Input.take_received, outside the executor: every received message in order, through the
    node's guarded callback (counted), then nothing; an in-process input has nothing waiting."""
    src = Source(context=ros_context)                  # no bus: over DDS
    sink = Sink('sink', raw=True, context=ros_context)
    with _spinning(ros_context, src, sink) as ex:
        assert _spin_until(ex, lambda: src.pub.get_subscription_count() == 1
                           and sink.input.get_publisher_count() == 1)
        for k in range(1, 6):
            src.pub.publish(convert.vector3_cdr(k * 1_000_000, (float(k), 0.0, 0.0)))
        took, deadline = 0, time.monotonic() + 5.0
        while took < 5 and time.monotonic() < deadline:   # not spun: taken here only
            took += sink.input.take_received()
            time.sleep(0.01)
        assert took == 5
        assert [_vector_x(g) for g in sink.got] == [1.0, 2.0, 3.0, 4.0, 5.0]
        assert all(type(g) is bytes for g in sink.got)
        assert sink.diag._inputs[TOPIC].received == 5
        assert sink.input.take_received() == 0
        ex.spin_once(timeout_sec=0.05)                 # the executor finds nothing left
        assert len(sink.got) == 5
        for k in range(6, 9):
            src.pub.publish(convert.vector3_cdr(k * 1_000_000, (float(k), 0.0, 0.0)))
        counts, deadline = [], time.monotonic() + 5.0
        while sum(counts) < 3 and time.monotonic() < deadline:
            counts.append(sink.input.take_received(limit=2))
            time.sleep(0.01)
        assert sum(counts) == 3 and max(counts) <= 2
        assert [_vector_x(g) for g in sink.got][5:] == [6.0, 7.0, 8.0]
        inp = sink.input
        sink.destroy_subscription(inp.created_with)      # destroyed: nothing to take
        assert inp.take_received() == 0
    bus = IntraProcessBus()
    src = Source(context=ros_context, intra_process=bus)
    sink = Sink('sink2', raw=True, context=ros_context, intra_process=bus)
    with _spinning(ros_context, src, sink):
        src.pub.publish(convert.vector3_cdr(1_000_000, (1.0, 0.0, 0.0)))
        assert sink.input.in_process and sink.input.take_received() == 0


def test_accel_estimator_follows_an_applied_publisher_in_the_process(ros_context):
    """Composed: the estimator drops its control/feedforward input (served in-process) once a
    node of the process publishes control/feedforward_applied, and takes it up again, served
    in-process, when that node goes."""
    from geometry_msgs.msg import WrenchStamped
    from aerial_manipulator.nodes.accel_estimator_node import (APPLIED, APPLIED_LIVE_S,
                                                               FEEDFORWARD, FOLLOW_PERIOD_S,
                                                               AccelEstimatorNode)
    bus = IntraProcessBus()
    ff = GraphNode('ff_stand_in', context=ros_context, intra_process=bus)
    ff.create_publisher(WrenchStamped, FEEDFORWARD, COMMAND_QOS)
    acc = AccelEstimatorNode(context=ros_context, intra_process=bus)
    vehicle = GraphNode('vehicle_stand_in', context=ros_context, intra_process=bus)
    ex = LeanExecutor(context=ros_context)
    for n in (ff, acc, vehicle):
        ex.add_node(n)
    try:
        assert acc._ff_input is not None and acc._ff_input.in_process   # nobody applies yet
        pub = vehicle.create_publisher(WrenchStamped, APPLIED, COMMAND_QOS)
        k = [0]

        def feed() -> bool:
            k[0] += 1
            pub.publish(convert.wrench_cdr(k[0] * 2_000_000, convert.ZERO3, convert.ZERO3))
            return acc._ff_input is None
        assert _spin_until(ex, feed, 10 * FOLLOW_PERIOD_S + 5.0)
        assert acc.diag.values['feedforward_from'] == APPLIED
        assert bus.topics().get(acc.resolve_topic_name(FEEDFORWARD)) is None
        ex.remove_node(vehicle)
        vehicle.destroy_node()
        assert _spin_until(ex, lambda: acc._ff_input is not None,
                           APPLIED_LIVE_S + 10 * FOLLOW_PERIOD_S + 5.0)
        assert acc._ff_input.in_process
        assert acc.diag.values['feedforward_from'] == FEEDFORWARD
    finally:
        ex.shutdown()
        for n in (ff, acc):
            n.destroy_node()

"""LeanExecutor keeps rclpy's single-threaded contract for what the graph uses.

Each test drives one kind of entity through it — subscription, timer, service (a parameter
set through the node's own parameter service, from a client on another executor), guard
condition, QoS-event waitable — and the cases it must hand to rclpy's implementation (a
service client, a coroutine callback), plus entities created and destroyed while spinning.
"""
from __future__ import annotations

import time

import pytest
import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32

from aerial_manipulator.runtime.executor import LeanExecutor

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


def spin_until(ex, cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.01)
    return cond()


@pytest.fixture
def lean(ros_context):
    ex = LeanExecutor(context=ros_context)
    yield ex
    ex.shutdown()


def _matched(ex, pub, n=1):
    return spin_until(ex, lambda: pub.get_subscription_count() >= n)


def test_subscription_delivers_every_message_in_order(ros_context, lean):
    node = Node('lean_sub', context=ros_context)
    got = []
    node.create_subscription(Int32, 'numbers', lambda m: got.append(m.data), RELIABLE)
    pub = node.create_publisher(Int32, 'numbers', RELIABLE)
    lean.add_node(node)
    assert _matched(lean, pub)
    for i in range(40):
        pub.publish(Int32(data=i))
    assert spin_until(lean, lambda: len(got) == 40)
    assert got == list(range(40))
    node.destroy_node()


def test_timer_runs_at_its_period_and_cancel_stops_it(ros_context, lean):
    node = Node('lean_timer', context=ros_context)
    ticks = []
    tmr = node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    lean.add_node(node)
    assert spin_until(lean, lambda: len(ticks) >= 10)
    tmr.cancel()
    n = len(ticks)
    end = time.monotonic() + 0.1
    while time.monotonic() < end:
        lean.spin_once(timeout_sec=0.01)
    assert len(ticks) == n            # a cancelled timer is in the wait set but not run
    node.destroy_node()


def test_parameter_service_answers_a_client_on_another_executor(ros_context, lean):
    node = Node('lean_params', context=ros_context)
    node.declare_parameter('gain', 1.0)
    lean.add_node(node)
    caller = Node('lean_caller', context=ros_context)
    client = caller.create_client(SetParameters, '/lean_params/set_parameters')
    other = SingleThreadedExecutor(context=ros_context)
    other.add_node(caller)
    assert spin_until(lean, lambda: client.service_is_ready())
    fut = client.call_async(SetParameters.Request(
        parameters=[Parameter('gain', value=2.5).to_parameter_msg()]))
    end = time.monotonic() + 5.0
    while not fut.done() and time.monotonic() < end:
        lean.spin_once(timeout_sec=0.01)      # the service side
        other.spin_once(timeout_sec=0.0)      # the client side
    assert fut.done() and fut.result().results[0].successful
    assert node.get_parameter('gain').value == 2.5
    other.shutdown()
    caller.destroy_node()
    node.destroy_node()


def test_guard_condition_callback_runs_once_per_trigger(ros_context, lean):
    node = Node('lean_guard', context=ros_context)
    calls = []
    gc = node.create_guard_condition(lambda: calls.append(1))
    lean.add_node(node)
    gc.trigger()
    assert spin_until(lean, lambda: len(calls) == 1)
    for _ in range(5):
        lean.spin_once(timeout_sec=0.01)
    assert len(calls) == 1
    node.destroy_node()


def test_incompatible_qos_event_of_a_plain_node_still_reaches_its_handler(ros_context, lean):
    """rclpy's QoS-event handlers are waitables: the lean path runs them itself."""
    from rclpy.event_handler import SubscriptionEventCallbacks
    node = Node('lean_events', context=ros_context)
    events = []
    node.create_subscription(Int32, 'qos_clash', lambda m: None, RELIABLE,
                             event_callbacks=SubscriptionEventCallbacks(
                                 incompatible_qos=lambda e: events.append(e)))
    node.create_publisher(Int32, 'qos_clash', BEST_EFFORT)
    lean.add_node(node)
    assert spin_until(lean, lambda: events)
    node.destroy_node()


def test_a_node_with_a_client_falls_back_to_rclpy_and_still_works(ros_context, lean):
    node = Node('lean_fallback', context=ros_context)
    node.declare_parameter('x', 0)
    client = node.create_client(SetParameters, '/lean_fallback/set_parameters')
    lean.add_node(node)
    assert spin_until(lean, lambda: client.service_is_ready())
    fut = client.call_async(SetParameters.Request(
        parameters=[Parameter('x', value=7).to_parameter_msg()]))
    lean.spin_until_future_complete(fut, timeout_sec=5.0)
    assert fut.done() and node.get_parameter('x').value == 7
    node.destroy_node()


def test_coroutine_callback_completes_as_a_task(ros_context, lean):
    node = Node('lean_async', context=ros_context)
    done = []

    async def cb(msg):
        done.append(msg.data)
    node.create_subscription(Int32, 'async_in', cb, RELIABLE)
    pub = node.create_publisher(Int32, 'async_in', RELIABLE)
    lean.add_node(node)
    assert _matched(lean, pub)
    pub.publish(Int32(data=3))
    assert spin_until(lean, lambda: done == [3])
    node.destroy_node()


def test_entities_created_and_destroyed_while_spinning(ros_context, lean):
    node = Node('lean_dynamic', context=ros_context)
    a, b = [], []
    pub = node.create_publisher(Int32, 'dyn', RELIABLE)
    sub_a = node.create_subscription(Int32, 'dyn', lambda m: a.append(m.data), RELIABLE)
    lean.add_node(node)
    assert _matched(lean, pub)
    pub.publish(Int32(data=1))
    assert spin_until(lean, lambda: a == [1])
    node.create_subscription(Int32, 'dyn', lambda m: b.append(m.data), RELIABLE)
    node.destroy_subscription(sub_a)
    assert spin_until(lean, lambda: pub.get_subscription_count() == 1)
    pub.publish(Int32(data=2))
    assert spin_until(lean, lambda: b == [2])
    assert a == [1]
    node.destroy_node()


def test_callback_exception_propagates_out_of_spin_once(ros_context, lean):
    node = Node('lean_raise', context=ros_context)

    def boom():
        raise RuntimeError('from a timer')
    node.create_timer(0.001, boom)
    lean.add_node(node)
    with pytest.raises(RuntimeError, match='from a timer'):
        for _ in range(200):
            lean.spin_once(timeout_sec=0.01)
    node.destroy_node()


def test_shutdown_of_the_context_ends_spin(ros_domain):
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    ex = LeanExecutor(context=ctx)
    node = Node('lean_stop', context=ctx)
    node.create_timer(0.01, lambda: rclpy.shutdown(context=ctx))
    ex.add_node(node)
    t0 = time.monotonic()
    ex.spin()          # returns once the context is shut down (rclpy raises nothing here)
    assert time.monotonic() - t0 < 5.0
    ex.shutdown()
    node.destroy_node()


def test_a_stop_during_a_callback_joins_the_signal_thread_before_the_executor_goes(
        ros_context, monkeypatch):
    """SIGINT landing in a callback: Python raises KeyboardInterrupt there at once, while
    rclpy's signal thread may still be about to trigger the executor's SIGINT guard
    condition. spin_nodes must uninstall the handlers (which joins that thread) while that
    guard condition still exists, and only then shut the executor down; in the other order
    the thread can trigger a destroyed guard condition and the process hangs at exit."""
    from aerial_manipulator.runtime import common
    ex = LeanExecutor(context=ros_context)
    order = []

    def uninstall():
        order.append(('uninstall', ex._sigint_gc is not None))
    monkeypatch.setattr(common, 'uninstall_signal_handlers', uninstall)
    real_shutdown = ex.shutdown

    def shutdown(timeout_sec=None):
        order.append(('shutdown', ex._sigint_gc is not None))
        return real_shutdown(timeout_sec)
    monkeypatch.setattr(ex, 'shutdown', shutdown)
    monkeypatch.setattr(common.rclpy, 'try_shutdown', lambda: order.append(('rclpy', None)))
    node = Node('lean_interrupted', context=ros_context)

    def interrupted():
        raise KeyboardInterrupt
    node.create_timer(0.001, interrupted)
    common.spin_nodes([node], executor=ex)      # returns: the interrupt is the clean stop
    assert order == [('uninstall', True), ('shutdown', True), ('rclpy', None)]
    assert ex._sigint_gc is None


def test_services_join_the_wait_set_at_their_cadence_and_still_answer(ros_context, lean,
                                                                      monkeypatch):
    """Under a ~1 kHz stream (a timer publishing to the node's own subscription) the
    parameter services are in the wait set at most once per SERVICE_POLL_S (bound: elapsed /
    SERVICE_POLL_S + 2 fills with them; with them in every wait set it would be every
    wake-up, ~1000/s), and a parameter set from another executor is still answered."""
    from aerial_manipulator.runtime import executor
    fills = []
    fill = executor._Plan.fill
    monkeypatch.setattr(executor._Plan, 'fill', lambda self, with_services: (
        fills.append(with_services), fill(self, with_services))[1])
    node = Node('lean_cadence', context=ros_context)
    node.declare_parameter('gain', 1.0)
    got = []
    pub = node.create_publisher(Int32, 'tick', RELIABLE)
    node.create_subscription(Int32, 'tick', lambda m: got.append(m.data), RELIABLE)
    node.create_timer(0.001, lambda: pub.publish(Int32(data=len(got))))
    lean.add_node(node)
    caller = Node('lean_cadence_caller', context=ros_context)
    client = caller.create_client(SetParameters, '/lean_cadence/set_parameters')
    other = SingleThreadedExecutor(context=ros_context)
    other.add_node(caller)
    assert spin_until(lean, lambda: client.service_is_ready() and len(got) > 10)
    fills.clear()
    start = time.monotonic()
    fut = client.call_async(SetParameters.Request(
        parameters=[Parameter('gain', value=2.5).to_parameter_msg()]))
    while time.monotonic() - start < 1.0:
        lean.spin_once(timeout_sec=0.01)
        other.spin_once(timeout_sec=0.0)
    elapsed = time.monotonic() - start
    assert fut.done() and fut.result().results[0].successful
    assert node.get_parameter('gain').value == 2.5
    with_services = sum(fills)
    print(f'{len(fills)} wake-ups in {elapsed:.2f} s, {with_services} with the services')
    assert 1 <= with_services <= elapsed / executor.SERVICE_POLL_S + 2
    other.shutdown()
    caller.destroy_node()
    node.destroy_node()

"""The ground station's arming call through the bridge's ``arm`` service
(``harness.bridge_graph.arm``), against a service answering as ``bridge_node`` does."""
from __future__ import annotations

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import SetBool

from aerial_manipulator.harness.bridge_graph import arm
from aerial_manipulator.harness.procs import ProcessError, ProcessGroup
from aerial_manipulator.nodes.bridge_node import NO_ANSWER


def _arming(ros_context, tmp_path, answers):
    """Call ``arm`` against an ``arm`` service replying ``answers`` in turn (success,
    message); returns arm's result or its error, and the requests the service saw."""
    vehicle, station = Node('bridge', context=ros_context), Node('station', context=ros_context)
    seen = []

    def on_arm(request, response):
        seen.append(request.data)
        response.success, response.message = answers[min(len(seen), len(answers)) - 1]
        return response
    vehicle.create_service(SetBool, 'arm', on_arm)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (vehicle, station):
        ex.add_node(n)
    try:
        try:
            return arm(station, lambda dt: ex.spin_once(timeout_sec=dt),
                       ProcessGroup(tmp_path / 'logs')), seen
        except ProcessError as exc:
            return exc, seen
    finally:
        ex.shutdown()
        vehicle.destroy_node()
        station.destroy_node()


def test_an_unanswered_request_is_sent_again(ros_context, tmp_path):
    got, seen = _arming(ros_context, tmp_path, [(False, NO_ANSWER), (False, NO_ANSWER),
                                                (True, 'accepted=True armed=True')])
    assert got == 'accepted=True armed=True' and seen == [True, True, True]


def test_a_refusal_with_a_reason_raises_at_once(ros_context, tmp_path):
    got, seen = _arming(ros_context, tmp_path, [(False, 'accepted=False armed=False')])
    assert isinstance(got, ProcessError) and seen == [True]
    assert str(got) == 'arm(True) refused: accepted=False armed=False'


def test_a_vehicle_that_never_answers_is_asked_three_times(ros_context, tmp_path):
    got, seen = _arming(ros_context, tmp_path, [(False, NO_ANSWER)])
    assert isinstance(got, ProcessError) and seen == [True, True, True]
    assert str(got) == f'arm(True) refused: {NO_ANSWER} (3 attempts)'


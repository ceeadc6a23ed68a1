"""Typed node parameters: an integer for a double is that double; other mismatches refused."""
import pytest
from rclpy.parameter import Parameter

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.nodes.mocap_node import MocapNode
from aerial_manipulator.runtime.params import coerce


def _node(ctx, **overrides):
    return MocapNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                       for k, v in overrides.items()])


def test_coerce_only_int_to_double():
    assert coerce(0, Parameter.Type.DOUBLE) == 0.0 and type(coerce(0, Parameter.Type.DOUBLE)) is float
    assert coerce(True, Parameter.Type.DOUBLE) is True          # a bool stays a bool (refused)
    assert coerce(3, Parameter.Type.INTEGER) == 3 and type(coerce(3, Parameter.Type.INTEGER)) is int
    assert coerce(2.5, Parameter.Type.INTEGER) == 2.5           # no rounding: refused later


def test_integer_override_and_runtime_set_become_doubles(ros_context):
    """-p stale_rate_hz:=20 (an integer, as DESIGN.md writes real_time_factor 0): declared as
    the double 20.0, in force; a runtime set of the integer 30 gives 30.0; the ROS type stays
    DOUBLE throughout."""
    node = _node(ros_context, stale_rate_hz=20)
    try:
        p = node.get_parameter('stale_rate_hz')
        assert p.type_ == Parameter.Type.DOUBLE and p.value == 20.0
        assert node.params.stale_rate_hz == 20.0 and type(node.params.stale_rate_hz) is float
        assert node._stale_timer.timer_period_ns == 50_000_000
        r = node.set_parameters([Parameter('stale_rate_hz', value=30)])[0]
        assert r.successful, r.reason
        p = node.get_parameter('stale_rate_hz')
        assert p.type_ == Parameter.Type.DOUBLE and p.value == 30.0
        assert node._stale_timer.timer_period_ns == 33_333_333
        r = node.set_parameters([Parameter('stale_rate_hz', value=5000)])[0]
        assert not r.successful and 'out of range' in r.reason
        r = node.set_parameters([Parameter('stale_rate_hz', value=True)])[0]
        assert not r.successful
        assert node.get_parameter('stale_rate_hz').value == 30.0
    finally:
        node.destroy_node()


@pytest.mark.parametrize('value, words', [('fast', 'got string'), (True, 'got bool'),
                                          (0, 'out of range')])
def test_other_mismatches_still_refused(ros_context, value, words):
    with pytest.raises(ConfigError, match=f'stale_rate_hz: .*{words}'):
        _node(ros_context, stale_rate_hz=value)

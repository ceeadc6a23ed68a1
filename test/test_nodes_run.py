"""``runtime.common.run``: the exit code when the context goes down under a running callback.

SIGTERM (and SIGINT when the parent ignores it) reaches rclpy's signal handler, which shuts
the context down while the executor may be inside a callback; the callback's next publish
raises RCLError ("context is invalid"). That is a clean stop (exit 0). The same RCLError, or
any other error, while the context is still up must propagate.
"""
import pytest
import rclpy
from std_msgs.msg import Float64

from aerial_manipulator.runtime.common import COMMAND_QOS, run


def _factory(action):
    """A node whose first timer tick does ``action(node, publisher)``."""
    def make(*, context=None, check_unknown=True):
        node = rclpy.create_node('run_probe', context=context)
        pub = node.create_publisher(Float64, 'run_probe/out', COMMAND_QOS)
        node.ticks = 0

        def tick():
            node.ticks += 1
            action(node, pub)
        node.create_timer(0.01, tick)
        return node
    return make


def _shutdown_then_publish(node, pub):
    rclpy.shutdown()          # what the signal handler does
    pub.publish(Float64(data=1.0))


def test_context_shut_down_inside_a_callback_is_a_clean_stop(ros_domain):
    assert run([_factory(_shutdown_then_publish)], ['run_probe'], prog='run_probe') == 0
    assert not rclpy.ok()


class Boom(RuntimeError):
    pass


def _fail(node, pub):
    raise Boom(f'tick {node.ticks}')


def test_error_while_the_context_is_up_propagates(ros_domain):
    with pytest.raises(Boom, match='tick 1'):
        run([_factory(_fail)], ['run_probe'], prog='run_probe')
    assert not rclpy.ok()     # run() still shut rclpy down on the way out


def test_dds_defaults_fill_only_what_the_user_left_unset():
    from aerial_manipulator.dds import DDS_DEFAULTS, apply_dds_defaults
    env = {}
    apply_dds_defaults(env)
    assert env == DDS_DEFAULTS and env['RMW_FASTRTPS_PUBLICATION_MODE'] == 'SYNCHRONOUS'
    mine = {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}
    apply_dds_defaults(mine)
    assert mine == {'RMW_FASTRTPS_PUBLICATION_MODE': 'ASYNCHRONOUS'}

"""The executables as a user runs them: --ros-args namespace, -p, --params-file; refusals."""
import subprocess
import time

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python

from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.runtime.common import EXIT_REFUSED, SENSOR_QOS
from conftest import REPO, child_env, executable, interrupt_and_wait

NODES = ('mocap_node', 'accel_estimator_node', 'feedforward_node', 'l1_node')
OUTPUTS = {'mocap_node': ['/cf1/odom'],
           'accel_estimator_node': ['/cf1/angular_acceleration'],
           'feedforward_node': ['/cf1/control/feedforward', '/cf1/arm/joint_states'],
           'l1_node': ['/cf1/control/l1', '/cf1/l1/disturbance']}
GRAPH_YAML = str(REPO / 'config' / 'graph.yaml')


def _start(name, *args):
    return subprocess.Popen([executable(name), '--ros-args', *args], env=child_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(procs):
    return interrupt_and_wait(procs)


def _executor(node):
    if not hasattr(node, '_test_executor'):
        node._test_executor = SingleThreadedExecutor(context=node.context)
        node._test_executor.add_node(node)
    return node._test_executor


def _spin_until(node, cond, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        _executor(node).spin_once(timeout_sec=0.05)
    return cond()


def test_every_node_runs_under_a_namespace_with_params(ros_context):
    """Started with -r __ns:=/cf1, --params-file config/graph.yaml and -p: each node comes up
    as /cf1/<name>, its outputs under /cf1, the -p value in force; SIGINT exits 0."""
    procs = [_start(n, '-r', '__ns:=/cf1', '--params-file', GRAPH_YAML,
                    '-p', 'log_throttle_s:=0.5') for n in NODES]
    probe = rclpy.create_node('probe', context=ros_context)
    try:
        def up():
            topics = {t for t, _ in probe.get_topic_names_and_types()}
            names = set(probe.get_fully_qualified_node_names())
            return (all(o in topics for outs in OUTPUTS.values() for o in outs)
                    and {f'/cf1/{n}' for n in NODES} <= names)
        assert _spin_until(probe, up), [p.poll() for p in procs]
        got = _get_params(probe, '/cf1/mocap_node', ['log_throttle_s', 'max_speed_m_s'])
        assert got == [0.5, 10.0]
        # mocap data flows inside the namespace
        odom = []
        probe.create_subscription(Odometry, '/cf1/odom', odom.append, SENSOR_QOS)
        pub = probe.create_publisher(PoseStamped, '/cf1/mocap/pose', SENSOR_QOS)
        assert _spin_until(probe, lambda: pub.get_subscription_count() > 0)
        for k in range(5):
            pub.publish(cv.pose_msg(10**9 + k * 4_166_667, (0.0, 0.0, 1.0), (0, 0, 0, 1)))
            _spin_until(probe, lambda: len(odom) > k, 5.0)
        assert len(odom) == 5 and odom[-1].pose.pose.position.z == pytest.approx(1.0, abs=1e-3)
    finally:
        probe.destroy_node()
        codes = _stop(procs)
    assert codes == [0, 0, 0, 0]


def _call(node, cli, request, *, attempts: int = 3, timeout_s: float = 5.0):
    """The service's answer to ``request``, sent again if none comes within ``timeout_s``:
    ``wait_for_service`` sees the server before its reply path has matched this client, and
    a request sent in between is answered into the void. The
    requests here are idempotent."""
    for _ in range(attempts):
        fut = cli.call_async(request)
        rclpy.spin_until_future_complete(node, fut, executor=_executor(node),
                                         timeout_sec=timeout_s)
        if fut.done():
            return fut.result()
        cli.remove_pending_request(fut)
    raise AssertionError(f'{cli.srv_name}: no answer in {attempts} x {timeout_s} s')


def _get_params(node, fqn, names):
    cli = node.create_client(GetParameters, f'{fqn}/get_parameters')
    assert cli.wait_for_service(timeout_sec=10.0)
    return [parameter_value_to_python(v)
            for v in _call(node, cli, GetParameters.Request(names=names)).values]


BAD_FILES = {
    'unknown key': ('max_speed_m_s_typo: 5.0', 'max_speed_m_s_typo', 'unknown key'),
    'wrong type': ('max_gap_s: fast', 'max_gap_s', 'wrong type'),
    'out of range': ('diagnostics_period_s: 500.0', 'diagnostics_period_s', 'out of range'),
    'not a choice': ('mode: strong', 'mode', 'must be one of'),
}


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_bad_params_file_refuses_to_start(ros_domain, tmp_path, case):
    line, key, reason = BAD_FILES[case]
    nodes = ('feedforward_node',) if case == 'not a choice' else NODES
    if case == 'wrong type':
        nodes = ('accel_estimator_node', 'feedforward_node', 'l1_node')
    procs = []
    for n in nodes:
        f = tmp_path / f'{n}.yaml'
        f.write_text(f'/**/{n}:\n  ros__parameters:\n    {line}\n')
        procs.append(_start(n, '-r', '__ns:=/cf1', '--params-file', str(f)))
    for n, p in zip(nodes, procs):
        _, err = p.communicate(timeout=30)
        assert p.returncode == EXIT_REFUSED, (n, err)
        last = err.strip().splitlines()[-1]
        assert last.startswith(f'{n}: refused to start:') and key in last and reason in last


def test_bad_yaml_cross_check_and_vehicle_config_refuse(ros_domain, tmp_path):
    f = tmp_path / 'broken.yaml'
    f.write_text('/**/mocap_node:\n  ros__parameters:\n    [stale_after_s: 0.2\n')
    p1 = _start('mocap_node', '--params-file', str(f))
    p2 = _start('mocap_node', '-p', 'stale_after_s:=2.0', '-p', 'reset_after_s:=1.0')
    bad_vehicle = tmp_path / 'vehicle.yaml'
    bad_vehicle.write_text((REPO / 'config' / 'vehicle.yaml').read_text()
                           .replace('mass_kg: 0.220', 'mass_kg: -0.220'))
    p3 = _start('l1_node', '-p', f'vehicle_config:={bad_vehicle}')
    _, err1 = p1.communicate(timeout=30)
    _, err2 = p2.communicate(timeout=30)
    _, err3 = p3.communicate(timeout=30)
    assert p3.returncode == EXIT_REFUSED
    assert 'vehicle_config' in err3 and 'quadrotor.mass_kg: must be > 0' in err3
    assert p1.returncode == EXIT_REFUSED and 'params file' in err1.splitlines()[-1]
    assert p2.returncode == EXIT_REFUSED
    assert 'reset_after_s (1.0) must be >= stale_after_s (2.0)' in err2.splitlines()[-1]


def test_unknown_executor_choice_refuses_and_rclpys_executor_runs(ros_context):
    """AERIAL_MANIPULATOR_EXECUTOR picks the executables' executor: a wrong value refuses
    to start naming it; ``single`` (rclpy's own, the escape hatch) runs the node."""
    bad = subprocess.Popen([executable('mocap_node')], env=child_env(
        {'AERIAL_MANIPULATOR_EXECUTOR': 'turbo'}), stderr=subprocess.PIPE, text=True)
    _, err = bad.communicate(timeout=30)
    assert bad.returncode == EXIT_REFUSED
    assert "AERIAL_MANIPULATOR_EXECUTOR='turbo': expected lean or single" in err
    p = subprocess.Popen([executable('mocap_node'), '--ros-args', '-r', '__ns:=/cf1'],
                         env=child_env({'AERIAL_MANIPULATOR_EXECUTOR': 'single'}),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = rclpy.create_node('cli_probe_exec', context=ros_context)
    got = []
    node.create_subscription(Odometry, '/cf1/odom', got.append, SENSOR_QOS)
    pub = node.create_publisher(PoseStamped, '/cf1/mocap/pose', SENSOR_QOS)
    try:
        assert _spin_until(node, lambda: pub.get_subscription_count() > 0 and
                           node.count_publishers('/cf1/odom') > 0)
        stamp = [cv.s_to_ns(1.0)]

        def sent() -> bool:
            stamp[0] += 4_166_667
            pub.publish(cv.pose_msg(stamp[0], (0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)))
            return bool(got)
        assert _spin_until(node, sent)
    finally:
        assert _stop([p]) == [0]
        node.destroy_node()


def test_bad_runtime_set_parameters_refused_and_nothing_changes(ros_context):
    proc = _start('mocap_node', '-r', '__ns:=/cf1')
    probe = rclpy.create_node('probe', context=ros_context)
    try:
        cli = probe.create_client(SetParameters, '/cf1/mocap_node/set_parameters')
        assert cli.wait_for_service(timeout_sec=20.0)

        def set_(*params):
            return _call(probe, cli, SetParameters.Request(
                parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in params])
                ).results[0]

        cases = [(('max_speed_m_s', 1000.0),), (('max_speed_m_s', 'fast'),),
                 (('reset_after_s', 0.05),), (('vehicle_config', '/tmp/x.yaml'),),
                 (('max_speed_m_s', float('nan')),)]
        for params in cases:
            r = set_(*params)
            assert not r.successful and r.reason, params
        names = ['max_speed_m_s', 'reset_after_s', 'stale_after_s']
        assert _get_params(probe, '/cf1/mocap_node', names) == [10.0, 1.0, 0.1]
        r = set_(('max_speed_m_s', 5.0))
        assert r.successful
        assert _get_params(probe, '/cf1/mocap_node', names) == [5.0, 1.0, 0.1]
        r = set_(('max_speed_m_s', 7))     # an integer for a double: taken as 7.0
        assert r.successful
        assert _get_params(probe, '/cf1/mocap_node', names) == [7.0, 1.0, 0.1]
    finally:
        probe.destroy_node()
        codes = _stop([proc])
    assert codes == [0]


def test_composed_runs_chosen_nodes_on_one_executor(ros_context):
    """composed --nodes a,b: both nodes come up in one process under the namespace; a -p key
    only one of them declares is accepted; a key none declares, or an unknown node, refuses."""
    proc = _start_composed('mocap_node,feedforward_node', '-r', '__ns:=/cf1', '--params-file',
                           GRAPH_YAML, '-p', 'stale_after_s:=0.2')
    bad_key = _start_composed('mocap_node,l1_node', '-p', 'bogus_key:=1.0')
    bad_node = _start_composed('mocap_node,no_such_node')
    probe = rclpy.create_node('probe', context=ros_context)
    try:
        want = {'/cf1/mocap_node', '/cf1/feedforward_node'}
        assert _spin_until(probe, lambda: want <= set(probe.get_fully_qualified_node_names()))
        assert _get_params(probe, '/cf1/mocap_node', ['stale_after_s']) == [0.2]
        assert _get_params(probe, '/cf1/feedforward_node', ['accel_timeout_s']) == [0.02]
        for p, words in ((bad_key, ('bogus_key', 'unknown key')),
                         (bad_node, ('no_such_node', 'unknown node'))):
            _, err = p.communicate(timeout=30)
            last = err.strip().splitlines()[-1]
            assert p.returncode == EXIT_REFUSED and all(w in last for w in words), last
    finally:
        probe.destroy_node()
        codes = _stop([proc])
    assert codes == [0]


def _start_composed(nodes, *args):
    return subprocess.Popen([executable('composed'), '--nodes', nodes, '--ros-args', *args],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)

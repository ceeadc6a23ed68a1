"""``am_param`` against a running node: list, get, set, dump round trip; refusals."""
import signal
import subprocess
import time

import pytest
import yaml

from conftest import child_env, executable


def _am_param(*args, timeout=60):
    p = subprocess.run([executable('am_param'), *args], env=child_env(), capture_output=True,
                       text=True, timeout=timeout)
    return p.returncode, p.stdout.strip(), p.stderr.strip()


@pytest.fixture(scope='module')
def mocap_node():
    """One mocap_node for the module (on its own DDS domain): a node start and its first
    answer cost 2-15 s a test on a loaded host. Sharing it changes what a test sees only by
    the round trip's two sets (max_speed_m_s 7.5, stale_rate_hz 20), and that test runs
    first; every refusal asserts that the node kept its value."""
    from domain_coordinator import domain_id
    with domain_id() as did, pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(did))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        proc = subprocess.Popen([executable('mocap_node'), '--ros-args', '-r', '__ns:=/cf1'],
                                env=child_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            end = time.monotonic() + 30
            while time.monotonic() < end:         # up once its parameter services answer
                if _am_param('get', '/cf1/mocap_node', 'stale_rate_hz')[0] == 0:
                    break
                assert proc.poll() is None, proc.communicate()
            yield proc
        finally:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=20)


def test_list_get_set_dump_round_trip(mocap_node):
    code, out, err = _am_param('list', 'cf1/mocap_node')
    assert code == 0, err
    names = out.splitlines()
    assert names == sorted(names) and {'max_speed_m_s', 'world_frame_id', 'use_sim_time'} <= set(names)
    assert _am_param('get', '/cf1/mocap_node', 'max_speed_m_s')[1] == '10.0'
    code, out, err = _am_param('set', '/cf1/mocap_node', 'max_speed_m_s', '7.5')
    assert code == 0 and out == 'max_speed_m_s = 7.5', err
    assert _am_param('set', '/cf1/mocap_node', 'stale_rate_hz', '20')[0] == 0   # int → double
    code, out, _ = _am_param('dump', '/cf1/mocap_node')
    params = yaml.safe_load(out)['/cf1/mocap_node']['ros__parameters']
    assert params['max_speed_m_s'] == 7.5 and params['stale_rate_hz'] == 20.0
    assert params['world_frame_id'] == 'world'


@pytest.mark.parametrize('name, value, reason', [
    ('diagnostics_period_s', '500', 'out of range Min: 0.05, Max: 60.0, value: 500.0'),
    ('max_speed_m_s', 'fast', "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.STRING'"),
    ('world_frame_id', 'mocap', 'read-only'),
    ('stale_after_s', '5.0', 'reset_after_s (1.0) must be >= stale_after_s (5.0)'),
])
def test_refused_value_prints_the_nodes_reason(mocap_node, name, value, reason):
    code, out, err = _am_param('set', '/cf1/mocap_node', name, value)
    assert code == 1 and out == ''
    assert err.startswith(f'am_param: node /cf1/mocap_node refused {name}=') and reason in err, err
    assert _am_param('get', '/cf1/mocap_node', name)[1] != value     # nothing changed


def test_unknown_parameter_and_absent_node(mocap_node):
    code, _, err = _am_param('get', '/cf1/mocap_node', 'no_such')
    assert code == 1 and "no parameter 'no_such'" in err
    # --wait 1: an absent node is the same answer after 1 s as after the default 10 s
    code, _, err = _am_param('--wait', '1', 'list', '/cf9/nobody')
    assert code == 1 and 'node /cf9/nobody: no list_parameters service within 1 s' in err
    code, _, err = _am_param('--wait', '0', 'list', '/cf9/nobody')
    assert code == 2 and '--wait must be in (0, 3600] s, got 0' in err
    code, _, err = _am_param('set', '/cf1/mocap_node', 'max_speed_m_s')
    assert code == 2 and 'set takes 2 argument(s)' in err

"""bridge_node's first contact with hardware: one clear line per kind of failure, no stacks."""
from __future__ import annotations

import socket
import subprocess
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor

from aerial_manipulator.crazyflie.appchannel_packet import VERSION
from aerial_manipulator.crazyflie.link_status import FirstContact, classify, uri_problem
from aerial_manipulator.runtime.common import COMMAND_QOS, EXIT_REFUSED
from aerial_manipulator.harness.procs import ProcessGroup, wait_until
from conftest import child_env, executable


def test_uri_forms():
    for ok in ('radio://0/80/2M/E7E7E7E7E7', 'radio://0/80/2M', 'radio://1/125/250K/E7',
               'usb://0', 'udp://127.0.0.1:19850', 'radio://0/80/2M/E7E7E7E7E7?rate_limit=100'):
        assert uri_problem(ok) is None, ok
    assert 'channel 126' in uri_problem('radio://0/126/2M')
    for bad in ('bogus://x', 'radio://0/80/3M', 'udp://127.0.0.1', 'usb://a', 'radio:/0/80/2M'):
        assert 'malformed' in uri_problem(bad), bad


def test_one_line_per_kind_of_failure():
    fc = FirstContact('radio://0/80/2M/E7E7E7E7E7')
    dongle = "Couldn't load link driver: Cannot find a Crazyradio Dongle"
    assert 'plug the Crazyradio in' in fc.failed(dongle)
    assert fc.failed(dongle) is None and fc.failed(dongle) is None
    line = fc.failed('no answer for 0.5 s while connecting')
    assert 'channel 80, rate 2M, address E7E7E7E7E7' in line
    assert fc.counts == {'no_dongle': 3, 'no_answer': 1}
    fc.connected()
    assert fc.failed(dongle) is not None                      # a new state after a connection
    assert classify('udp://h:1', 'parameter amapp.version absent')[0] == 'app_missing'
    assert classify('udp://h:1', 'parameter amapp.version is 9, this package speaks 1')[0] \
        == 'app_version'


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _run_for(seconds: float, *params: str) -> tuple[int | None, str]:
    args = [executable('bridge_node'), '--ros-args']
    for p in params:
        args += ['-p', p]
    proc = subprocess.Popen(args, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=seconds)
        return proc.returncode, out
    except subprocess.TimeoutExpired:
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=20)
        return None, out


@pytest.mark.parametrize('uri, why', [
    ('bogus://x', 'is malformed: expected radio://0/80/2M/E7E7E7E7E7, usb://0 or udp://HOST:PORT'),
    ('radio://0/200/2M', ': radio channel 200 is not in 0–125'),
    ('udp://127.0.0.1', 'is malformed'),
])
def test_malformed_uri_refuses_to_start_naming_it(ros_domain, uri, why):
    code, out = _run_for(60.0, f'uri:={uri}')
    assert code == EXIT_REFUSED, out
    lines = out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'bridge_node: refused to start: uri {uri!r}')
    assert why in lines[0], lines


def test_missing_dongle_is_one_line_not_a_traceback(ros_context):
    """No Crazyradio on the bus (this host has none): the bridge retries with back-off (0.2 s
    doubled up to 2 s) and says it once, with what to do. Watched until its diagnostics count
    four failed attempts (~1.4 s of back-off after its start) rather than for a fixed 8 s."""
    diag = _Diag(ros_context)
    proc = subprocess.Popen([executable('bridge_node'), '--ros-args', '-p',
                             'uri:=radio://0/80/2M/E7E7E7E7E7', '-p', 'diagnostics_period_s:=0.5'],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        wait_until(lambda: (int(diag.last.get('value.link.failed.no_dongle', 0)) >= 4
                            or proc.poll() is not None),
                   spin=lambda dt: diag.ex.spin_once(timeout_sec=dt), timeout_s=60.0,
                   what='four no_dongle attempts')
        code = proc.poll()
    finally:
        diag.close()
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=20)
    assert code is None, out                   # still retrying, not exited
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert 'Traceback' not in out and len(lines) == 1, out
    assert 'no Crazyradio found' in lines[0] and 'udev rule' in lines[0]


class _Diag:
    def __init__(self, ctx):
        self.node = rclpy.create_node('probe', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.last: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, COMMAND_QOS)

    def _on(self, msg):
        for st in msg.status:
            if st.name.endswith('bridge_node'):
                self.last = {kv.key: kv.value for kv in st.values}

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


@pytest.mark.parametrize('app_version, kind, said', [
    (-1, 'app_missing', 'the firmware has no aerial_manipulator app (no parameter amapp.version)'),
    (VERSION + 1, 'app_version', f'parameter amapp.version is {VERSION + 1}, this package speaks '
                                 f'{VERSION}'),
])
def test_firmware_without_our_app_is_refused_once_and_counted(ros_context, tmp_path,
                                                              app_version, kind, said):
    port = _free_udp_port()
    diag = _Diag(ros_context)
    with ProcessGroup(tmp_path / 'logs') as group:
        group.start('virtual_crazyflie', params={'port': port, 'app_version': app_version})
        bridge = group.start('bridge_node', params={
            'uri': f'udp://127.0.0.1:{port}', 'toc_cache_dir': str(tmp_path / 'toc'),
            'diagnostics_period_s': 0.5})
        try:
            wait_until(lambda: int(diag.last.get(f'value.link.failed.{kind}', 0)) >= 2,
                       spin=lambda dt: diag.ex.spin_once(timeout_sec=dt), timeout_s=60.0,
                       what=f'two {kind} attempts', group=group)
            state = diag.last.get('value.link.state')
        finally:
            diag.close()
            group.stop()
    log = bridge.log_path.read_text()
    said_lines = [ln for ln in log.splitlines() if said in ln]
    assert len(said_lines) == 1 and 'flash the app' in said_lines[0], log
    assert 'Traceback' not in log
    assert state != 'connected' and diag.last['value.link.problem'] == kind

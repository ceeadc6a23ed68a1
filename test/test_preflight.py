"""``preflight`` against a virtual Crazyflie through bridge_node: passes, and says why not."""
import re
import socket
import subprocess

import pytest

from aerial_manipulator.harness.procs import ProcessGroup
from conftest import child_env, executable

NS = '/cf1'


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _preflight(*args):
    p = subprocess.run([executable('preflight'), '--namespace', NS, *args], env=child_env(),
                       capture_output=True, text=True, timeout=120)
    return p.returncode, p.stdout


@pytest.mark.parametrize('app_version', [None, -1])
def test_preflight_checks_link_app_battery_mocap_rtt(ros_domain, tmp_path, app_version):
    """The virtual vehicle reports 11.1 V on 3 cells (3.70 V/cell, the check's bound given as
    3.6) and its room's mocap at 240 Hz (bound 50: a loaded 2-core host halves it); the
    round-trip bound is loose (2000 ms) for the same reason. Without the app's version
    param the link and the app checks fail and say so, exit 1."""
    port = _free_udp_port()
    vparams = {'port': port} if app_version is None else {'port': port,
                                                          'app_version': app_version}
    with ProcessGroup(tmp_path / 'logs') as group:
        group.start('virtual_crazyflie', namespace=NS, params=vparams)
        group.start('bridge_node', namespace=NS, params={
            'uri': f'udp://127.0.0.1:{port}', 'toc_cache_dir': str(tmp_path / 'toc'),
            'diagnostics_period_s': 0.5})
        args = ('--seconds', '3', '--min-mocap-hz', '50', '--min-cell-v', '3.6',
                '--max-rtt-ms', '2000')
        for _ in range(6):                  # until the bridge has connected (or given up)
            code, out = _preflight(*args)
            if code == 0 or (app_version is not None and 'app_missing' in out):
                break
        group.check_alive()
    rows = [re.match(r'^(ok|FAIL)\s+([^:]+): ', ln) for ln in out.strip().splitlines()]
    lines = {m[2]: m[1] for m in rows}
    if app_version is None:
        assert code == 0, out
        assert set(lines) == {'link', 'firmware app', 'battery', 'mocap', 'link quality'}
        assert all(v == 'ok' for v in lines.values()), out
        assert '3.70 V/cell' in out
    else:
        assert code == 1 and lines['link'] == 'FAIL' and lines['firmware app'] == 'FAIL', out
        assert 'app_missing' in out

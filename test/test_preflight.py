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


def _rows(out):
    rows = [re.match(r'^(ok|FAIL)\s+([^:]+): ', ln) for ln in out.strip().splitlines()]
    return {m[2]: m[1] for m in rows}


@pytest.mark.parametrize('app_version', [pytest.param(None, marks=pytest.mark.slow), -1])
def test_preflight_checks_link_app_battery_mocap_rtt_servos(ros_domain, tmp_path, app_version):
    """The virtual vehicle reports 11.1 V on 3 cells (3.70 V/cell, the check's bound given as
    3.6) and its room's mocap at 240 Hz (bound 50: a loaded 2-core host halves it); the
    round-trip bound is loose (2000 ms) for the same reason. Its app clamps servo commands
    to ±0.15 rad (amapp.servoMaxRad): a 0.1 rad travel passes for both servos; a 0.3 rad
    travel fails for both, naming the pulse the app drives (1543 µs = 1500 + 286.5 · 0.15)
    and the one it should (1586 µs). Without the app's version param the link and the app
    checks fail and say so, exit 1."""
    port = _free_udp_port()
    vparams = {'port': port, 'servo_max_rad': 0.15}
    if app_version is not None:
        vparams['app_version'] = app_version
    with ProcessGroup(tmp_path / 'logs') as group:
        group.start('virtual_crazyflie', namespace=NS, params=vparams)
        group.start('bridge_node', namespace=NS, params={
            'uri': f'udp://127.0.0.1:{port}', 'toc_cache_dir': str(tmp_path / 'toc'),
            'diagnostics_period_s': 0.5})
        args = ('--seconds', '3', '--min-mocap-hz', '50', '--min-cell-v', '3.6',
                '--max-rtt-ms', '2000', '--servo-travel', '0.1')
        for _ in range(6):                  # until the bridge has connected (or given up)
            code, out = _preflight(*args)
            if code == 0 or (app_version is not None and 'app_missing' in out):
                break
        if app_version is None:
            code_far, out_far = _preflight('--seconds', '1.5', '--min-mocap-hz', '0',
                                           '--servo-travel', '0.3', '--servo-timeout', '1')
        group.check_alive()
    lines = _rows(out)
    if app_version is None:
        assert code == 0, out
        assert set(lines) == {'link', 'firmware app', 'battery', 'mocap', 'link quality',
                              'servo joint1', 'servo joint2'}
        assert all(v == 'ok' for v in lines.values()), out
        assert '3.70 V/cell' in out and 'app drives 1529 µs at +0.10' in out
        far = _rows(out_far)
        assert code_far == 1 and far['servo joint1'] == far['servo joint2'] == 'FAIL', out_far
        assert far['link'] == 'ok', out_far
        assert ('servo joint1: commanded +0.30 rad (1586 µs), stopped short: the app drives '
                '+0.150 rad (1543 µs) after 1 s') in out_far, out_far
        assert 'amapp.servoMaxRad' in out_far
    else:
        assert code == 1 and lines['link'] == 'FAIL' and lines['firmware app'] == 'FAIL', out
        assert 'app_missing' in out


def test_servo_checks_say_which_servo_did_not_move_and_what_to_look_at():
    """ROS-free: a servo whose applied angle never left 0 'did not move'; one that stopped at
    0.05 rad 'stopped short' (its own params named); the travel is held inside the joint
    limits (±1.745 rad in config/vehicle.yaml); 286.5 µs/rad: 0.2 rad = 1557 µs."""
    from aerial_manipulator.tools.preflight import ServoStep, servo_checks, servo_targets
    from aerial_manipulator.vehicle_config import load_vehicle_config
    vehicle = load_vehicle_config()
    assert servo_targets(vehicle, 5.0)[0] == (0, (1.745, 0.0))
    steps = [ServoStep(0, (0.2, 0.0), (0.0, 0.0), (0.0, 0.0), None),
             ServoStep(1, (0.0, 0.2), (0.0, 0.0), (0.0, 0.05), None),
             ServoStep(1, (0.0, 0.0), (0.0, 0.05), (0.0, 0.0), 0.1)]
    one, two = servo_checks(steps, vehicle, 2.0)
    assert not one.ok and not two.ok
    assert one.detail.startswith('commanded +0.20 rad (1557 µs), did not move: the app drives '
                                 '+0.000 rad (1500 µs) after 2 s'), one.detail
    assert 'stopped short: the app drives +0.050 rad (1514 µs)' in two.detail
    assert 'amapp.s2MinRad/s2MaxRad' in two.detail and 'amapp.s2CentreUs' in two.detail

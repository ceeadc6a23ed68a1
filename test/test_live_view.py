"""``live_view`` in a real browser: Debian's Chromium, headless, software WebGL.

The suite installs Chromium with apt when it is missing (``apt-get install chromium``, cached
by apt); it skips only if apt cannot install it (no root, no network). Screenshots of each
run are kept in the test's tmp directory (``shot_*.png``).
"""
from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from aerial_manipulator.lab.flight_series import FlightSeries
from aerial_manipulator.harness.procs import ProcessGroup

NS = '/cf1'
FLIGHT = {'mission': 'flight_test', 'start_airborne': True, 'mission_duration_s': 120.0,
          'real_time_factor': 1.0}


@pytest.fixture(scope='session')
def chromium() -> str:
    found = shutil.which('chromium')
    if found:
        return found
    if os.geteuid() != 0:
        pytest.skip('chromium missing and apt-get needs root: apt-get install chromium')
    p = subprocess.run(['apt-get', 'install', '-y', '--no-install-recommends', 'chromium'],
                       capture_output=True, text=True, timeout=900,
                       env={**os.environ, 'DEBIAN_FRONTEND': 'noninteractive'})
    if p.returncode != 0:
        subprocess.run(['apt-get', 'update'], capture_output=True, timeout=600)
        p = subprocess.run(['apt-get', 'install', '-y', '--no-install-recommends', 'chromium'],
                           capture_output=True, text=True, timeout=900)
    if p.returncode != 0 or not shutil.which('chromium'):
        pytest.skip(f'apt could not install chromium: {p.stderr.strip()[-300:]}')
    return shutil.which('chromium')


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def screenshot(chromium: str, url: str, out: Path, *, budget_ms: int = 6000) -> np.ndarray:
    """One headless Chromium session: load ``url``, wait ``budget_ms`` of virtual time,
    save ``out``; the page's pixels (RGB array)."""
    profile = out.with_suffix('.profile')
    cmd = [chromium, '--headless=new', '--no-sandbox', '--enable-unsafe-swiftshader',
           '--use-angle=swiftshader', '--window-size=1000,700',
           f'--virtual-time-budget={budget_ms}', f'--screenshot={out}',
           '--disable-background-networking', '--disable-component-update', '--disable-sync',
           '--no-first-run', f'--user-data-dir={profile}', url]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.is_file(), p.stderr[-2000:]
    shutil.rmtree(profile, ignore_errors=True)
    return np.asarray(Image.open(out).convert('RGB'), dtype=np.int16)


def _wait_line(log: Path, pattern: str, timeout_s: float, group) -> re.Match:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = re.search(pattern, log.read_text() if log.exists() else '')
        if m:
            return m
        group.check_alive()
        time.sleep(0.2)
    raise AssertionError(f'{pattern!r} not in {log}:\n{log.read_text()[-2000:]}')


#: Where the page puts things at --window-size=1000,700 (viser 1.1.1's layout): the
#: connection icon of the control panel, and the first two plots under the status line.
ICON = (35, slice(678, 694))
PLOTS = (slice(120, 520), slice(675, 975))


def _changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of the plot region's pixels that changed between two screenshots."""
    a, b = a[PLOTS], b[PLOTS]
    return float(np.mean(np.abs(a - b).sum(axis=2) > 30))


def _connected(img: np.ndarray) -> bool:
    """The panel's cloud icon is green (connected), not red (reconnecting)."""
    px = img[ICON].reshape(-1, 3)
    return bool(np.any((px[:, 1] > px[:, 0] + 60) & (px[:, 1] > px[:, 2] + 30)))


def _not_blank(img: np.ndarray) -> bool:
    return float(img.std()) > 10.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def test_page_follows_the_flying_graph_and_viewers_join_and_leave(ros_domain, tmp_path,
                                                                  chromium):
    """The simulated graph flies the flight test at wall-clock rate; two browsers, a second
    apart, each see the connected page with content, the plots differ (a second more of
    flight), and the server logs both viewers joining and leaving."""
    port = _free_port()
    with ProcessGroup(tmp_path / 'logs') as group:
        group.start('composed', namespace=NS, params=FLIGHT)
        view = group.start('live_view', args=['--namespace', NS, '--port', str(port)])
        _wait_line(view.log_path, rf'http://127\.0\.0\.1:{port}/', 60.0, group)
        time.sleep(5.0)                                    # the mission is under way
        url = f'http://127.0.0.1:{port}/'
        a = screenshot(chromium, url, tmp_path / 'shot_live_1.png')
        time.sleep(1.0)
        b = screenshot(chromium, url, tmp_path / 'shot_live_2.png')
        group.check_alive()
        codes = group.stop()
    log = view.log_path.read_text()
    assert _not_blank(a) and _not_blank(b)
    assert _connected(a) and _connected(b)          # both viewers saw the live page
    # > 2 % of the plot region changed: the traces scrolled by a second of flight (two
    # screenshots of a static page differ in none of it)
    assert _changed_fraction(a, b) > 0.02, _changed_fraction(a, b)
    assert len(re.findall(r'viewer \d+ joined', log)) >= 2, log
    assert len(re.findall(r'viewer \d+ left', log)) >= 2, log
    assert codes['live_view'] == 0, log[-2000:]


def test_a_bag_plays_in_the_page(ros_domain, tmp_path, chromium):
    """A 6 s recording of the flying graph, played by ``live_view --bag`` with nothing else
    running: two screenshots a second apart differ."""
    bag = tmp_path / 'bag'
    with ProcessGroup(tmp_path / 'logs_rec') as group:
        group.start('composed', namespace=NS, params=FLIGHT)
        group.start('bag_record', args=['-o', str(bag), *[f'{NS}/{t}' for t in (
            'mocap/pose', 'cmd/pose', 'imu', 'control/attitude_reference',
            'control/feedforward', 'control/l1', 'l1/disturbance', 'arm/joint_states')]])
        time.sleep(10.0)
        group.stop()
    assert (bag / 'metadata.yaml').is_file()
    port = _free_port()
    with ProcessGroup(tmp_path / 'logs_play') as group:
        view = group.start('live_view', args=['--bag', str(bag), '--namespace', NS,
                                              '--port', str(port)])
        _wait_line(view.log_path, rf'http://127\.0\.0\.1:{port}/', 60.0, group)
        url = f'http://127.0.0.1:{port}/'
        a = screenshot(chromium, url, tmp_path / 'shot_bag_1.png')
        time.sleep(1.0)
        b = screenshot(chromium, url, tmp_path / 'shot_bag_2.png')
        codes = group.stop()
    assert _not_blank(a) and _connected(a) and _connected(b)
    assert _changed_fraction(a, b) > 0.02, _changed_fraction(a, b)
    assert codes['live_view'] == 0


def test_series_resample_window_and_restart():
    """Closed form: a ramp sampled at 100 Hz comes back on the chart grid as the ramp; a
    stamp going backwards (a bag looping) starts the series over."""
    from types import SimpleNamespace as NS_

    def wrench(t, ty):
        st = NS_(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
        return NS_(header=NS_(stamp=st), wrench=NS_(torque=NS_(x=0.0, y=ty, z=0.0)))
    s = FlightSeries(window_s=2.0)
    for k in range(301):
        s.add_message('control/feedforward', wrench(10.0 + k / 100, 0.01 * k / 100))
    t, v, none = s.chart(('u_ff', 'u_a'), n=21)
    np.testing.assert_allclose(t, np.linspace(-2.0, 0.0, 21), atol=1e-9)
    np.testing.assert_allclose(v, 0.01 * (13.0 + t - 10.0), atol=1e-9)
    assert not none.any() and 'u_a' in s.missing() and 'u_ff' not in s.missing()
    s.add_message('control/feedforward', wrench(10.0, 0.5))
    assert s.counts()['u_ff'] == 1


def test_flight_live_serves_the_page_for_the_job(ros_domain, tmp_path, chromium):
    """``flight --live``'s helper: live_view as a child on the job's domain, its URL
    answered while it runs, exit 0 at the end of the job."""
    import urllib.request

    from aerial_manipulator.tools.live_view import in_background
    from aerial_manipulator.tools.main_job import main
    port = _free_port()
    with in_background(NS, port, tmp_path / 'live_view.log') as url:
        assert url == f'http://127.0.0.1:{port}/'
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b'<html' in page.read().lower()
    assert 'Server stopped' in (tmp_path / 'live_view.log').read_text()
    with pytest.raises(SystemExit) as exc:
        main(['--help'])
    assert exc.value.code == 0

"""``live_view`` in a real browser: Debian's Chromium, headless, software WebGL.

The suite installs Chromium with apt when it is missing (``apt-get install chromium``, cached
by apt); it skips only if apt cannot install it (no root, no network). One browser per test,
driven over the DevTools protocol with a deadline on every call (test/browser.py).
Screenshots of each run are kept in the test's tmp directory (``shot_*.png``).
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

from aerial_manipulator.lab.flight_series import FlightSeries
from aerial_manipulator.harness.procs import ProcessGroup

NS = '/cf1'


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


def _wait_line(log: Path, pattern: str, timeout_s: float, group) -> re.Match:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = re.search(pattern, log.read_text() if log.exists() else '')
        if m:
            return m
        group.check_alive()
        time.sleep(0.2)
    raise AssertionError(f'{pattern!r} not in {log}:\n{log.read_text()[-2000:]}')


#: Where the page puts things at 1000 × 700 (viser 1.1.1's layout, live_view's camera): the
#: connection icon of the control panel, the first two plots under the status line, the
#: vehicle hovering at 1 m with its arm (±0.2 m of it), and a part of the 3D scene away from
#: the vehicle and its shadow (the ground grid).
ICON = (35, slice(678, 694))
PLOTS = (slice(120, 520), slice(675, 975))
VEHICLE = (slice(230, 430), slice(400, 610))
STILL = (slice(170, 700), slice(0, 330))


def _changed_fraction(a: np.ndarray, b: np.ndarray, region) -> float:
    """Fraction of a region's pixels that changed between two screenshots."""
    return float(np.mean(np.abs(a[region] - b[region]).sum(axis=2) > 30))


def _connected(img: np.ndarray) -> bool:
    """The panel's cloud icon is green (connected), not red (reconnecting)."""
    px = img[ICON].reshape(-1, 3)
    return bool(np.any((px[:, 1] > px[:, 0] + 60) & (px[:, 1] > px[:, 2] + 30)))


def _not_blank(img: np.ndarray) -> bool:
    return float(img.std()) > 10.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def _page_time(page, pattern: str = r't = (-?[\d.]+) s') -> float | None:
    m = re.search(pattern, page.text())
    return float(m[1]) if m else None


def _wait_page(page, cond, timeout_s: float, what: str, group=None):
    """Poll the page's text until ``cond(text)`` is truthy; fail naming ``what``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = cond(page.text())
        if got:
            return got
        if group is not None:
            group.check_alive()
        time.sleep(0.1)
    raise AssertionError(f'the page did not show {what} in {timeout_s:g} s: '
                         f'{page.text()[:300]!r}')


def _two_shots(page, out: Path, name: str, clock: str = r't = ([\d.]+) s'):
    """Two screenshots at least a second apart on the page's own clock (``clock`` in its
    text: the flight time, or the bag's): the second once the page shows 1 s more than just
    after the first — on a loaded host the page falls behind the wall clock, not its own. Saved as
    ``shot_<name>_1/2.png`` in ``out``; (a, b, (clock after a, clock after b))."""
    a = page.screenshot(out / f'shot_{name}_1.png')
    t_a = _page_time(page, clock)
    _wait_page(page, lambda text: (m := re.search(clock, text)) and float(m[1]) >= t_a + 1.0,
               60.0, f'{clock!r} 1 s past {t_a}')
    b = page.screenshot(out / f'shot_{name}_2.png')
    return a, b, (t_a, _page_time(page, clock))


#: The flight test at D = 12 s swings the arm fully backward from 5.5 s and back to hanging
#: from 10.5 s of flight, each a 1 s cosine move (sim.mission.flight_test_scenario).
FLIGHT = {'mission': 'flight_test', 'start_airborne': True, 'mission_duration_s': 12.0,
          'real_time_factor': 1.0}
ARM_MOVES_S = (5.5, 10.5)


def _before_an_arm_move(page, timeout_s: float = 120.0) -> float:
    """Wait until the bag's page shows a flight time 0.1-0.6 s before one of
    :data:`ARM_MOVES_S` that the bag holds 1.5 s of flight past (the bag loops, so it comes
    round again); that time."""
    end = time.monotonic() + timeout_s
    while True:
        m = re.search(r't = ([\d.]+) s.*bag playing ([\d.]+) / ([\d.]+) s', page.text(),
                      re.S)
        if m:
            t, left = float(m[1]), float(m[3]) - float(m[2])
            if any(a - 0.6 <= t <= a - 0.1 and t + left >= a + 1.5 for a in ARM_MOVES_S):
                return t
        assert time.monotonic() < end, 'the page never showed a time just before an arm move'
        time.sleep(0.05)


BAG_TOPICS = ('mocap/pose', 'cmd/pose', 'imu', 'control/attitude_reference',
              'control/feedforward', 'control/l1', 'l1/disturbance', 'arm/joint_states')


def _body_pixels(img: np.ndarray) -> int:
    """Pixels of the vehicle's blue body (the URDF's base_link) in the vehicle region."""
    px = img[VEHICLE].reshape(-1, 3)
    return int(np.sum((px[:, 2] > px[:, 0] + 60) & (px[:, 2] > px[:, 1] + 60)))


def _wait_vehicle_drawn(page, timeout_s: float = 60.0) -> None:
    """Until the page's 3D scene shows the vehicle (its meshes arrive after the page) and
    its camera has come to rest (it glides to live_view's viewpoint when the page opens):
    two screenshots in a row with the still part of the scene unchanged."""
    end = time.monotonic() + timeout_s
    last = page.screenshot()
    while True:
        img = page.screenshot()
        if _body_pixels(img) >= 500 and _changed_fraction(last, img, STILL) == 0.0:
            return
        assert time.monotonic() < end, f'no vehicle drawn, or the camera still moving, ' \
                                       f'after {timeout_s:g} s'
        last = img


def _second_viewer_joins_and_leaves(browser, url: str, log: Path, out: Path, group):
    """A second viewer in a browser context of its own: joins (2 watching), sees the
    connected page, leaves (1 watching); its screenshot."""
    second = browser.open(url, max_fps=2.0)
    _wait_line(log, r'viewer \d+ joined \(2 watching\)', 60.0, group)
    _wait_page(second, lambda text: '2 viewer(s)' in text, 60.0, 'two viewers', group)
    img = second.screenshot(out / 'shot_live_second.png')
    second.close()
    _wait_line(log, r'viewer \d+ left \(1 watching\)', 30.0, group)
    return img


def _play_bag(browser, bag: Path, out: Path):
    """``live_view --bag``: the page's two screenshots a second of flight apart across an arm
    move, and live_view's exit code."""
    port = _free_port()
    with ProcessGroup(out / 'logs_play') as play:
        view = play.start('live_view', args=['--bag', str(bag), '--namespace', NS,
                                             '--port', str(port)])
        _wait_line(view.log_path, rf'http://127\.0\.0\.1:{port}/', 60.0, play)
        page = browser.open(f'http://127.0.0.1:{port}/')
        clock_re = r'bag playing ([\d.]+) /'
        _wait_page(page, lambda text: re.search(clock_re, text), 60.0, 'the bag', play)
        _wait_vehicle_drawn(page)
        _before_an_arm_move(page)
        shots = _two_shots(page, out, 'bag')
        codes = play.stop()
    return shots, codes['live_view']


@pytest.mark.slow
def test_page_follows_the_flight_viewers_join_and_leave_and_the_bag_plays(
        ros_domain, tmp_path, chromium):
    """The simulated graph flies the flight test at wall-clock rate, recorded to a bag; one
    headless browser (test/browser.py: every call has a deadline, a stalled browser fails
    the test naming the call). A second viewer (its own browser context) joins and leaves,
    the server logs both. Then two screenshots at least a second apart on the page's clock
    (the flight time it shows), the camera at rest: connected; the still part of the 3D
    scene (grid, fixed camera) all but unchanged (< 2 %: its antialiased grid lines come out
    a few grey levels different from frame to frame, 0-1.1 % of it in six runs), the
    vehicle region changed more than that by > 0.05 % (a frozen scene changes neither; the
    hover alone: 0.3-4 % against 0-1.1 % in six runs), and the plots scrolled (> 2 % of
    their region). ``live_view --bag`` then plays the recording, and across the arm's swing
    (the shots from just before an arm move to a second of flight later) the vehicle region
    changes by > 1 % more than the still scene (2.3-4.6 % against 0-0.7 % in four runs; a
    pair of the hover alone: 0.2-0.5 %), the plots scroll."""
    from browser import Browser
    port, bag = _free_port(), tmp_path / 'bag'
    url = f'http://127.0.0.1:{port}/'
    with Browser(chromium) as browser:
        with ProcessGroup(tmp_path / 'logs') as group, \
                ProcessGroup(tmp_path / 'logs_rec') as rec:
            group.start('composed', namespace=NS, params=FLIGHT)
            rec.start('bag_record', args=['-o', str(bag), *[f'{NS}/{t}' for t in BAG_TOPICS]])
            view = group.start('live_view', args=['--namespace', NS, '--port', str(port)])
            _wait_line(view.log_path, rf'http://127\.0\.0\.1:{port}/', 60.0, group)
            page = browser.open(url)
            c = _second_viewer_joins_and_leaves(browser, url, view.log_path, tmp_path, group)
            _wait_vehicle_drawn(page)
            a, b, t_live = _two_shots(page, tmp_path, 'live')
            codes = rec.stop()                 # the flight so far: a short bag
            page.close()
            codes.update(group.stop())
        log = view.log_path.read_text()
        (pa, pb, t_bag), code_play = _play_bag(browser, bag, tmp_path)
    assert _connected(c) and _not_blank(c)
    assert len(re.findall(r'viewer \d+ joined', log)) >= 2, log
    assert len(re.findall(r'viewer \d+ left', log)) >= 2, log
    assert codes['live_view'] == 0 and codes['bag_record'] == 0, log[-2000:]
    for x, y, when, least in ((a, b, t_live, 0.0005), (pa, pb, t_bag, 0.015)):
        assert _not_blank(x) and _not_blank(y) and _connected(x) and _connected(y), when
        moved, still = _changed_fraction(x, y, VEHICLE), _changed_fraction(x, y, STILL)
        assert still < 0.02 and moved > still + least, (moved, still, when)
        assert _changed_fraction(x, y, PLOTS) > 0.02, (_changed_fraction(x, y, PLOTS), when)
    assert code_play == 0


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

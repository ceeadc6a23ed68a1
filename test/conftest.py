"""Shared fixtures: repo paths, executables, and rclpy isolation by DDS domain id.

Two rclpy Contexts on one domain see each other, so every ROS test reserves its own domain
(ros-jazzy-domain-coordinator) and keeps discovery on this host.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from aerial_manipulator.harness.procs import find_executable

REPO = Path(__file__).resolve().parent.parent


def executable(name: str) -> str:
    """Absolute path of one of the package's executables (lib/aerial_manipulator/<name>)."""
    return find_executable(name)


@pytest.fixture
def repo_root() -> Path:
    return REPO


@pytest.fixture
def ros_domain(monkeypatch):
    """Reserve a DDS domain id for this test; set it (and LOCALHOST discovery) in os.environ."""
    from domain_coordinator import domain_id
    with domain_id() as did:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(did))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        yield did


@pytest.fixture
def ros_context(ros_domain):
    """A private, initialised rclpy Context on the reserved domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


def child_env(extra: dict | None = None) -> dict:
    """Environment for a child process: this one's (domain id included) plus ``extra``."""
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra or {})
    return env


def interrupt_and_wait(procs, timeout_s: float = 15.0) -> list[int]:
    """SIGINT each running process of ``procs`` and return their exit codes; one still running
    after ``timeout_s`` fails the test with its Python and native stacks (py-spy), then is
    killed, so a shutdown hang says where it hung instead of only that it did."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    stuck = []
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            stuck.append(p)
    if not stuck:
        return [p.returncode for p in procs]
    spy = shutil.which('py-spy') or str(Path(sys.executable).with_name('py-spy'))
    report = []
    for p in stuck:
        stacks = '(no stacks)'
        for extra in (['--native'], []):     # py-spy's native unwinding can crash: then Python only
            try:
                dump = subprocess.run([spy, 'dump', *extra, '--pid', str(p.pid)],
                                      capture_output=True, text=True, timeout=30)
            except (OSError, subprocess.TimeoutExpired) as exc:
                stacks = f'(no stacks: {exc})'
                continue
            stacks = dump.stdout + dump.stderr
            if dump.returncode == 0:
                break
        p.kill()
        _, err = p.communicate()
        report.append(f'{p.args[0]} (pid {p.pid}) still running {timeout_s} s after SIGINT:\n'
                      f'{stacks}\nstderr:\n{(err or "")[-2000:]}')
    pytest.fail('\n\n'.join(report), pytrace=False)

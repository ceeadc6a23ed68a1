"""Shared fixtures: repo paths, executables, and rclpy isolation by DDS domain id.

Two rclpy Contexts on one domain see each other, so every ROS test reserves its own domain
(ros-jazzy-domain-coordinator) and keeps discovery on this host.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# Where the editable/ament install puts console scripts (setup.cfg script_dir).
EXE_DIR = Path(sys.prefix) / 'lib' / 'aerial_manipulator'


def executable(name: str) -> str:
    """Absolute path of one of the package's executables (lib/aerial_manipulator/<name>)."""
    p = EXE_DIR / name
    if p.exists():
        return str(p)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f'executable {name!r} not found in {EXE_DIR} or on PATH')
    return found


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

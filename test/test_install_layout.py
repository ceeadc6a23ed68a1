"""The ament install layout: what `colcon build` then `ros2 run aerial_manipulator <exe>` needs.

Builds the package with colcon (from PyPI) into a temporary workspace, checks the files a
full ROS 2 install relies on, and runs an executable from install/.../lib/aerial_manipulator/
with only the environment that sourcing install/setup.bash would give.
"""
from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

# The executables DESIGN.md's node graph names (its contract with code we do not see).
DESIGN_EXECUTABLES = {
    'mocap_node', 'accel_estimator_node', 'feedforward_node', 'l1_node', 'bridge_node',
    'sim_node', 'virtual_crazyflie', 'bag_record', 'bag_play',
}


def _console_scripts() -> set[str]:
    dist = importlib.metadata.distribution('aerial_manipulator')
    return {ep.name for ep in dist.entry_points if ep.group == 'console_scripts'}


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp('colcon_ws')
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    cmd = [str(colcon), '--log-base', str(ws / 'log'), 'build', '--base-paths', str(REPO),
           '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install')]
    proc = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws / 'install' / 'aerial_manipulator'


def test_every_design_executable_is_declared():
    missing = DESIGN_EXECUTABLES - _console_scripts()
    assert not missing, f'console_scripts missing for {sorted(missing)}'


def test_colcon_layout(colcon_install: Path):
    lib = colcon_install / 'lib' / 'aerial_manipulator'
    for exe in sorted(_console_scripts()):
        assert (lib / exe).is_file(), f'{exe} not installed to {lib}'
        assert os.access(lib / exe, os.X_OK), f'{exe} is not executable'
    share = colcon_install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'aerial_manipulator').is_file()
    assert (share / 'aerial_manipulator' / 'package.xml').is_file()
    for cfg in sorted((REPO / 'config').glob('*.yaml')):
        assert (share / 'aerial_manipulator' / 'config' / cfg.name).is_file(), cfg.name
    assert (share / 'aerial_manipulator' / 'urdf' / 'aerial_manipulator.urdf').is_file()


def test_installed_executable_runs_with_sourced_environment(colcon_install: Path):
    site = next((colcon_install / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ)
    # What `source install/setup.bash` adds for this package.
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(colcon_install),
                                                env.get('AMENT_PREFIX_PATH', '')])
    probe = ('import aerial_manipulator, aerial_manipulator.vehicle_config as v;'
             'print(aerial_manipulator.__file__); print(v.default_config_path())')
    out = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True,
                         text=True, timeout=60, cwd=colcon_install)
    assert out.returncode == 0, out.stderr
    module_file, config_path = out.stdout.split()
    assert Path(module_file).is_relative_to(site), 'imported the source tree, not the install'
    assert Path(config_path) == colcon_install / 'share' / 'aerial_manipulator' / 'config' \
        / 'vehicle.yaml'
    exe = colcon_install / 'lib' / 'aerial_manipulator' / 'flight'
    run = subprocess.run([str(exe), '--help'], env=env, capture_output=True, text=True,
                         timeout=120, cwd=colcon_install)
    assert run.returncode == 0, run.stderr
    assert 'usage' in run.stdout.lower()

"""bag_figures: chapter-5 panels from bags, runs overlaid, sample counts as drawn."""
from __future__ import annotations

import math
import subprocess

import pytest
from rclpy.serialization import serialize_message

from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.reader import cdr_trim
from aerial_manipulator.bag.storage import BagWriter
from aerial_manipulator.runtime import convert
from aerial_manipulator.tools.bag_figures import PANELS, plot_runs
from conftest import child_env, executable

T0 = 5_000_000_000


def _write_run(path, n: int, *, with_l1: bool, namespace: str = '/cf1') -> None:
    """A short flight: arm swing, pitch, position, control torques (n samples at 100 Hz)."""
    types = {'arm/command': 'sensor_msgs/msg/JointState', 'imu': 'sensor_msgs/msg/Imu',
             'control/attitude_reference': 'geometry_msgs/msg/Vector3Stamped',
             'odom': 'nav_msgs/msg/Odometry', 'cmd/pose': 'geometry_msgs/msg/PoseStamped',
             'control/moment': 'geometry_msgs/msg/WrenchStamped',
             'control/feedforward': 'geometry_msgs/msg/WrenchStamped'}
    if with_l1:
        types['control/l1'] = 'geometry_msgs/msg/WrenchStamped'
    w = BagWriter(path)
    w.open()
    conns = {t: w.add_topic(f'{namespace}/{t}', ty) for t, ty in types.items()}
    for k in range(n):
        s = T0 + k * 10_000_000
        th = 0.1 * math.sin(0.2 * k)
        q = (0.0, math.sin(th / 2), 0.0, math.cos(th / 2))
        msgs = {'arm/command': convert.joint_state_msg(s, [0.01 * k, 0.01 * k]),
                'imu': convert.imu_msg(s, q, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)),
                'control/attitude_reference': convert.vector3_msg(s, (0.0, 0.05, 0.0)),
                'odom': convert.odometry_msg(s, (0.01 * k, 0.0, 1.0), q, (0, 0, 0), (0, 0, 0)),
                'cmd/pose': convert.pose_msg(s, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)),
                'control/moment': convert.wrench_msg(s, (0, 0, 2.0), (0.0, 1e-3 * k, 0.0)),
                'control/feedforward': convert.wrench_msg(s, (0, 0, 0), (0.0, -1e-3, 0.0)),
                'control/l1': convert.wrench_msg(s, (0, 0, 0), (0.0, 2e-4, 0.0))}
        for t in types:
            w.write(conns[t], s, cdr_trim(serialize_message(msgs[t]), types[t]))
    w.close()


def test_runs_are_overlaid_with_their_labels(tmp_path):
    _write_run(tmp_path / 'baseline', 40, with_l1=False)
    _write_run(tmp_path / 'full', 30, with_l1=True)
    out = tmp_path / 'fig.png'
    drawn = plot_runs([tmp_path / 'baseline', tmp_path / 'full'], None, out, namespace='/cf1')
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert list(drawn) == list(PANELS)
    # command only (no joint states in these bags); pitch + reference; x, z, cmd x, cmd z;
    # moment + feedforward (+ L1 in the second run).
    assert drawn['manipulator command'] == {'baseline': 40, 'full': 30}
    assert drawn['pitch response'] == {'baseline': 80, 'full': 60}
    assert drawn['translation response'] == {'baseline': 160, 'full': 120}
    assert drawn['control signals'] == {'baseline': 80, 'full': 90}


def test_wrong_namespace_or_labels_is_a_clear_error(tmp_path):
    _write_run(tmp_path / 'run', 5, with_l1=False)
    with pytest.raises(BagError, match='none of the plotted topics'):
        plot_runs([tmp_path / 'run'], None, tmp_path / 'x.png', namespace='/cf2')
    with pytest.raises(BagError, match='2 labels for 1 bags'):
        plot_runs([tmp_path / 'run'], ['a', 'b'], tmp_path / 'x.png', namespace='/cf1')


def test_cli_writes_the_png_and_names_the_runs(tmp_path):
    _write_run(tmp_path / 'static', 10, with_l1=False)
    res = subprocess.run([executable('bag_figures'), str(tmp_path / 'static'), '-o',
                          str(tmp_path / 'f.png'), '--label', '+ L1',
                          '--ros-args', '-r', '__ns:=/cf1'],
                         env=child_env(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert 'pitch response: + L1 20' in res.stdout
    assert (tmp_path / 'f.png').stat().st_size > 10_000

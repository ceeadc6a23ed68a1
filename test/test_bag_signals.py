"""bag_record stops cleanly on SIGINT and SIGTERM, and refuses a bad output path up front."""
from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import Int64

from bag_support import Child, make_executor, wait_acked, wait_subscribed
from conftest import child_env, executable

BEFORE = 300   # messages acknowledged by the recorder before the signal
DURING = 200   # messages published while the signal is handled

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_leaves_a_readable_bag_with_every_message_received(ros_context, tmp_path, sig):
    node = Node('bag_signal_pub', context=ros_context)
    ex = make_executor(ros_context, node)
    # A relative topic under a namespace given the ROS way: --ros-args after our options.
    rec = Child('bag_record', '-o', 'bag', 'count', '--ros-args', '-r', '__ns:=/s',
                cwd=tmp_path)
    try:
        rec.wait_line('bag_record: recording to')
        pub = node.create_publisher(Int64, '/s/count', QOS)
        wait_subscribed(ex, [pub])
        time.sleep(0.2)
        for i in range(BEFORE):
            pub.publish(Int64(data=i))
        wait_acked([pub])
        rec.proc.send_signal(sig)
        for i in range(BEFORE, BEFORE + DURING):
            pub.publish(Int64(data=i))
            time.sleep(0.0005)
        rc, err = rec.wait()
    finally:
        rec.kill()
        node.destroy_node()
    assert rc == 0, err
    assert 'Traceback' not in err
    with Reader(tmp_path / 'bag') as reader:
        values = [deserialize_message(d, Int64).data for _, _, d in reader.messages()]
        assert reader.message_count == len(values)
    # Everything acknowledged before the signal, in order, then possibly some of the rest.
    assert len(values) >= BEFORE
    assert values == list(range(len(values)))
    assert f'  /s/count  std_msgs/msg/Int64  {len(values)}' in rec.lines


def _refused(tmp_path, out: str) -> subprocess.CompletedProcess:
    return subprocess.run([executable('bag_record'), '-o', out, '-a'], cwd=tmp_path,
                          env=child_env(), capture_output=True, text=True, timeout=30)


def test_existing_output_path_is_refused_before_anything_starts(tmp_path):
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'keep.txt').write_text('not a bag')
    res = _refused(tmp_path, 'taken')
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        f"bag_record: error: output path '{tmp_path / 'taken'}' already exists; "
        'give a new directory']
    assert res.stdout == ''
    assert sorted(p.name for p in (tmp_path / 'taken').iterdir()) == ['keep.txt']


def test_unwritable_output_path_is_refused_before_anything_starts(tmp_path):
    if os.geteuid() == 0:
        # Root ignores directory permissions; sysfs refuses mkdir even to root.
        parent = '/sys'
    else:
        parent = tmp_path / 'ro'
        parent.mkdir(mode=0o555)
    res = _refused(tmp_path, f'{parent}/bag')
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"bag_record: error: cannot create '{parent}/bag'")
    assert 'Traceback' not in res.stderr and res.stdout == ''
    assert not os.path.exists(f'{parent}/bag')


def test_invalid_topic_name_is_refused_before_anything_starts(tmp_path):
    res = subprocess.run([executable('bag_record'), '-o', 'bag', '/ok', 'bad name'],
                         cwd=tmp_path, env=child_env(), capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == ["bag_record: error: invalid topic name 'bad name'"]
    assert not (tmp_path / 'bag').exists()

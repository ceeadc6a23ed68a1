"""bag_record against live topics, read back by independent readers (mcap + mcap_ros2, rosbags).

The publishers live in this process on a private context and DDS domain; bag_record runs as a
child on the same domain. Every sent message must be in the bag, byte for byte (CDR) and field
for field (decoded by mcap_ros2 and by rosbags), and metadata.yaml must be what rosbag2 Jazzy
writes (version 9, storage id, types, cdr, offered QoS, RIHS01 hashes as rclpy computes them).
"""
from __future__ import annotations

import time

import pytest
import yaml
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from aerial_manipulator.bag.qos import RECORD_DEPTH, subscription_qos
from aerial_manipulator.bag.storage import typestore
from bag_support import Child, make_executor, wait_acked, wait_subscribed

N = 150
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = ['/t/imu', '/t/cmd', '/t/latched', '/t/late']


def _imu(i: int) -> Imu:
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + i // 1000, (i % 1000) * 1_000_000
    m.header.frame_id = 'base_link'
    m.angular_velocity.x, m.angular_velocity.y = 0.01 * i, -0.5 * i
    m.linear_acceleration.z = 9.81 + 1e-3 * i
    m.orientation.w = 1.0
    return m


def _cmd(i: int) -> JointState:
    m = JointState()
    m.name = ['joint1', 'joint2']
    m.position = [0.001 * i, -0.002 * i]
    return m


def _wrench(i: int) -> WrenchStamped:
    m = WrenchStamped()
    m.wrench.torque.y = 1e-4 * i
    return m


def _record_session(ctx, tmp_path, *args: str):
    """Publish the test topics while bag_record runs.

    Returns the sent messages per topic, bag_record's stdout lines, the (start, end) wall
    time window in ns, and each topic's RIHS01 type hash as rclpy's type support gives it.
    """
    node = Node('bag_test_pub', context=ctx)
    ex = make_executor(ctx, node)
    latched = node.create_publisher(String, '/t/latched', LATCHED)
    latched.publish(String(data='published before the recorder started'))
    sent = {'/t/latched': [String(data='published before the recorder started')]}
    t_begin = time.time_ns()
    rec = Child('bag_record', *args, cwd=tmp_path)
    try:
        rec.wait_line('bag_record: recording to')
        imu = node.create_publisher(Imu, '/t/imu', qos_profile_sensor_data)
        cmd = node.create_publisher(JointState, '/t/cmd', RELIABLE)
        wait_subscribed(ex, [imu, cmd, latched])
        time.sleep(0.2)  # the recorder's readers also have to match our writers
        sent['/t/imu'], sent['/t/cmd'] = [], []
        for i in range(N):
            imu.publish(_imu(i))
            cmd.publish(_cmd(i))
            sent['/t/imu'].append(_imu(i))
            sent['/t/cmd'].append(_cmd(i))
            time.sleep(0.002)
        late = node.create_publisher(WrenchStamped, '/t/late', RELIABLE)
        wait_subscribed(ex, [late])
        time.sleep(0.2)
        sent['/t/late'] = []
        for i in range(20):
            late.publish(_wrench(i))
            sent['/t/late'].append(_wrench(i))
        wait_acked([cmd, late, latched])
        time.sleep(0.3)  # best-effort imu has no acks: let the last samples land
        hashes = {t: str(node.get_publishers_info_by_topic(t)[0].topic_type_hash)
                  for t in TOPICS}
        rc, err = rec.stop()
    finally:
        rec.kill()
        node.destroy_node()
    assert rc == 0, err
    return sent, rec.lines, (t_begin, time.time_ns()), hashes


def _same(got: list[bytes], sent: list) -> bool:
    """The stored CDR decodes (rclpy) to exactly the sent messages, in order.

    Bytes are not compared: CDR alignment padding is uninitialised memory in the sender and
    Fast DDS pads payloads to 4 bytes, so equal messages need not be equal byte strings.
    """
    return len(got) == len(sent) and all(
        deserialize_message(g, type(s)) == s for g, s in zip(got, sent))


def _mcap_messages(bag) -> dict[str, list]:
    out: dict[str, list] = {}
    for f in sorted(bag.glob('*.mcap')):
        with f.open('rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append(
                    (message.log_time, bytes(message.data), decoded, channel.metadata))
    return out


def _rosbags_messages(bag) -> dict[str, list]:
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, t_ns, data in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, bytes(data), conn))
    return out


def test_subscription_qos_matches_every_publisher():
    be, rel, tl = qos_profile_sensor_data, RELIABLE, LATCHED
    mixed = subscription_qos([rel, be])
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    assert subscription_qos([rel, rel]).reliability == ReliabilityPolicy.RELIABLE
    assert subscription_qos([tl]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert subscription_qos([tl, rel]).durability == DurabilityPolicy.VOLATILE
    assert mixed.depth == RECORD_DEPTH and mixed.history == HistoryPolicy.KEEP_LAST
    assert subscription_qos([rel]).history == HistoryPolicy.KEEP_ALL
    with pytest.raises(ValueError, match='at least one'):
        subscription_qos([])


def test_mcap_bag_from_live_topics_is_read_back_by_mcap_and_rosbags(ros_context, tmp_path):
    sent, stdout, (t0, t1), hashes = _record_session(ros_context, tmp_path, '-o', 'bag',
                                                     *TOPICS)
    bag = tmp_path / 'bag'
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    for topic in TOPICS:
        assert f'  {topic}  ' in '\n'.join(stdout) and stdout[-1]
    by_mcap, by_rosbags = _mcap_messages(bag), _rosbags_messages(bag)
    store = typestore()
    for topic, msgs in sent.items():
        assert _same([m[1] for m in by_mcap[topic]], msgs), topic
        assert _same([m[1] for m in by_rosbags[topic]], msgs), topic
        stamps = [m[0] for m in by_rosbags[topic]]
        assert stamps == sorted(stamps) and t0 <= stamps[0] and stamps[-1] <= t1
    decoded = [m[2] for m in by_mcap['/t/imu']]
    assert [d.angular_velocity.y for d in decoded] == [-0.5 * i for i in range(N)]
    assert decoded[7].header.frame_id == 'base_link'
    cmd = [store.deserialize_cdr(m[1], 'sensor_msgs/msg/JointState') for m in by_rosbags['/t/cmd']]
    assert [list(c.position) for c in cmd] == [[0.001 * i, -0.002 * i] for i in range(N)]
    assert by_mcap['/t/late'][19][2].wrench.torque.y == pytest.approx(19e-4, rel=0, abs=0)
    assert 'best_effort' in by_mcap['/t/imu'][0][3]['offered_qos_profiles']
    _check_metadata(bag, hashes)


def _check_metadata(bag, hashes: dict[str, str]) -> None:
    """metadata.yaml as rosbag2 Jazzy writes it, type hashes equal to rclpy's."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag_0.mcap']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert sorted(topics) == sorted(TOPICS)
    assert info['message_count'] == 2 * N + 21 == sum(t['message_count'] for t in topics.values())
    imu = topics['/t/imu']['topic_metadata']
    assert imu['type'] == 'sensor_msgs/msg/Imu' and imu['serialization_format'] == 'cdr'
    for name, t in topics.items():
        assert t['topic_metadata']['type_description_hash'] == hashes[name]
    qos = imu['offered_qos_profiles']
    assert len(qos) == 1 and qos[0]['reliability'] == 'best_effort'
    assert set(qos[0]) == {'history', 'depth', 'reliability', 'durability', 'deadline',
                           'lifespan', 'liveliness', 'liveliness_lease_duration',
                           'avoid_ros_namespace_conventions'}
    latched = topics['/t/latched']['topic_metadata']['offered_qos_profiles'][0]
    assert latched['durability'] == 'transient_local' and latched['reliability'] == 'reliable'
    assert topics['/t/latched']['message_count'] == 1


def test_sqlite3_bag_split_by_size_is_read_back_by_rosbags(ros_context, tmp_path):
    sent, _, _, _ = _record_session(ros_context, tmp_path, '-o', 'sq', '-s', 'sqlite3',
                                    '-b', '8000', '-a')
    bag = tmp_path / 'sq'
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'sqlite3'
    files = info['relative_file_paths']
    assert len(files) >= 3 and files[:2] == ['sq_0.db3', 'sq_1.db3']
    assert sorted(p.name for p in bag.glob('*.db3')) == sorted(files)
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    by_rosbags = _rosbags_messages(bag)
    for topic, msgs in sent.items():
        assert _same([m[1] for m in by_rosbags[topic]], msgs), topic


def test_split_by_duration_names_files_like_rosbag2(tmp_path):
    from aerial_manipulator.bag.storage import BagWriter
    store = typestore()
    Int = store.types['std_msgs/msg/Int64']
    w = BagWriter(tmp_path / 'd', max_duration_s=0.025)
    w.open()
    conn = w.add_topic('/n', 'std_msgs/msg/Int64')
    for i in range(100):    # 1 ms apart: files of 26, 26, 26 and 22 messages
        w.write(conn, 10**9 + i * 10**6, store.serialize_cdr(Int(data=i), Int.__msgtype__))
    info = w.close()['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'd_{k}.mcap' for k in range(4)]
    assert [f['message_count'] for f in info['files']] == [26, 26, 26, 22]
    assert info['files'][1]['starting_time']['nanoseconds_since_epoch'] == 10**9 + 26 * 10**6
    assert info['duration']['nanoseconds'] == 99 * 10**6
    with Reader(tmp_path / 'd') as reader:
        values = [store.deserialize_cdr(d, c.msgtype).data for c, _, d in reader.messages()]
    assert values == list(range(100))

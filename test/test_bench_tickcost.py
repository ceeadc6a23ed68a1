"""The per-phase CPU accounting of ``bench.tickcost`` (its executor and its report; the
benchmark itself is run by hand, docs/performance_realclock.md)."""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from aerial_manipulator.bench import tickcost


def test_every_message_is_counted_once_and_the_parts_add_up_to_the_spin(ros_context):
    node = Node('timed', context=ros_context)
    pub = node.create_publisher(Imu, 'imu', QoSProfile(depth=50))
    out = node.create_publisher(WrenchStamped, 'out', QoSProfile(depth=50))
    answer = serialize_message(WrenchStamped())

    def on_imu(data: bytes) -> None:
        sum(range(2000))                       # some work of the callback's own
        out.publish(answer)
    node.create_subscription(Imu, 'imu', on_imu, QoSProfile(depth=50), raw=True)
    ex = tickcost.PhaseTimedExecutor(context=ros_context)
    ex.add_node(node)
    ex.time_publishers(node)
    try:
        for _ in range(3):                     # the plan is built, then reset
            ex.spin_once(timeout_sec=0.01)
        ex.reset()
        for _ in range(20):
            pub.publish(Imu())
        end = time.monotonic() + 10.0
        while ex.samples('imu') < 20 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        cpu, n = ex.cpu, ex.counts
        assert ex.samples('imu') == 20
        # each message taken once, and each subscription's queue ends on one empty take
        assert n['takes'] == 20 + n['empty_takes'] and n['empty_takes'] >= 1
        assert all(cpu[p] >= 0 for p in (*tickcost.PHASES, 'publish'))
        # the callbacks hold their publishing (the Imu publisher is timed too, but published
        # outside any spin) and the parts are what spin_once spent
        assert 0 < cpu['publish'] and cpu['topic.imu'] == cpu['callbacks'] > 0
        assert sum(cpu[p] for p in tickcost.PHASES) == cpu['spin']
        assert len(ex.spins) >= 1 and sum(ex.spins) == cpu['spin']
    finally:
        ex.shutdown()
        node.destroy_node()


def test_the_report_splits_the_process_into_parts_that_sum_to_it():
    ms = 1_000_000
    r = {'node': 'l1_node', 'rate_hz': 500.0, 'window_s': 10.0, 'ticks': 5000,
         'cpu_ns': {'wait': 200 * ms, 'fill': 100 * ms, 'take': 250 * ms,
                    'callbacks': 1300 * ms, 'executor': 450 * ms, 'spin': 2300 * ms,
                    'publish': 50 * ms, 'topic.imu': 300 * ms, 'topic.control/x': 1000 * ms,
                    'topic.gone': 0},
         'other_threads_ns': 300 * ms, 'echo_ns': 2600 * ms,
         'counts': {'takes': 40000, 'empty_takes': 20000}, 'spins_ns': np.full(9750, 2.0e5),
         'answer': 'control/l1', 'readers': 1}
    rows = tickcost.report(r)
    assert rows[0] == ('### l1_node at 500 Hz: 5000 ticks in 10.0 s; the process 26.0 % of a '
                       'core, the echo 26.0 % (1.00 × the echo); control/l1: 1 reader(s)')
    table = {row.split(' | ')[0][2:]: row.split(' | ')[1:] for row in rows if row.startswith('| ')}
    assert table['callbacks'][:2] == ['260.0', '13.0']        # µs per tick, % of a core
    assert table['other threads (Fast DDS)'][0] == '60.0'
    parts = ('wait', 'fill', 'take', 'callbacks', 'executor', 'other threads (Fast DDS)')
    assert sum(float(table[p][0]) for p in parts) == 520.0     # the process per tick
    assert 'callbacks by topic, µs per tick: control/x 200.0, imu 60.0' in rows
    assert rows[-1] == ('takes per tick 8.00 (empty 4.00); spin_once per tick 1.95, its CPU '
                        'median 200.0 µs, p99 200.0 µs')

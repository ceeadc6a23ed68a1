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


def _spin_until(ex, done, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert done()


def test_each_part_is_timed_where_it_runs_and_a_rebuilt_plan_is_timed_too(ros_context):
    node = Node('timed', context=ros_context)
    source = Node('source', context=ros_context)      # not spun: its publishing is outside
    pub = source.create_publisher(Imu, 'imu', QoSProfile(depth=50))
    out = node.create_publisher(WrenchStamped, 'out', QoSProfile(depth=50))
    answer = serialize_message(WrenchStamped())
    ticks = []

    def on_imu(data: bytes) -> None:
        sum(range(20000))                      # work of the callback's own, beside publishing
        out.publish(answer)
    node.create_subscription(Imu, 'imu', on_imu, QoSProfile(depth=50), raw=True)
    node.create_timer(0.01, lambda: (sum(range(20000)), ticks.append(1)))
    ex = tickcost.PhaseTimedExecutor(context=ros_context)
    ex.add_node(node)
    ex.time_publishers(node)
    try:
        for _ in range(3):
            ex.spin_once(timeout_sec=0.01)
        ex.reset()
        for _ in range(20):
            pub.publish(Imu())
        _spin_until(ex, lambda: ex.samples('imu') == 20 and len(ticks) >= 3)
        cpu, n = dict(ex.cpu), dict(ex.counts)
        # each message taken once, and each subscription's queue ends on one empty take
        assert n['takes'] == 20 + n['empty_takes'] and n['empty_takes'] >= 1
        assert n['waits'] >= 1 and n['fallback_spins'] == 0
        assert cpu['wait'] > 0 and cpu['fill'] > 0 and cpu['take'] > 0
        # the publish is inside the subscription callback and less than it (its own loop)
        assert 0 < cpu['publish'] < cpu['callbacks'] == cpu['topic.imu']
        # the timer's loop is not a subscription callback
        assert cpu['other_callbacks'] > 0
        assert sum(cpu[p] for p in tickcost.PHASES) == cpu['spin'] == sum(ex.spins)
        assert cpu['executor'] >= 0

        # a new entity rebuilds the plan: its wait set is timed as well
        node.create_subscription(Imu, 'imu2', lambda data: None, QoSProfile(depth=5),
                                 raw=True)
        ex.reset()
        pub.publish(Imu())
        _spin_until(ex, lambda: ex.samples('imu') == 1)
        assert ex.cpu['wait'] > 0 and ex.cpu['fill'] > 0 and ex.counts['fallback_spins'] == 0
    finally:
        ex.shutdown()
        node.destroy_node()
        source.destroy_node()


def test_the_report_splits_the_process_into_parts_that_sum_to_it():
    ms = 1_000_000
    cpu = {'wait': 200 * ms, 'fill': 100 * ms, 'take': 250 * ms, 'callbacks': 1300 * ms,
           'other_callbacks': 50 * ms, 'executor': 400 * ms, 'spin': 2300 * ms,
           'publish': 250 * ms, 'topic.imu': 300 * ms, 'topic.control/x': 1000 * ms,
           'topic.gone': 0}
    r = {'node': 'l1_node', 'rate_hz': 500.0, 'window_s': 10.0, 'ticks': 5000, 'cpu_ns': cpu,
         'main_ns': 2400 * ms, 'other_threads_ns': 200 * ms, 'echo_ns': 2600 * ms,
         'counts': {'takes': 40000, 'empty_takes': 20000, 'waits': 9750, 'fallback_spins': 0},
         'spins_ns': np.full(9750, 2.0e5), 'answer': 'control/l1', 'readers': 1}
    rows = tickcost.report(r)
    assert rows[0] == ('### l1_node at 500 Hz: 5000 ticks in 10.0 s; the process 26.0 % of a '
                       'core, the echo 26.0 % (1.00 × the echo); control/l1: 1 reader(s)')
    table = {row.split(' | ')[0][2:]: row.split(' | ')[1:] for row in rows if row.startswith('| ')}
    assert table['subscription callbacks'][:2] == ['260.0', '13.0']   # µs per tick, % core
    assert table['the benchmark loop outside spin_once'][0] == '20.0'
    assert table["the process' other threads (Fast DDS)"][0] == '40.0'
    parts = [label for label, key in tickcost._ROWS if key != 'publish']
    assert sum(float(table[p][0]) for p in parts) == 520.0
    assert table['**the process**'][0] == '**520.0**'
    assert ('subscription callbacks by topic, µs per tick: control/x 200.0, imu 60.0') in rows
    assert rows[-1] == ('takes per tick 8.00 (empty 4.00); spin_once per tick 1.95, its CPU '
                        'median 200.0 µs, p99 200.0 µs')
    r['counts']['fallback_spins'] = 3
    assert tickcost.report(r)[-1].startswith("3 spin_once went to rclpy's own implementation")

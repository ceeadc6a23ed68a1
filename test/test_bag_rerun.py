"""Offline re-run reproduces the live estimator, feedforward and L1 nodes on the same data.

A flight's vehicle topics (imu, control/moment, arm/command, control/attitude_reference,
control/rate_integral, control/attitude_integral under /cf1) are fed to the live
``accel_estimator_node``, ``feedforward_node`` and ``l1_node`` — closing the loop
feedforward → estimator as on the vehicle — while ``bag_record`` records inputs and outputs.
``bag_rerun`` on that bag must give the nodes' outputs to numerical precision, and changed
estimator gains must change them.
"""
from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import rclpy
from geometry_msgs.msg import AccelStamped, Vector3Stamped, WrenchStamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from aerial_manipulator.bag.reader import read_topics, stamps_ns, to_array
from aerial_manipulator.bag.rerun import Rerun, load_inputs, write_csv
from aerial_manipulator.bag.rerun_cli import overrides_from_sets
from aerial_manipulator.runtime.matching import CLOCK_WINDOW_S
from aerial_manipulator.runtime import convert
from aerial_manipulator.nodes.accel_estimator_node import AccelEstimatorNode
from aerial_manipulator.nodes.feedforward_node import FeedforwardNode
from aerial_manipulator.nodes.l1_node import L1Node
from aerial_manipulator.vehicle_config import load_vehicle_config
from bag_support import Child, make_executor, wait_acked
from conftest import child_env, executable

NS = '/cf1'
TICKS = 300
PERIOD_S = 0.004
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
VEHICLE = ('imu', 'control/moment', 'control/attitude_reference', 'control/rate_integral',
           'control/attitude_integral')
OUTPUTS = {'angular_acceleration': (AccelStamped, 'accel.angular'),
           'control/feedforward': (WrenchStamped, 'wrench.torque'),
           'control/l1': (WrenchStamped, 'wrench.torque')}


def _flight_tick(k: int, stamp_ns: int) -> dict:
    """A pitching flight's vehicle topics at tick k (rad, rad/s, N·m)."""
    t = k * PERIOD_S
    gyro = (0.2 * math.sin(3 * t), 1.5 * math.sin(7 * t) + 0.3 * math.cos(19 * t), 0.05 * t)
    pitch = 0.2 * math.sin(7 * t)
    quat = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    return {
        'imu': convert.imu_msg(stamp_ns, quat, gyro, (0.0, 0.0, 9.81)),
        'control/moment': convert.wrench_msg(
            stamp_ns, (0.0, 0.0, 2.2), (1e-4 * math.sin(5 * t), 4e-3 * math.sin(7 * t), 1e-5)),
        'control/attitude_reference': convert.vector3_msg(stamp_ns, (0.0, 0.05, 0.0)),
        'control/rate_integral': convert.vector3_msg(stamp_ns, (0.0, 0.1 * math.sin(t), 0.0)),
        'control/attitude_integral': convert.vector3_msg(stamp_ns, (0.0, 0.02 * t, 0.0)),
    }


def _arm_command(k: int):
    """A new servo set-point every 50 ticks (both links, rad), else None."""
    return None if k % 50 else [0.3 * (k // 50), -0.2 * (k // 50)]


def _spin_until(ex, condition, what: str, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, f'timed out waiting for {what}'
        ex.spin_once(timeout_sec=0.005)


class _Graph:
    """The three live nodes under /cf1 on a private context, plus a tap on their outputs."""

    def __init__(self, domain: int) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain, args=['--ros-args', '-r', f'__ns:={NS}'])
        # The longest match waits the nodes allow: a machine stall between two nodes' callbacks
        # must not turn into a timeout fallback (which the re-run, fed complete data, never
        # takes).
        wait = 1.0
        self.accel = AccelEstimatorNode(context=self.ctx, parameter_overrides=[
            Parameter('match_timeout_s', value=wait)])
        self.ff = FeedforwardNode(context=self.ctx, parameter_overrides=[
            Parameter('accel_timeout_s', value=wait)])
        self.l1 = L1Node(context=self.ctx, parameter_overrides=[
            Parameter('match_timeout_s', value=wait)])
        self.node = Node('bag_rerun_flight', context=self.ctx)
        self.live: dict[str, dict[int, np.ndarray]] = {t: {} for t in OUTPUTS}
        for topic, (cls, path) in OUTPUTS.items():
            qos = BEST_EFFORT if topic == 'angular_acceleration' else QOS
            self.node.create_subscription(cls, f'{NS}/{topic}', self._tap(topic, path), qos)
        self.ex = make_executor(self.ctx, self.accel, self.ff, self.l1, self.node)
        types = {'imu': Imu, 'control/moment': WrenchStamped}
        self.pubs = {t: self.node.create_publisher(types.get(t, Vector3Stamped), f'{NS}/{t}',
                                                   QOS) for t in VEHICLE}
        self.command = self.node.create_publisher(JointState, f'{NS}/arm/command', QOS)

    def _tap(self, topic: str, path: str):
        def cb(msg) -> None:
            v = to_array([(0, msg)], path)[1][0]
            self.live[topic][convert.stamp_to_ns(msg.header.stamp)] = v
        return cb

    def step(self, k: int, stamp: int) -> None:
        """One lockstep tick: every input in the nodes' buffers before the imu sample."""
        msgs = _flight_tick(k, stamp)
        cmd = _arm_command(k)
        if cmd is not None:
            self.command.publish(convert.joint_state_msg(stamp, cmd))
            _spin_until(self.ex, lambda: np.allclose(self.ff.command, cmd), f'command {k}')
        for t in VEHICLE[1:]:
            self.pubs[t].publish(msgs[t])
        # control/moment is accel_estimator_node's: l1_node in the PI form does not take it
        # on a live clock (its buffer there stays empty)
        bufs = {**self.l1.matcher.buffers, **self.accel.matcher.buffers}
        _spin_until(self.ex, lambda: all(bufs[t].latest_stamp == stamp for t in VEHICLE[1:]),
                    f'inputs {k}')
        self.pubs['imu'].publish(msgs['imu'])
        _spin_until(self.ex, lambda: all(stamp in v for v in self.live.values()), f'outputs {k}')


    def close(self) -> None:
        self.ex.shutdown()
        for n in (self.accel, self.ff, self.l1, self.node):
            n.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _fly(domain: int, tmp_path) -> dict[str, dict[int, np.ndarray]]:
    """Fly the graph in lockstep while bag_record records; return the live outputs by stamp.

    Lockstep (each tick's inputs are in the nodes' buffers before its imu sample, the next
    tick waits for the outputs) means no best-effort sample is lost and no match times out,
    however loaded the machine is.
    """
    g = _Graph(domain)
    topics = [f'{NS}/{t}' for t in (*VEHICLE, 'arm/command', *OUTPUTS)]
    rec = Child('bag_record', '-o', 'flight', *topics, cwd=tmp_path)
    try:
        def recorded(t: str) -> bool:
            return any(i.node_name == 'bag_recorder'
                       for i in g.node.get_subscriptions_info_by_topic(t))
        _spin_until(g.ex, lambda: all(recorded(t) for t in topics), 'the recorder', 30.0)
        end = time.monotonic() + 0.6   # past the nodes' 0.2 s publisher-count cache
        _spin_until(g.ex, lambda: time.monotonic() > end, 'settling')
        # Stamps in the past: lockstep runs faster than the flight's own clock, and the
        # nodes refuse stamps more than 0.5 s ahead of theirs. Further back than the nodes'
        # clock window: a replayed stream, not a live source, so no sample is aged out as
        # stale however long a loaded machine takes (runtime.matching, CLOCK_WINDOW_S).
        t0 = time.time_ns() - int((CLOCK_WINDOW_S + 2 * TICKS * PERIOD_S + 5.0) * 1e9)
        for k in range(TICKS):
            g.step(k, t0 + int(k * PERIOD_S * 1e9))
        wait_acked([*g.pubs.values(), g.command])
        end = time.monotonic() + 0.5
        _spin_until(g.ex, lambda: time.monotonic() > end, 'the recorder')
        rc, err = rec.stop()
    finally:
        rec.kill()
        g.close()
    assert rc == 0, err
    return g.live


def _by_stamp(samples, path: str) -> dict[int, np.ndarray]:
    return dict(zip(stamps_ns(samples).tolist(), to_array(samples, path)[1]))


def _complete_ticks(recorded: dict, stamps: list[int]) -> int:
    """How many leading ticks the re-run can reproduce exactly.

    The live feedforward is an input of the estimator (subtracted from the moment), and the
    node publishes it reliable but only 10 deep (KEEP_LAST): a recorder stalled longer than
    that by a loaded machine misses samples, whatever its own QoS. The estimate at tick k
    uses the feedforward of tick k - 1, so ticks up to the first missing one are exact.
    """
    have = set(stamps_ns(recorded[f'{NS}/control/feedforward']).tolist())
    missing = [k for k, t in enumerate(stamps) if t not in have]
    return missing[0] + 1 if missing else len(stamps)


def test_offline_rerun_reproduces_the_live_nodes(ros_domain, tmp_path):
    live = _fly(ros_domain, tmp_path)
    bag = tmp_path / 'flight'
    recorded = read_topics(bag, None)
    assert [len(recorded[f'{NS}/{t}']) for t in VEHICLE] == [TICKS] * len(VEHICLE)
    assert [len(v) for v in live.values()] == [TICKS] * 3
    stamps = sorted(live['angular_acceleration'])
    for topic, (_, path) in OUTPUTS.items():
        values = np.array([live[topic][t] for t in stamps])
        assert np.max(np.abs(values[:, 1])) > 1e-4, topic   # real signals, not zeros
        # What the recorder got of each live output is that output.
        got = _by_stamp(recorded[f'{NS}/{topic}'], path)
        assert len(got) >= 0.8 * TICKS
        np.testing.assert_array_equal(list(got.values()), [live[topic][t] for t in got])
    n = _complete_ticks(recorded, stamps)
    assert n >= 100, f'the recorder missed the feedforward of tick {n - 1}'

    # The CLI, as a user runs it: bag in, bag out, same namespace.
    res = subprocess.run([executable('bag_rerun'), str(bag), '-o', str(tmp_path / 'rerun'),
                          '--namespace', NS], env=child_env(), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    off = read_topics(tmp_path / 'rerun', list(OUTPUTS), namespace=NS)
    for topic, (_, path) in OUTPUTS.items():
        by_stamp = _by_stamp(off[topic], path)
        assert sorted(by_stamp) == stamps, topic
        upto = TICKS if topic == 'control/l1' else n   # L1 does not depend on the estimate
        np.testing.assert_allclose([by_stamp[t] for t in stamps[:upto]],
                                   [live[topic][t] for t in stamps[:upto]], rtol=0.0,
                                   atol=1e-12, err_msg=topic)

    # The CSV form holds the same numbers, one row per output sample.
    outputs = Rerun(load_vehicle_config()).run(load_inputs(bag, namespace=NS))
    assert write_csv(outputs, tmp_path / 'rerun.csv') == 5 * TICKS
    rows = [r.split(',') for r in (tmp_path / 'rerun.csv').read_text().splitlines()]
    assert rows[0] == ['stamp_ns', 'topic', 'x', 'y', 'z']
    csv_accel = [[float(v) for v in r[2:]] for r in rows[1:] if r[1] == 'angular_acceleration']
    np.testing.assert_array_equal(csv_accel, [v for _, v in outputs['angular_acceleration']])

    # Other gains, same flight: a different estimate (the estimator really ran offline).
    overrides = overrides_from_sets(['k_p_1_s=80'])
    assert overrides == {'estimator': {'k_p_1_s': 80}}
    other = Rerun(load_vehicle_config(overrides=overrides)).run(load_inputs(bag, namespace=NS))
    other = np.array([v for _, v in other['angular_acceleration']])
    base = np.array([live['angular_acceleration'][t] for t in stamps])
    assert np.max(np.abs(other[50:, 1] - base[50:, 1])) > 0.05

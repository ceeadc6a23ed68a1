"""The control-path nodes behind a vehicle with a real clock (issue 16): jittered stamps,
reordered and late topics, empty and wrong frames, a node held back by SIGSTOP.

The in-process tests drive a node sample by sample (nodes_harness) with synthetic stamps and
compare every output with the ROS-free core run on the same samples; the SIGSTOP test runs
l1_node as a process behind a publisher stamping with the wall clock."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.model.rotation import euler_zyx_to_quat, quat_to_euler_zyx
from aerial_manipulator.runtime import convert as cv
from aerial_manipulator.runtime.common import SENSOR_QOS
from aerial_manipulator.nodes.l1_node import L1Node
from aerial_manipulator.runtime.matching import MAX_INPUT_AGE_S
from aerial_manipulator.vehicle_config import load_vehicle_config
from nodes_harness import Harness

T0 = 1_000_000_000
TOPICS = ('control/attitude_reference', 'control/rate_integral', 'control/attitude_integral')
#: A match timeout far above every wait here: a sample that waited for it would show.
PARAMS = {'diagnostics_period_s': 0.1, 'match_timeout_s': 1.0}


def _stamps(n: int, seed: int = 0) -> list[int]:
    """n stamps 2 ms ± 30 % apart, a 2× gap every 40th and a 5× gap every 97th (ns)."""
    rng = np.random.default_rng(seed)
    dt = (2_000_000 * rng.uniform(0.7, 1.3, n)).astype(int)
    dt[::40], dt[::97] = 4_000_000, 10_000_000
    return list(T0 + np.cumsum(dt))


def _tick(t: int, k: int):
    """imu and the three vehicle topics of tick k at stamp t: a smooth pitch motion."""
    s = k * 0.002
    pitch, rate = 0.1 * np.sin(3.0 * s), 0.3 * np.cos(3.0 * s)
    imu = cv.imu_msg(t, euler_zyx_to_quat(0.0, pitch, 0.0), (0.0, rate, 0.0), (0.0, 0.0, 9.81))
    vec = {TOPICS[0]: (0.0, 0.05, 0.0), TOPICS[1]: (0.0, 0.01 * np.sin(s), 0.0),
           TOPICS[2]: (0.0, 0.002 * s, 0.0)}
    return imu, {topic: cv.vector3_msg(t, v) for topic, v in vec.items()}


def _core_u(core: L1Augmentation, imu_msg: Imu, vecs: dict, dt: float) -> float:
    """What the node computes for one sample (l1_node.on_matched), on the ROS-free core."""
    imu = cv.imu_from_msg(imu_msg)
    values = {t: np.array([v.vector.x, v.vector.y, v.vector.z]) for t, v in vecs.items()}
    states = np.array([quat_to_euler_zyx(imu.quaternion), imu.gyro, values[TOPICS[1]],
                       values[TOPICS[2]]]).T
    return float(core.update(states, values[TOPICS[0]], dt)[1])


def _l1_harness(ctx) -> Harness:
    h = Harness(ctx, L1Node, PARAMS, listen=[(WrenchStamped, 'control/l1')])
    h.publisher(Imu, 'imu', qos=SENSOR_QOS)
    for t in TOPICS:
        h.publisher(Vector3Stamped, t)
    h.connect(['imu', *TOPICS], ['control/l1'])
    return h


def _spin_for(h: Harness, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        h.ex.spin_once(timeout_sec=0.002)


def _events(h: Harness) -> dict[str, int]:
    return {k[6:]: int(v) for k, v in h.diagnostics().items() if k.startswith('event.')}


def test_l1_node_reordered_late_jittered_stream_equals_the_core(ros_context):
    """Jittered stamps (±30 %, 2× and 5× gaps); the vehicle topics before imu, after it, or
    interleaved, and every 7th tick one of them 15 ms late: every sample is answered, each
    answer equals L1Augmentation on the same samples (1e-12 N·m), nothing is held, shed or
    timed out."""
    cfg = load_vehicle_config()
    core = L1Augmentation.from_config(cfg)
    h = _l1_harness(ros_context)
    try:
        stamps = _stamps(300)
        prev, worst = None, 0.0
        for k, t in enumerate(stamps):
            imu, vecs = _tick(t, k)
            aux = [(topic, vecs[topic]) for topic in TOPICS]
            late = [aux.pop(k // 7 % 3)] if k % 7 == 3 else []
            order = {0: aux + [('imu', imu)], 1: [('imu', imu)] + aux,
                     2: aux[:1] + [('imu', imu)] + aux[1:]}[k % 3]
            for topic, msg in order:
                h.send(topic, msg)
            if late:
                _spin_for(h, 0.015)
            out = h.step_for_stamp(late, 'control/l1', t)
            dt = cfg.l1.adaptation_period_s if prev is None else (t - prev) * 1e-9
            prev = t
            worst = max(worst, abs(out.wrench.torque.y - _core_u(core, imu, vecs, dt)))
        ev = _events(h)
        print(f'{len(stamps)} jittered, reordered samples: max |u_a(node) − u_a(core)| '
              f'{worst:.2e} N·m; events {ev}')
        assert worst < 1e-12
        assert not [e for e in ev if e.startswith(('timeout', 'held', 'shed', 'stale'))]
    finally:
        h.close()


def test_l1_node_empty_frame_accepted_wrong_frame_releases_the_tick_at_once(ros_context,
                                                                            capfd):
    """frame_id '' on a vehicle topic: taken as base_link, the answer is the core's on that
    value, counted ``frame_empty.<topic>`` and warned once for two such samples. A wrong
    frame ('map'): rejected with reason frame_id, and the tick released at once with the
    held value (``held.<topic>``; no timeout counted, far sooner than the 1 s timeout)."""
    cfg = load_vehicle_config()
    core = L1Augmentation.from_config(cfg)
    h = _l1_harness(ros_context)
    try:
        held = None
        for k in range(6):
            t = T0 + k * 2_000_000
            imu, vecs = _tick(t, k)
            if k in (2, 3):
                vecs[TOPICS[0]].header.frame_id = ''
            sends = [(topic, vecs[topic]) for topic in TOPICS] + [('imu', imu)]
            start = time.monotonic()
            if k == 4:
                bad = _tick(t, k)[1][TOPICS[1]]
                bad.header.frame_id = 'map'
                sends[1] = (TOPICS[1], bad)
                vecs[TOPICS[1]] = held          # the node's fallback: the last one received
            out = h.step_for_stamp(sends, 'control/l1', t)
            waited = time.monotonic() - start
            expect = _core_u(core, imu, vecs, 0.002)
            assert out.wrench.torque.y == pytest.approx(expect, abs=1e-12)
            if k == 4:
                assert waited < 0.5, f'the refused sample held its tick {waited:.3f} s'
            held = vecs[TOPICS[1]]
        ev = _events(h)
        d = h.diagnostics()
        assert ev.get(f'frame_empty.{TOPICS[0]}') == 2 and ev.get(f'held.{TOPICS[1]}') == 1
        assert not [e for e in ev if e.startswith('timeout')]
        assert d[f'rejected.{TOPICS[1]}.frame_id'] == '1'
        err = capfd.readouterr().err
        assert err.count("header.frame_id '' taken as the contract's frame") == 1
        assert "header.frame_id is 'map', expected 'base_link'" in err
    finally:
        h.close()


def _ticks_accel(stamps):
    """accel_estimator_node's inputs per tick: imu, the vehicle's moment and the applied
    feedforward inside it (stamped alike)."""
    out = []
    for k, t in enumerate(stamps):
        s = k * 0.002
        out.append((t, {'imu': cv.imu_msg(t, (0.0, 0.0, 0.0, 1.0), (0.0, 0.3 * np.sin(5 * s), 0.0),
                                          (0.0, 0.0, 9.81)),
                        'control/moment': cv.wrench_msg(t, (0, 0, 0), (0.0, 1e-3 * np.sin(s), 0.0)),
                        'control/feedforward_applied': cv.wrench_msg(
                            t, (0, 0, 0), (0.0, 2e-4 * np.cos(s), 0.0))}))
    return out


def _ticks_feedforward(stamps):
    """feedforward_node's inputs per tick (``match_command``: a command every tick, as the
    lockstep mission sends): imu, arm/command, angular_acceleration."""
    out = []
    for k, t in enumerate(stamps):
        s = k * 0.002
        pitch = 0.05 * np.sin(2 * s)
        out.append((t, {'imu': cv.imu_msg(t, euler_zyx_to_quat(0.0, pitch, 0.0),
                                          (0.0, 0.1 * np.cos(2 * s), 0.0), (0.0, 0.0, 9.81)),
                        'arm/command': cv.joint_state_msg(t, (-1.0 + 0.5 * np.sin(s), -0.5)),
                        'angular_acceleration': cv.angular_accel_msg(
                            t, (0.0, 0.2 * np.sin(3 * s), 0.0))}))
    return out


NODE_CASES = {
    'accel_estimator_node': ('AccelEstimatorNode', _ticks_accel, 'angular_acceleration',
                             {'match_timeout_s': 1.0}),
    'feedforward_node': ('FeedforwardNode', _ticks_feedforward, 'control/feedforward',
                         {'accel_timeout_s': 1.0, 'match_command': True}),
}


def _drive(ctx, name: str, ticks, *, reorder: bool) -> list[float]:
    """Run node ``name`` on ``ticks``; in order (every input of a tick, imu last, the answer
    awaited), or reordered (module doc of the l1 case: before/after/interleaved, every 7th
    tick one auxiliary topic 15 ms late). Returns the y component of every answer."""
    import importlib
    cls_name, _, out_topic, params = NODE_CASES[name]
    cls = getattr(importlib.import_module(f'aerial_manipulator.nodes.{name}'), cls_name)
    out_type = type(cv.angular_accel_msg(1, (0, 0, 0))) if out_topic == 'angular_acceleration' \
        else WrenchStamped
    h = Harness(ctx, cls, {'diagnostics_period_s': 0.1, **params}, listen=[(out_type, out_topic)])
    try:
        topics = list(ticks[0][1])
        for topic in topics:
            h.publisher(type(ticks[0][1][topic]), topic,
                        **({'qos': SENSOR_QOS} if topic in ('imu', 'angular_acceleration') else {}))
        h.connect(topics, [out_topic])
        values = []
        for k, (t, msgs) in enumerate(ticks):
            aux = [(tp, m) for tp, m in msgs.items() if tp != 'imu']
            late = [aux.pop(k // 7 % len(aux))] if reorder and k % 7 == 3 else []
            order = ({0: aux + [('imu', msgs['imu'])], 1: [('imu', msgs['imu'])] + aux,
                      2: aux[:1] + [('imu', msgs['imu'])] + aux[1:]}[k % 3] if reorder
                     else aux + [('imu', msgs['imu'])])
            for topic, m in order:
                h.send(topic, m)
            if late:
                _spin_for(h, 0.015)
            out = h.step_for_stamp(late, out_topic, t)
            values.append(out.accel.angular.y if out_topic == 'angular_acceleration'
                          else out.wrench.torque.y)
        ev = _events(h)
        assert not [e for e in ev if e.startswith(('timeout', 'held', 'shed', 'stale'))], ev
        return values
    finally:
        h.close()


@pytest.mark.parametrize('name', list(NODE_CASES))
def test_node_reordered_late_jittered_stream_equals_the_in_order_run(ros_context, name):
    """accel_estimator_node and feedforward_node on jittered stamps with their auxiliary
    topics before, after or around imu and one 15 ms late every 7th tick: every sample is
    answered, and every answer equals the run on the same samples delivered in order (each
    of which the nodes' own tests compare with the core)."""
    ticks = NODE_CASES[name][1](_stamps(150, seed=2))
    reordered = _drive(ros_context, name, ticks, reorder=True)
    in_order = _drive(ros_context, name, ticks, reorder=False)
    worst = float(np.max(np.abs(np.subtract(reordered, in_order))))
    print(f'{name}: {len(ticks)} samples, max |reordered − in order| {worst:.2e}')
    assert len(reordered) == len(ticks) and worst == 0.0


def test_l1_node_held_back_answers_only_fresh_samples(ros_domain, tmp_path):
    """l1_node as a process behind the benchmark's vehicle (plain rclpy, wall-clock stamps,
    500 Hz ± 30 %), stopped (SIGSTOP) for 0.3 s and continued: none of the samples stamped in
    the stop more than the augmentation timeout before SIGCONT is answered (by stamp, at the
    probe: no probe delay enters), the oldest input the node answered in the whole run is
    ≤ 0.1 s old (its /diagnostics), the samples it dropped are counted there (stale, shed,
    match_overflow), and it answers again within 0.2 s of SIGCONT."""
    from diagnostic_msgs.msg import DiagnosticArray

    from aerial_manipulator.dds import apply_dds_defaults
    from aerial_manipulator.runtime.executor import LeanExecutor
    from aerial_manipulator.bench import realclock as bench_realclock
    from aerial_manipulator.harness.procs import ProcessGroup, graph_ready, wait_until
    from conftest import child_env
    env = child_env()
    apply_dds_defaults(env)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node('probe', context=ctx)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    rel = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    answers, diag = [], {}
    node.create_subscription(WrenchStamped, 'control/l1', lambda m: answers.append(
        (time.time_ns(), cv.stamp_to_ns(m.header.stamp))), rel)

    def on_diag(msg):
        for st in msg.status:
            if st.name.endswith('l1_node'):
                diag.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, rel)

    def spin(dt):
        ex.spin_once(timeout_sec=dt)
    with ProcessGroup(tmp_path, env=env) as group:
        try:
            proc = group.start('l1_node', params={'diagnostics_period_s': 0.2})
            wait_until(lambda: graph_ready(node, publishers={'control/l1': 1}), spin=spin,
                       timeout_s=30.0, what='l1_node', group=group)
            vehicle = subprocess.Popen(
                [sys.executable, bench_realclock.__file__, '--vehicle', '--rate', '500',
                 '--seconds', '5'], env=env, stdin=subprocess.DEVNULL,
                stdout=open(tmp_path / 'vehicle.log', 'wb'), stderr=subprocess.STDOUT)
            wait_until(lambda: len(answers) > 20, spin=spin, timeout_s=30.0,
                       what='l1_node answering', group=group)
            os.kill(proc.popen.pid, signal.SIGSTOP)
            stopped = time.time_ns()
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                spin(0.01)
            os.kill(proc.popen.pid, signal.SIGCONT)
            resumed = time.time_ns()
            wait_until(lambda: vehicle.poll() is not None, spin=spin, timeout_s=30.0,
                       what='the vehicle to finish', group=group)
            wait_until(lambda: any(f'event.{e}' in diag for e in ('stale', 'shed',
                                                                  'match_overflow')),
                       spin=spin, timeout_s=5.0,
                       what='drops counted on /diagnostics', group=group)
        finally:
            os.kill(proc.popen.pid, signal.SIGCONT)
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    ages = np.array([(r - s) * 1e-9 for r, s in answers])
    after = [(r, s) for r, s in answers if r > resumed]
    stale_window = (stopped + 5_000_000, resumed - int(MAX_INPUT_AGE_S * 1e9) - 5_000_000)
    stale_answered = [s for _, s in answers if stale_window[0] < s < stale_window[1]]
    dropped = {e: int(diag.get(f'event.{e}', '0')) for e in ('stale', 'shed', 'match_overflow')}
    node_max = float(diag['value.answered_age_max_ms'])
    print(f'{len(answers)} answers; oldest input answered (node) {node_max:.1f} ms; age at the '
          f'probe max {ages.max() * 1e3:.1f} ms, median {np.median(ages) * 1e3:.2f} ms; '
          f'{len(stale_answered)} answered of those stamped in the stop more than 0.1 s before '
          f'SIGCONT; first answer {(after[0][0] - resumed) * 1e-6:.1f} ms after SIGCONT; dropped '
          f'{dropped}; events { {k[6:]: v for k, v in diag.items() if k.startswith("event.")} }')
    assert node_max <= MAX_INPUT_AGE_S * 1e3
    assert not stale_answered
    assert after and after[0][0] - resumed < 0.2e9
    assert sum(dropped.values()) >= 1

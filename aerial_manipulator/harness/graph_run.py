"""Fly one configuration of the ROS graph in lockstep and record what the metrics need.

Used by the main job (``flight``), the graph tests and the benchmarks. One run:

1. starts the ground-side nodes — ``mocap_node``, ``accel_estimator_node``,
   ``feedforward_node`` (``mode`` of the configuration) and, for L1 configurations,
   ``l1_node`` — as separate processes from their console scripts (or all of them plus
   ``sim_node`` in one ``composed`` process), every one with ``use_sim_time`` and
   ``--ros-args -r __ns:=<namespace>``;
2. waits until their publishers and subscriptions are on the graph;
3. starts ``sim_node`` (``real_time_factor`` 0, a mission flown from a hover) with
   ``lockstep_expect`` naming the answer topics, so its first tick is held until the graph answers it;
4. records, from its own node, the topics a :class:`~aerial_manipulator.sim.scenarios.Trajectory`
   is made of, joined by stamp at the ground truth's 100 Hz — and, when asked, every topic of
   the namespace into a rosbag2 bag with :class:`aerial_manipulator.bag.record.Recorder`;
5. stops when the mission's sim time is over and shuts the processes down (SIGINT first).

The node parameters that make a lockstep run deterministic are set here: the stamp matchers'
wall-clock timeouts are raised to ``lockstep_timeout_s``, so a busy machine slows the run
instead of changing its inputs.

Over 400 lines: one lockstep run from start to result (configurations, start order, start hold,
the recorder's tap, the result), whose waits depend on one another.
"""
from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime.common import make_executor
from aerial_manipulator.runtime.convert import stamp_to_ns
from aerial_manipulator.runtime.executor import LeanExecutor
from aerial_manipulator.runtime.intra import IntraProcessBus
from aerial_manipulator.sim.mission import FLIGHT_TEST_PAYLOAD_KG, mission_scenario
from aerial_manipulator.sim.scenarios import Trajectory
from aerial_manipulator.harness.procs import (ProcessGroup, graph_ready, node_sections_file,
                                            wait_until)

#: Wall seconds sim_node holds its first tick, so this process' tap and recorder join first.
START_HOLD_S = 1.5
#: A run ends early when the airframe comes this close to the floor, m (it hovered at 1 m).
CRASH_HEIGHT_M = 0.1
RECORD_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True)
class Configuration:
    """Which ground-side algorithms run: feedforward mode and whether L1 runs; the payload
    the feedforward models (kg, ``None``: the node's default, the vehicle config's) and its
    gravity form (``None``: the node's default)."""

    name: str
    feedforward: str
    l1: bool
    payload_mass: float | None = None
    gravity_reference: str | None = None

    @classmethod
    def of(cls, scenario) -> 'Configuration':
        """The ground side a headless :class:`~aerial_manipulator.sim.scenarios.Scenario`
        runs in-process: its feedforward mode, L1, modelled payload and gravity form."""
        return cls(scenario.name, scenario.feedforward, scenario.l1,
                   float(scenario.modelled_payload_kg), scenario.gravity_reference)


CONFIGURATIONS = (Configuration('baseline', 'off', False),
                  Configuration('feedforward', 'full', False),
                  Configuration('feedforward + L1', 'full', True))


@dataclass
class RunResult:
    """One run: its trajectory (100 Hz), wall time s, sim time flown s, log directory, bag,
    messages recorded per topic, whether it ended early in a crash, the sim and wall
    seconds of the run once it was moving (past the held first tick; None if not seen), and
    the answers the recorder received (``'control/feedforward'`` / ``'control/l1'`` →
    {stamp ns: torque y}: the trajectory fills a sample it missed, these do not)."""

    config: Configuration
    trajectory: Trajectory
    wall_s: float
    sim_s: float
    log_dir: Path
    bag_dir: Path | None = None
    topic_counts: dict = field(default_factory=dict)
    crashed: bool = False
    moving: tuple[float, float] | None = None
    answers: dict = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        """Sim time / wall time while moving (start-up and the start hold excluded), else
        over the whole run."""
        if self.moving is not None and self.moving[1] > 0.0:
            return self.moving[0] / self.moving[1]
        return self.sim_s / self.wall_s


class _Moving:
    """When a run's sim time first advanced past its first sample (the held first tick)."""

    def __init__(self) -> None:
        self.first_s: float | None = None
        self.since: tuple[float, float] | None = None   # (sim s, wall perf_counter)

    def see(self, sim_s: float) -> None:
        if self.first_s is None:
            if sim_s > 0.0:
                self.first_s = sim_s
        elif self.since is None and sim_s > self.first_s:
            self.since = (sim_s, time.perf_counter())

    def result(self, sim_s: float) -> tuple[float, float] | None:
        if self.since is None:
            return None
        return sim_s - self.since[0], time.perf_counter() - self.since[1]


def node_params(cfg: Configuration, *, lockstep_timeout_s: float | None) -> dict[str, dict]:
    """Per-executable parameters of a run of ``cfg``; with ``lockstep_timeout_s`` the stamp
    matchers wait that long (≤ 1 s) for a tick's inputs (lockstep), else their defaults."""
    common = {'use_sim_time': True}
    wait = {} if lockstep_timeout_s is None else {'match_timeout_s': min(lockstep_timeout_s,
                                                                         1.0)}
    # lockstep: the arm command of the tick before each imu sample, waited for (determinism)
    ff_wait = ({'accel_timeout_s': wait['match_timeout_s'], 'match_command': True}
               if wait else {})
    ff = {**common, 'mode': cfg.feedforward, **ff_wait}
    if cfg.payload_mass is not None:
        ff['payload_mass'] = float(cfg.payload_mass)
    if cfg.gravity_reference is not None:
        ff['gravity_reference'] = cfg.gravity_reference
    out = {'mocap_node': dict(common),
           'accel_estimator_node': {**common, **wait},
           'feedforward_node': ff}
    if cfg.l1:
        out['l1_node'] = {**common, **wait}
    return out


def sim_params(*, duration_s: float, seed: int, payload_kg: float, expect: list[str],
               lockstep_timeout_s: float, mission: str = 'flight_test',
               start_hold_s: float = 0.0) -> dict:
    return {'real_time_factor': 0.0, 'mission': mission, 'start_airborne': True,
            'start_hold_s': float(start_hold_s),
            'mission_duration_s': float(duration_s), 'seed': int(seed),
            'payload_mass': float(payload_kg), 'lockstep_expect': ','.join(expect),
            'lockstep_timeout_s': float(lockstep_timeout_s)}


class TrajectoryTap:
    """Subscribes the topics of a :class:`Trajectory` on ``node`` and joins them by stamp."""

    TOPICS = {  # topic: (type module, type name)
        'sim/ground_truth': ('nav_msgs.msg', 'Odometry'),
        'control/attitude_reference': ('geometry_msgs.msg', 'Vector3Stamped'),
        'control/moment': ('geometry_msgs.msg', 'WrenchStamped'),
        'control/feedforward': ('geometry_msgs.msg', 'WrenchStamped'),
        'control/l1': ('geometry_msgs.msg', 'WrenchStamped'),
        'arm/command': ('sensor_msgs.msg', 'JointState'),
        'sim/arm_joint_states': ('sensor_msgs.msg', 'JointState'),
    }

    def __init__(self, node: Node) -> None:
        import importlib
        self.data: dict[str, dict[int, tuple]] = {t: {} for t in self.TOPICS}
        self._last_truth_ns = 0
        for topic, (mod, name) in self.TOPICS.items():
            cls = getattr(importlib.import_module(mod), name)
            node.create_subscription(cls, topic, self._callback(topic), RECORD_QOS)

    def _callback(self, topic: str) -> Callable:
        store = self.data[topic]
        extract = _EXTRACT[topic]

        truth = topic == 'sim/ground_truth'

        def cb(msg) -> None:
            ns = stamp_to_ns(msg.header.stamp)
            store[ns] = extract(msg)
            if truth and ns > self._last_truth_ns:
                self._last_truth_ns = ns
        return cb

    def drain(self, spin, topics, *, min_s: float = 0.3, timeout_s: float = 10.0) -> bool:
        """Spin (``spin(dt)``) until each of ``topics`` has delivered a sample stamped at or
        after the latest ground truth (at least ``min_s``, at most ``timeout_s`` wall s).

        Why: an executor takes one message per ready subscription per wake-up, so when this
        process lags, the 100 Hz truth runs ahead of the 500 Hz answers in sim time; a run
        stopped on the truth's stamp would otherwise miss the last answers (seen under load:
        up to 0.2 sim s of u_ff/u_l1 absent). Returns whether they caught up."""
        until = self._last_truth_ns
        start = time.perf_counter()
        while True:
            caught = all(self.data[t] and max(self.data[t]) >= until for t in topics)
            waited = time.perf_counter() - start
            if (caught and waited >= min_s) or waited >= timeout_s:
                return caught
            spin(0.02)

    def answers(self) -> dict[str, dict[int, float]]:
        """The ground-side answers received, by stamp (ns → torque y, N·m)."""
        return {t: dict(self.data[t]) for t in ('control/feedforward', 'control/l1')}

    @property
    def last_truth_s(self) -> float:
        """The latest ground-truth stamp received, s (0 before any)."""
        return self._last_truth_ns * 1e-9

    @property
    def crashed(self) -> bool:
        """The vehicle is down: its base within :data:`CRASH_HEIGHT_M` of the floor."""
        truth = self.data['sim/ground_truth']
        return bool(truth) and truth[self._last_truth_ns][0][2] < CRASH_HEIGHT_M

    def trajectory(self, name: str, hold, window=(0.0, math.inf), *,
                   until_s: float = math.inf) -> Trajectory:
        """The joined samples at the ground truth's stamps up to ``until_s`` (absent answers
        count as 0); ``hold`` the position setpoint, m, or a function of t (s) giving it. Pass the run's stop: the graph flies on while the recorder drains, and
        how far depends on the host (two main-job runs: to 4.20 s and 4.28 s of a 4 s
        mission, 5.219° vs 5.171° RMS over a window open at the end)."""
        d = self.data
        until_ns = until_s * 1e9 + 1.0
        stamps = sorted(s for s in d['sim/ground_truth'] if s <= until_ns)
        rows = []
        last = {'ref': (0.0, 0.0, 0.0), 'moment': (math.nan, math.nan),
                'cmd': (0.0, 0.0), 'joints': (0.0, 0.0)}

        def get(topic: str, key: str, s: int):
            # A sample the tap missed (a reliable queue overflowed) holds the previous one.
            last[key] = d[topic].get(s, last[key])
            return last[key]
        for s in stamps:
            pos, rpy = d['sim/ground_truth'][s]
            thrust, moment = get('control/moment', 'moment', s)
            ref = hold(s * 1e-9) if callable(hold) else hold
            rows.append([s * 1e-9, *pos, *ref, *rpy,
                         *get('control/attitude_reference', 'ref', s),
                         *get('arm/command', 'cmd', s), *get('sim/arm_joint_states', 'joints', s),
                         d['control/feedforward'].get(s, 0.0), d['control/l1'].get(s, 0.0),
                         moment, thrust])
        a = np.array(rows, dtype=float).reshape(-1, 21)
        for col in a.T:              # samples before a topic's first message: its first value
            ok = np.flatnonzero(np.isfinite(col))
            if ok.size:
                col[:ok[0]] = col[ok[0]]
        return Trajectory(name, a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10], a[:, 10:13],
                          a[:, 13:15], a[:, 15:17], a[:, 17], a[:, 18], a[:, 19], a[:, 20],
                          tuple(window), motors_on=a[:, 20] > 0.0)   # thrust 0: motors off


def _truth(msg):
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return (p.x, p.y, p.z), quat_to_euler_zyx((q.x, q.y, q.z, q.w))


_EXTRACT = {
    'sim/ground_truth': _truth,
    'control/attitude_reference': lambda m: (m.vector.x, m.vector.y, m.vector.z),
    'control/moment': lambda m: (m.wrench.force.z, m.wrench.torque.y),
    'control/feedforward': lambda m: m.wrench.torque.y,
    'control/l1': lambda m: m.wrench.torque.y,
    'arm/command': lambda m: tuple(m.position[:2]),
    'sim/arm_joint_states': lambda m: tuple(m.position[:2]),
}


def fly(cfg: Configuration, *, context, out_dir: Path, duration_s: float = 6.0,
        seed: int = 0, payload_kg: float = FLIGHT_TEST_PAYLOAD_KG, namespace: str = '/cf1',
        composed: bool = False, bag: bool = False, lockstep_timeout_s: float = 1.0,
        progress: Callable[[str], None] | None = None, start_timeout_s: float = 60.0,
        mission: str = 'flight_test', stop_s: float | None = None,
        control_rate_hz: float | None = None, stop_on_crash: bool = True) -> RunResult:
    """Fly ``mission`` (a sim_node mission) with ``cfg`` (see the module doc); return its result.

    ``stop_on_crash`` False flies on near the floor (take-off, landing).
    ``control_rate_hz`` sets sim_node's rate of the vehicle topics and lockstep ticks (default
    its own, 500 Hz): 100 Hz is what a Crazyflie's log blocks deliver to the ground.

    ``context`` is an initialised rclpy Context on the domain the children inherit (from
    ``ROS_DOMAIN_ID`` in the environment). Logs go to ``out_dir/logs``, the bag (``bag``) to
    ``out_dir/bag``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if bag and (out_dir / 'bag').exists():
        shutil.rmtree(out_dir / 'bag')     # this run's own output from an earlier run
    stop_s = duration_s if stop_s is None else stop_s
    node = Node('flight_recorder', namespace=namespace, context=context,
                parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = LeanExecutor(context=context)
    ex.add_node(node)
    node.get_logger().set_level(LoggingSeverity.WARN)    # the recorder's per-topic INFO lines
    tap = TrajectoryTap(node)
    recorder = _start_recorder(node, out_dir / 'bag') if bag else None
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    group = ProcessGroup(out_dir / 'logs')
    try:
        params = node_params(cfg, lockstep_timeout_s=lockstep_timeout_s)
        expect = ['control/feedforward'] + (['control/l1'] if cfg.l1 else [])
        sp = sim_params(duration_s=duration_s, seed=seed, payload_kg=payload_kg,
                        expect=expect, lockstep_timeout_s=lockstep_timeout_s, mission=mission,
                        start_hold_s=START_HOLD_S)
        if control_rate_hz is not None:
            sp['control_rate_hz'] = float(control_rate_hz)
        sc = mission_scenario(mission, duration_s=duration_s, payload_kg=payload_kg)
        topics = sim_topics(sc.controller if sc is not None else 'pi')
        start_graph(group, params, sp, namespace=namespace, composed=composed, node=node,
                    spin=spin, timeout_s=start_timeout_s, topics=topics,
                    later=() if recorder is None else recorded_sim_topics(recorder, node,
                                                                          topics))
        t0 = time.perf_counter()
        shown = 0.0
        polled = 0.0
        moving = _Moving()
        while tap.last_truth_s < stop_s - 1e-6 and not (stop_on_crash and tap.crashed):
            group.check_alive()
            spin(0.05)
            moving.see(tap.last_truth_s)
            if recorder is not None and time.perf_counter() - polled > 0.1:
                recorder.poll()    # its own timer runs on sim time, frozen while held
                polled = time.perf_counter()
            if progress and time.perf_counter() - t0 - shown >= 1.0:
                shown = time.perf_counter() - t0
                progress(f'{cfg.name}: sim {tap.last_truth_s:5.2f} / {stop_s:.2f} s')
            if time.perf_counter() - t0 > 60.0 * stop_s + 60.0:
                raise RuntimeError(f'{cfg.name}: run did not finish; logs in {group.log_dir}')
        wall = time.perf_counter() - t0
        moved = moving.result(tap.last_truth_s)
        tap.drain(spin, expect)
    finally:
        group.stop()
        counts = _stop_recorder(recorder, ex)
        ex.shutdown()
        node.destroy_node()
    traj = _trajectory(tap, cfg, mission, duration_s, payload_kg, stop_s)
    return RunResult(cfg, traj, wall, tap.last_truth_s, group.log_dir,
                     out_dir / 'bag' if bag else None, counts,
                     crashed=stop_on_crash and tap.crashed,
                     moving=moved, answers=tap.answers())


def fly_in_process(cfg: Configuration, *, context, duration_s: float = 6.0,
                   stop_s: float | None = None, seed: int = 0,
                   payload_kg: float = FLIGHT_TEST_PAYLOAD_KG,
                   lockstep_timeout_s: float = 1.0, mission: str = 'flight_test',
                   executor: str = 'single', intra_process: bool | None = None,
                   control_rate_hz: float | None = None,
                   stop_on_crash: bool = True) -> RunResult:
    """The same run with every node built in this process on one executor (``context``
    private, e.g. a test's): what ``composed`` does, without a child process. Names are in
    the context's namespace (``rclpy.init(args=[..., '-r', '__ns:=/cf1'])`` sets one);
    ``stop_s`` ends the run early (sim s). ``executor``: ``'single'`` (rclpy's
    SingleThreadedExecutor), ``'lean'`` (:class:`~aerial_manipulator.runtime.executor.
    LeanExecutor`, what the executables spin) or ``'events'`` (rclpy's experimental C++
    EventsExecutor, every callback on this one thread so its known hang cannot occur; a probe
    publishing from a loop saw 49 of 200 reliable messages reach their callback with it, so it
    is opt-in). ``intra_process``: messages between the graph's nodes skip DDS, as in
    ``composed`` (:mod:`aerial_manipulator.runtime.intra`; the tap still subscribes over DDS);
    default on with the lean executor only, as ``composed`` does (rclpy's executors take one
    message per subscription per wake-up, and the tap fell behind the in-process graph).
    ``control_rate_hz`` and ``stop_on_crash`` as :func:`fly`."""
    from aerial_manipulator.runtime import registry
    stop_s = duration_s if stop_s is None else stop_s
    params = node_params(cfg, lockstep_timeout_s=lockstep_timeout_s)
    expect = ['control/feedforward'] + (['control/l1'] if cfg.l1 else [])
    params['sim_node'] = sim_params(duration_s=duration_s, seed=seed, payload_kg=payload_kg,
                                    expect=expect, lockstep_timeout_s=lockstep_timeout_s,
                                    mission=mission)
    if control_rate_hz is not None:
        params['sim_node']['control_rate_hz'] = float(control_rate_hz)
    ex = _executor(executor, context)
    if intra_process is None:
        intra_process = executor == 'lean'
    bus = IntraProcessBus() if intra_process else None
    tap_node = Node('flight_recorder', context=context)
    tap = TrajectoryTap(tap_node)
    nodes = [tap_node]
    try:
        for name, p in params.items():
            over = [Parameter(k, value=v) for k, v in p.items()]
            nodes.append(registry.load(name)(context=context, parameter_overrides=over,
                                             intra_process=bus))
        for n in nodes:
            ex.add_node(n)
        t0 = time.perf_counter()
        while tap.last_truth_s < stop_s - 1e-6 and not (stop_on_crash and tap.crashed):
            ex.spin_once(timeout_sec=0.1)
        wall = time.perf_counter() - t0
        # the answers to the last truth sample may still be queued (the graph flies on)
        tap.drain(lambda dt: ex.spin_once(timeout_sec=dt), expect, min_s=0.0)
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    traj = _trajectory(tap, cfg, mission, duration_s, payload_kg, stop_s)
    return RunResult(cfg, traj, wall, tap.last_truth_s, Path('.'),
                     crashed=stop_on_crash and tap.crashed, answers=tap.answers())


def _executor(kind: str, context):
    if kind in ('single', 'lean'):
        return make_executor(kind, context=context)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(f"executor must be 'single', 'lean' or 'events', got {kind!r}")


def _trajectory(tap: TrajectoryTap, cfg: Configuration, mission: str, duration_s: float,
                payload_kg: float, stop_s: float) -> Trajectory:
    sc = mission_scenario(mission, duration_s=duration_s, payload_kg=payload_kg)
    return tap.trajectory(cfg.name, sc.setpoint_at, sc.metric_window_s, until_s=stop_s)


def start_graph(group: ProcessGroup, params: dict, sp: dict, *, namespace: str,
                composed: bool, node: Node, spin, timeout_s: float,
                later: Iterable[str] = (), topics: Iterable[str] = None) -> None:
    """Start the ground nodes (``params``) and sim_node (``sp``) in ``group``: in one
    ``composed`` process, or each in its own with sim_node last, once the others are up;
    ``node`` (this process', spun by ``spin``) watches the graph come up, and sim_node holds
    its first tick for the subscribers ``node`` sees and one more on each topic of ``later``
    (a recorder that subscribes once sim_node publishes: :func:`hold_matched`); ``topics`` are
    the ones sim_node publishes (default :data:`SIM_TOPICS`; :func:`sim_topics`)."""
    pubs = {'angular_acceleration': 1, 'control/feedforward': 1, 'odom': 1}
    if 'l1_node' in params:
        pubs['control/l1'] = 1
    if composed:      # the graph's own subscriptions are in the process: this one's tap
        sp = {**sp, 'start_hold_matched': hold_matched(node, spin, later=later, topics=topics)}
        sections = {**params, 'sim_node': sp}
        path = node_sections_file(group.log_dir / 'composed.yaml', sections)
        group.start('composed', name='composed', args=['--nodes', ','.join(sections)],
                    namespace=namespace, params_file=path)
        pubs['imu'] = 1
    else:
        for exe, p in params.items():
            group.start(exe, namespace=namespace, params=p)
    # Across processes the nodes must have subscribed before sim_node starts; composed, they
    # are served in-process (no DDS reader to count) and built before its first tick.
    subs = {} if composed else {'imu': 2 + ('l1_node' in params)}
    wait_until(lambda: graph_ready(node, publishers=pubs, subscribers=subs), spin=spin,
               timeout_s=timeout_s, what=f'the graph ({sorted(pubs)})', group=group)
    if not composed:
        sp = {**sp, 'start_hold_matched': hold_matched(node, spin, later=later, topics=topics)}
        group.start('sim_node', namespace=namespace, params=sp)


#: What sim_node, flying a mission, publishes to the graph and the recorders (its namespace;
#: ``test_graph_lockstep.py`` checks each against the node).
SIM_TOPICS = ('imu', 'control/moment', 'control/feedforward_applied',
              'control/attitude_reference', 'control/rate_integral', 'control/attitude_integral',
              'arm/command', 'cmd/pose', 'mocap/pose', 'sim/ground_truth', 'sim/arm_joint_states')
#: The baseline integrators x_I1, x_I2: published only under the PI cascade, which owns them.
INTEGRATOR_TOPICS = ('control/rate_integral', 'control/attitude_integral')
#: Those it publishes best-effort (the rest reliable; the test checks this too).
BEST_EFFORT_SIM_TOPICS = ('imu', 'mocap/pose')


def sim_topics(controller: str) -> tuple[str, ...]:
    """:data:`SIM_TOPICS` as sim_node publishes them under the firmware's ``controller``
    (``'pi'`` | ``'geometric'``): the integrator topics only under the PI cascade."""
    if controller == 'pi':
        return SIM_TOPICS
    return tuple(t for t in SIM_TOPICS if t not in INTEGRATOR_TOPICS)


def hold_matched(node: Node, spin, *, settle_s: float = 0.3, timeout_s: float = 5.0,
                 later: Iterable[str] = (), topics: Iterable[str] = None) -> str:
    """sim_node's ``start_hold_matched`` for the graph ``node`` sees before sim_node starts:
    each of :data:`SIM_TOPICS` with the subscribers it has (this process' tap included), once
    the counts stayed the same for ``settle_s``, plus one for each topic in ``later`` (the
    bag recorder's: it subscribes a topic once it has seen it published, so after sim_node
    starts). In lockstep a subscriber matched after the first tick misses the ticks before
    it, and the run is not the one the in-process graph flies: sim_node then holds its first
    tick until every one has matched. A wall-clock hold alone does not guarantee that; and
    without the recorder's share, the recorder's subscription could make up a count while a
    graph node's was still unmatched, so that node would miss the held first tick.
    ``topics``: those sim_node publishes (default :data:`SIM_TOPICS`)."""
    ns = node.get_namespace().rstrip('/')
    topics = SIM_TOPICS if topics is None else tuple(topics)
    counts, since = None, time.perf_counter()
    start = since
    while True:
        now = {t: _compatible_subscribers(node, f'{ns}/{t}') for t in topics}
        if now != counts:
            counts, since = now, time.perf_counter()
        elif time.perf_counter() - since >= settle_s or time.perf_counter() - start > timeout_s:
            break
        spin(0.02)
    later = set(later)
    counts = {t: n + (t in later) for t, n in counts.items()}
    return ','.join(f'{t}={n}' for t, n in counts.items() if n > 0)


def _compatible_subscribers(node: Node, topic: str) -> int:
    """Subscriptions of ``topic`` that sim_node's publisher can match: its streams are
    volatile, and :data:`BEST_EFFORT_SIM_TOPICS` best-effort (a reader asking for more never
    matches, and a hold waiting for it would never release)."""
    best_effort = any(topic.endswith('/' + t) for t in BEST_EFFORT_SIM_TOPICS)
    n = 0
    for info in node.get_subscriptions_info_by_topic(topic):
        q = info.qos_profile
        if q.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            continue
        if best_effort and q.reliability == ReliabilityPolicy.RELIABLE:
            continue
        n += 1
    return n


def recorded_sim_topics(recorder, node: Node, topics: Iterable[str] = SIM_TOPICS) -> list[str]:
    """The ``topics`` of sim_node (default :data:`SIM_TOPICS`) ``recorder`` will subscribe
    once sim_node publishes them."""
    ns, wanted = node.get_namespace().rstrip('/'), recorder.wanted   # None: every topic
    return [t for t in topics if wanted is None or f'{ns}/{t}' in wanted]


def _start_recorder(node: Node, bag_dir: Path):
    try:
        from aerial_manipulator.bag.record import Recorder
        from aerial_manipulator.bag.storage import BagWriter
    except ImportError:
        return None
    writer = BagWriter(bag_dir)
    writer.open()
    ns = node.get_namespace().rstrip('/')
    topics = [f'{ns}/{t}' for t in ('imu', 'mocap/pose', 'odom', 'control/moment',
                                    'control/feedforward', 'control/l1',
                                    'control/attitude_reference', 'control/rate_integral',
                                    'control/attitude_integral', 'angular_acceleration',
                                    'arm/command', 'arm/joint_states', 'sim/ground_truth',
                                    'sim/arm_joint_states', 'l1/disturbance', 'cmd/pose')]
    return Recorder(node, writer, topics=topics + ['/clock'])


def _stop_recorder(recorder, ex) -> dict:
    if recorder is None:
        return {}
    recorder.drain(ex)
    counts = dict(recorder.counts)
    recorder.close()
    return counts

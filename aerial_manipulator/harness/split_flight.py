"""The closed loop split across two hosts: the vehicle on one, the ground station on the other.

Deployment as a lab runs it: ``sim_node`` (standing in for the vehicle + ``bridge_node`` next
to the radio) on host ``a``; the ground station — ``mocap_node``, ``accel_estimator_node``,
``feedforward_node`` and, with L1, ``l1_node`` — on host ``b``; DDS between them over the
veth of :class:`aerial_manipulator.harness.netns.TestHosts`, directly or through the link relay.

:func:`fly_split` (called from the root namespace) writes the flight description, starts the
*ground worker* inside ``b`` (``python -m aerial_manipulator.harness.split_flight ground DIR``),
waits for its "ready" line (its nodes are on the graph), starts ``sim_node`` inside ``a`` and
waits for the worker's result. The worker runs the ground nodes as child processes (they share
its namespace), records the run with :class:`~aerial_manipulator.harness.graph_run.TrajectoryTap`
plus ``l1/disturbance`` (σ̂) and sim_node's ``/diagnostics``, and writes ``result.json``
(metrics, latency, lockstep counters) and ``trajectory.npz``.

Time: ``real_time_factor`` 0 is lockstep (sim_node waits for the answers to each tick:
link delay costs wall time only, the run is deterministic); ``r`` > 0 paces the simulation at
r × real time, and whatever the link and the graph take, ×r, is latency in the loop in sim time.
"""
from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.runtime.executor import LeanExecutor
from aerial_manipulator.sim.mission import FLIGHT_TEST_PAYLOAD_KG, mission_scenario
from aerial_manipulator.harness.graph_run import START_HOLD_S
from aerial_manipulator.harness.procs import (NodeProcess, ProcessGroup, find_executable,
                                            node_sections_file, ros_args)


@dataclass(frozen=True)
class SplitFlight:
    """One split run: ground configuration, mission and the time base (see the module doc)."""

    feedforward: str = 'full'
    l1: bool = True
    mission: str = 'payload_swing'
    duration_s: float = 4.0
    payload_kg: float = FLIGHT_TEST_PAYLOAD_KG
    seed: int = 0
    real_time_factor: float = 0.0
    latency_compensation_s: float = 0.0
    lockstep_timeout_s: float = 1.0
    namespace: str = '/cf1'
    stop_s: float | None = None     # end the run at this sim time (default duration_s)

    @property
    def end_s(self) -> float:
        return self.duration_s if self.stop_s is None else float(self.stop_s)

    @property
    def lockstep(self) -> bool:
        return self.real_time_factor == 0.0

    @property
    def name(self) -> str:
        base = {('off', False): 'baseline', ('full', False): 'feedforward',
                ('full', True): 'feedforward + L1'}.get((self.feedforward, self.l1),
                                                        f'ff {self.feedforward}, L1 {self.l1}')
        if self.latency_compensation_s > 0.0:
            base += f', compensated {self.latency_compensation_s * 1e3:.1f} ms'
        return base


class SplitFlightError(RuntimeError):
    """The split run failed; the message names the part and where its log is."""


def params_file(path: Path, params: dict) -> Path:
    """A ROS 2 parameter file applying ``params`` to every node (``/**``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}))
    return path


def start_argv(group: ProcessGroup, name: str, argv: list[str]) -> NodeProcess:
    """Start ``argv`` as a member of ``group`` (stopped with it), output to ``<name>.log``."""
    log_path = group.log_dir / f'{name}.log'
    with open(log_path, 'wb') as log:
        popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=group.env,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
    proc = NodeProcess(name, argv, log_path, popen)
    group.procs.append(proc)
    return proc


def sim_node_params(f: SplitFlight) -> dict:
    """sim_node's parameters for ``f`` (lockstep waits for ff and, with L1, l1 at tick 0)."""
    expect = ['control/feedforward'] + (['control/l1'] if f.l1 else [])
    return {'use_sim_time': False, 'real_time_factor': float(f.real_time_factor),
            'mission': f.mission, 'start_airborne': True,
            'mission_duration_s': float(f.duration_s), 'seed': int(f.seed),
            'payload_mass': float(f.payload_kg),
            'lockstep_expect': ','.join(expect) if f.lockstep else '',
            'lockstep_timeout_s': float(f.lockstep_timeout_s),
            # the recorder on host b discovers sim_node across the link on its own: hold the
            # first tick (re-published) until it has joined. Only its ground-truth
            # subscription is named: this host cannot count the other host's subscribers.
            'start_hold_s': START_HOLD_S if f.lockstep else 0.0,
            'start_hold_matched': 'sim/ground_truth=1' if f.lockstep else ''}


def ground_node_params(f: SplitFlight) -> dict[str, dict]:
    """Per ground node parameters: lockstep stretches the matchers' waits (determinism)."""
    t = min(f.lockstep_timeout_s, 1.0) if f.lockstep else 0.02
    out = {'mocap_node': {'use_sim_time': True},
           'accel_estimator_node': {'use_sim_time': True, 'match_timeout_s': t},
           'feedforward_node': {'use_sim_time': True, 'mode': f.feedforward,
                                'accel_timeout_s': t, 'match_command': f.lockstep}}
    if f.latency_compensation_s > 0.0:
        out['feedforward_node']['latency_compensation_s'] = float(f.latency_compensation_s)
    if f.l1:
        out['l1_node'] = {'use_sim_time': True, 'match_timeout_s': t}
    return out


def fly_split(hosts, f: SplitFlight, *, env_a: dict, env_b: dict, out_dir: Path,
              ready_timeout_s: float = 90.0) -> dict:
    """Fly ``f`` with sim_node on ``hosts.a`` and the ground on ``hosts.b``; the result dict."""
    out_dir = Path(out_dir)
    (out_dir / 'logs').mkdir(parents=True, exist_ok=True)
    (out_dir / 'flight.json').write_text(json.dumps(asdict(f)))
    worker = hosts.popen('b', [sys.executable, '-m', 'aerial_manipulator.harness.split_flight',
                               'ground', str(out_dir)], env=env_b, stdout=subprocess.PIPE,
                         stderr=open(out_dir / 'logs' / 'ground_worker.log', 'wb'), text=True)
    line = _read_line(worker, ready_timeout_s)
    if line != 'ready':
        worker.kill()
        raise SplitFlightError(f'ground worker not ready ({line!r}); logs in {out_dir / "logs"}')
    group = ProcessGroup(out_dir / 'logs', env=env_a)
    try:
        pf = params_file(out_dir / 'sim_node.yaml', sim_node_params(f))
        start_argv(group, 'sim_node', hosts.a.command(
            [find_executable('sim_node'), *ros_args(namespace=f.namespace, params_file=pf)]))
        limit = 120.0 + f.end_s * (60.0 if f.lockstep else 3.0 / f.real_time_factor)
        try:
            worker.wait(timeout=limit)
        except subprocess.TimeoutExpired:
            worker.kill()
            raise SplitFlightError(f'{f.name}: no result in {limit:.0f} s; logs in '
                                   f'{out_dir / "logs"}') from None
    finally:
        group.stop()
    result = out_dir / 'result.json'
    if worker.returncode != 0 or not result.exists():
        raise SplitFlightError(f'{f.name}: ground worker exit {worker.returncode}; logs in '
                               f'{out_dir / "logs"}')
    return json.loads(result.read_text())


def _read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    import select
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().strip() if ready else ''


# ---------------------------------------------------------------------- the ground worker
def _start_ground(group: ProcessGroup, f: SplitFlight, out_dir: Path) -> None:
    """The ground nodes in one ``composed`` process (fewer processes on a small machine);
    a compensated feedforward (not in the registry) as its own process beside it."""
    params = ground_node_params(f)
    separate = {}
    if f.latency_compensation_s > 0.0:
        separate['feedforward_node'] = params.pop('feedforward_node')
    path = node_sections_file(out_dir / 'ground.yaml', params)
    start_argv(group, 'ground_composed', [find_executable('composed'), '--nodes',
                                          ','.join(params),
                                          *ros_args(namespace=f.namespace, params_file=path)])
    for name, p in separate.items():
        pf = params_file(out_dir / f'{name}.yaml', p)
        start_argv(group, name, [sys.executable, '-m',
                                 'aerial_manipulator.harness.link_feedforward',
                                 *ros_args(namespace=f.namespace, params_file=pf)])


def ground_worker(out_dir: Path) -> int:
    """Inside host b: run the ground nodes and the recorder for the flight in ``out_dir``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from aerial_manipulator.runtime.convert import stamp_to_ns
    from aerial_manipulator.harness.graph_run import RECORD_QOS, TrajectoryTap
    from aerial_manipulator.harness.procs import graph_ready, wait_until

    f = SplitFlight(**json.loads((out_dir / 'flight.json').read_text()))
    apply_dds_defaults()
    rclpy.init()
    node = Node('flight_recorder', namespace=f.namespace,
                parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = LeanExecutor()
    ex.add_node(node)
    tap = TrajectoryTap(node)
    sigma: dict[int, float] = {}
    diag: dict[str, str] = {}
    node.create_subscription(WrenchStamped, 'l1/disturbance', lambda m: sigma.__setitem__(
        stamp_to_ns(m.header.stamp), m.wrench.torque.y), RECORD_QOS)

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.name.endswith(f'{f.namespace}/sim_node') or st.name.endswith('sim_node'):
                diag.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, RECORD_QOS)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    group = ProcessGroup(out_dir / 'logs')
    try:
        _start_ground(group, f, out_dir)
        pubs = {'angular_acceleration': 1, 'control/feedforward': 1, 'odom': 1}
        if f.l1:
            pubs['control/l1'] = 1
        wait_until(lambda: graph_ready(node, publishers=pubs,
                                       subscribers={'imu': 2 + f.l1}),
                   spin=spin, timeout_s=60.0, what='the ground graph', group=group)
        print('ready', flush=True)
        t0 = time.perf_counter()
        while tap.last_truth_s < f.end_s - 1e-6 and not tap.crashed:
            group.check_alive()
            spin(0.05)
        wall = time.perf_counter() - t0
        tap.drain(spin, ['control/feedforward'] + (['control/l1'] if f.l1 else []), min_s=1.0)
    finally:
        group.stop()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    _write_result(out_dir, f, tap, sigma, diag, wall)
    return 0


def _write_result(out_dir: Path, f: SplitFlight, tap, sigma: dict, diag: dict,
                  wall_s: float) -> None:
    from aerial_manipulator.sim.scenarios import metrics
    sc = mission_scenario(f.mission, duration_s=f.duration_s, payload_kg=f.payload_kg)
    traj = tap.trajectory(f.name, sc.hold, sc.metric_window_s, until_s=f.end_s)
    sig = np.array([sigma.get(int(round(t * 1e9)), math.nan) for t in traj.t])
    # which of the rows' answers the recorder received (the others read 0 in u_ff / u_l1): a
    # reliable writer keeps 10 samples, so a recorder stalled longer than that on a loaded
    # host loses some for good, though the vehicle got them
    got = {t: np.array([int(round(s * 1e9)) in tap.data[t] for s in traj.t], dtype=bool)
           for t in ('control/feedforward', 'control/l1')}
    np.savez(out_dir / 'trajectory.npz', t=traj.t, rpy=traj.rpy, rpy_ref=traj.rpy_ref,
             u_ff=traj.u_ff, u_l1=traj.u_l1, sigma_hat=sig, position=traj.position,
             u_ff_received=got['control/feedforward'], u_l1_received=got['control/l1'])
    lo, hi = traj.window
    m = (traj.t >= lo) & (traj.t <= hi) & np.isfinite(sig)
    in_window = bool(np.any((traj.t >= lo) & (traj.t <= hi)))
    res = {'name': f.name, 'flight': asdict(f), 'wall_s': wall_s,
           'metrics': metrics(traj) if in_window else None,
           'sim_s': tap.last_truth_s, 'crashed': tap.crashed, 'samples': int(traj.t.size),
           'sigma_hat_rms_nm': float(np.sqrt(np.mean(sig[m] ** 2))) if m.any() else None,
           'sigma_hat_peak_nm': float(np.max(np.abs(sig[m]))) if m.any() else None,
           'sim_diagnostics': diag}
    (out_dir / 'result.json').write_text(json.dumps(res, indent=1))


def _exit_cleanly(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) == 2 and args[0] == 'ground':
        # SIGTERM, and SIGINT even where a background parent ignored it: stop the ground
        # nodes on the way out (the finally blocks), not leave them running
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, _exit_cleanly)
        return ground_worker(Path(args[1]))
    print('usage: python -m aerial_manipulator.harness.split_flight ground DIR', file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())

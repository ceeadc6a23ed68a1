"""Fly a fleet: N simulated vehicles ``/cf1`` … ``/cfN``, one node set each, one ``/clock``.

Each vehicle is the graph of one namespace, from the same config: its ground nodes
(``mocap_node``, ``accel_estimator_node``, ``feedforward_node``, optionally ``l1_node``) in one
``composed`` process started with ``-r __ns:=/cfi``, and its simulated vehicle. Names are
relative, so nothing of one vehicle reaches another; only ``/clock`` and ``/diagnostics`` are
shared, as DESIGN.md has them.

The vehicles share one simulation clock in lockstep. ``sim_node`` alone publishes ``/clock``
per instance and steps when *its own* answers are in, so two of them would publish two clocks
at two paces. Here the vehicles' simulators run in one process (:func:`fleet_sim_main`), each a
:class:`FleetSimNode` — ``sim_node`` in its vehicle's namespace with two changes: only the
first publishes ``/clock``, and closing a tick goes through a :class:`FleetBarrier`, which
steps every vehicle to t_{k+1} once all of them have their answers to t_k. So every vehicle
publishes tick k with the same stamp, the one clock says t_k, and the run stays deterministic.

Only the first vehicle's sim_node has ``publish_clock`` true. ``GraphNode`` takes no
``namespace`` keyword, hence the :class:`_InNamespace` mixin.

:func:`fly_fleet` is what the main job calls for ``--vehicles N`` (see its docstring).
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.runtime.executor import LeanExecutor
from aerial_manipulator.nodes.sim_node import SimNode
from aerial_manipulator.harness.procs import ProcessGroup, graph_ready, wait_until
from aerial_manipulator.harness.split_flight import start_argv


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a fleet: namespace, mission, physical payload kg, ground configuration."""

    namespace: str
    mission: str = 'payload_swing'
    payload_kg: float = 0.0
    feedforward: str = 'full'
    l1: bool = False
    seed: int = 0

    @property
    def answer_topics(self) -> list[str]:
        return ['control/feedforward'] + (['control/l1'] if self.l1 else [])


def fleet_of(n: int, **kw) -> list[Vehicle]:
    """``n`` identical vehicles ``/cf1`` … ``/cfn`` (``kw`` as :class:`Vehicle`), seeds 0..n−1."""
    if not 1 <= n <= 16:
        raise ValueError(f'a fleet has 1 to 16 vehicles, got {n!r}')
    return [Vehicle(f'/cf{i + 1}', seed=i, **kw) for i in range(n)]


class FleetBarrier:
    """Steps every member to the next tick once all have closed the current one."""

    def __init__(self) -> None:
        self.members: list[FleetSimNode] = []
        self._ready: set[int] = set()
        self.ticks = 0

    def add(self, member: 'FleetSimNode') -> None:
        self.members.append(member)

    def ready(self, member: 'FleetSimNode') -> None:
        """``member`` has its answers to the open tick (idempotent within a tick)."""
        self._ready.add(id(member))
        if len(self._ready) < len(self.members):
            return
        self._ready.clear()
        self.ticks += 1
        for m in self.members:
            m.step_tick()


class _InNamespace(Node):
    """Puts the node in ``self._fleet_namespace`` (GraphNode does not pass one through)."""

    def __init__(self, node_name: str, **kw) -> None:
        super().__init__(node_name, namespace=self._fleet_namespace, **kw)


class FleetSimNode(SimNode, _InNamespace):
    """``sim_node`` of one fleet vehicle (see the module doc); lockstep only."""

    def __init__(self, *, namespace: str, barrier: FleetBarrier, **kw) -> None:
        self._fleet_namespace = namespace
        self._barrier = barrier
        super().__init__(**kw)
        if not self.lockstep or not self._expect:
            raise ValueError(f'{namespace}: a fleet vehicle needs real_time_factor 0 and '
                             'lockstep_expect (the barrier steps ticks, not the wall clock)')
        barrier.add(self)

    def _advance(self) -> None:
        if self._started:
            self._barrier.ready(self)

    def step_tick(self) -> None:
        """Called by the barrier: close the open tick as sim_node does."""
        SimNode._advance(self)


def sim_params(v: Vehicle, *, duration_s: float, lockstep_timeout_s: float,
               hold_matched: str = 'sim/ground_truth=1') -> dict:
    """The fleet vehicle's sim_node parameters (lockstep, from a hover); ``hold_matched``
    its ``start_hold_matched`` (:func:`~aerial_manipulator.harness.graph_run.hold_matched`)."""
    return {'real_time_factor': 0.0, 'mission': v.mission, 'start_airborne': True,
            'mission_duration_s': float(duration_s), 'seed': int(v.seed),
            'payload_mass': float(v.payload_kg), 'lockstep_expect': ','.join(v.answer_topics),
            'lockstep_timeout_s': float(lockstep_timeout_s),
            'start_hold_matched': hold_matched}


def fleet_sim_main(spec_path: Path) -> int:
    """The fleet's simulator process: one :class:`FleetSimNode` per vehicle, one executor."""
    import rclpy
    from rclpy.parameter import Parameter

    from aerial_manipulator.runtime.common import spin_nodes
    spec = json.loads(Path(spec_path).read_text())
    apply_dds_defaults()
    rclpy.init()
    barrier = FleetBarrier()
    nodes = []
    for i, member in enumerate(spec):
        over = [Parameter(k, value=v) for k, v in member['params'].items()]
        over.append(Parameter('publish_clock', value=(i == 0)))   # one /clock for the fleet
        nodes.append(FleetSimNode(namespace=member['namespace'], barrier=barrier,
                                  parameter_overrides=over))
    spin_nodes(nodes)
    return 0


def _ground_params(v: Vehicle, *, lockstep_timeout_s: float) -> dict:
    t = min(lockstep_timeout_s, 1.0)
    sections = {'mocap_node': {'use_sim_time': True},
                'accel_estimator_node': {'use_sim_time': True, 'match_timeout_s': t},
                'feedforward_node': {'use_sim_time': True, 'mode': v.feedforward,
                                     'accel_timeout_s': t, 'match_command': True}}
    if v.l1:
        sections['l1_node'] = {'use_sim_time': True, 'match_timeout_s': t}
    return sections


def start_ground(group: ProcessGroup, v: Vehicle, out_dir: Path, *,
                 lockstep_timeout_s: float) -> None:
    """The vehicle's ground nodes in one ``composed`` process in its namespace."""
    from aerial_manipulator.harness.procs import find_executable, node_sections_file, ros_args
    sections = _ground_params(v, lockstep_timeout_s=lockstep_timeout_s)
    path = node_sections_file(out_dir / f'ground{v.namespace.replace("/", "_")}.yaml', sections)
    start_argv(group, f'ground{v.namespace.replace("/", "_")}',
               [find_executable('composed'), '--nodes', ','.join(sections),
                *ros_args(namespace=v.namespace, params_file=path)])


@dataclass
class FleetResult:
    """Per vehicle (namespace): its Trajectory; wall s; the nodes publishing /clock at the end
    of the run (fully qualified names)."""

    trajectories: dict
    wall_s: float
    clock_publishers: list
    log_dir: Path
    crashed: dict


def fly_fleet(vehicles: list[Vehicle], *, context, out_dir: Path, duration_s: float = 4.0,
              stop_s: float | None = None, lockstep_timeout_s: float = 1.0,
              start_timeout_s: float = 90.0) -> FleetResult:
    """Fly ``vehicles`` together in lockstep; record each (the main job's ``--vehicles N``).

    ``context``: an initialised rclpy Context on the domain the children inherit
    (``ROS_DOMAIN_ID``). Logs in ``out_dir/logs``. Each vehicle's trajectory is joined from
    its own namespace's topics by :class:`~aerial_manipulator.harness.graph_run.TrajectoryTap`.
    ``stop_s`` (sim s, default ``duration_s``) ends the run early; the missions keep their
    ``duration_s`` timing.
    """
    stop_s = duration_s if stop_s is None else float(stop_s)
    from rclpy.parameter import Parameter

    from aerial_manipulator.sim.mission import mission_scenario
    from aerial_manipulator.harness.graph_run import TrajectoryTap, hold_matched
    out_dir = Path(out_dir)
    ex = LeanExecutor(context=context)
    taps, nodes = {}, []
    for v in vehicles:
        n = Node('flight_recorder', namespace=v.namespace, context=context,
                 parameter_overrides=[Parameter('use_sim_time', value=True)])
        nodes.append(n)
        ex.add_node(n)
        taps[v.namespace] = TrajectoryTap(n)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    group = ProcessGroup(out_dir / 'logs')
    clock_pubs: list[str] = []
    try:
        for v in vehicles:
            start_ground(group, v, out_dir, lockstep_timeout_s=lockstep_timeout_s)
        for v, n in zip(vehicles, nodes):
            pubs = {'control/feedforward': 1, 'angular_acceleration': 1, 'odom': 1}
            wait_until(lambda: graph_ready(n, publishers=pubs), spin=spin,
                       timeout_s=start_timeout_s, what=f'{v.namespace} ground', group=group)
        spec = [{'namespace': v.namespace,
                 'params': sim_params(v, duration_s=duration_s,
                                      lockstep_timeout_s=lockstep_timeout_s,
                                      hold_matched=hold_matched(n, spin))}
                for v, n in zip(vehicles, nodes)]
        (out_dir / 'fleet.json').write_text(json.dumps(spec))
        start_argv(group, 'fleet_sim', [sys.executable, '-m', 'aerial_manipulator.tools.fleet',
                                        'sim', str(out_dir / 'fleet.json')])
        t0 = time.perf_counter()
        while min(t.last_truth_s for t in taps.values()) < stop_s - 1e-6 and \
                not any(t.crashed for t in taps.values()):
            group.check_alive()
            spin(0.05)
            if time.perf_counter() - t0 > 60.0 * stop_s + 60.0:
                raise RuntimeError(f'fleet run did not finish; logs in {group.log_dir}')
        wall = time.perf_counter() - t0
        for i, v in enumerate(vehicles):     # the first waits its 0.5 s, the rest catch up
            taps[v.namespace].drain(spin, ['control/feedforward'], min_s=0.5 if i == 0 else 0.0)
        clock_pubs = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                            for i in nodes[0].get_publishers_info_by_topic('/clock'))
    finally:
        group.stop()
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    trajs = {}
    for v in vehicles:
        sc = mission_scenario(v.mission, duration_s=duration_s, payload_kg=v.payload_kg)
        trajs[v.namespace] = taps[v.namespace].trajectory(v.namespace, sc.hold,
                                                          sc.metric_window_s, until_s=stop_s)
    return FleetResult(trajs, wall, clock_pubs, group.log_dir,
                       {ns: t.crashed for ns, t in taps.items()})


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) == 2 and args[0] == 'sim':
        return fleet_sim_main(Path(args[1]))
    print('usage: python -m aerial_manipulator.tools.fleet sim SPEC.json', file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())

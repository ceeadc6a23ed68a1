"""The flight-test mission flown through cflib: ground graph + bridge_node + virtual Crazyflie.

The counterpart of :func:`aerial_manipulator.harness.graph_run.fly` (which flies the same
mission through ``sim_node`` in lockstep) for the hardware path: the simulator sits behind a
virtual Crazyflie (in this process, real time), and the ground side — ``mocap_node``,
``accel_estimator_node``, ``feedforward_node``, optionally ``l1_node``, and ``bridge_node`` —
runs as separate processes on sim time (``/clock`` from the virtual Crazyflie). A mission
driver here does what a ground-station script would, on a vehicle that starts hovering at
the hold point (as sim_node's mission does; held until the graph is up): hold it, then
publish the arm command profile of :func:`~aerial_manipulator.sim.mission.
flight_test_scenario` and add the payload. The trajectory is sampled from the simulator
(truth and the onboard attitude reference) at 100 Hz of sim time, so the metrics are
:func:`aerial_manipulator.sim.scenarios.metrics` on the same definitions as the sim_node run.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS
from aerial_manipulator.sim.mission import FLIGHT_TEST_PAYLOAD_KG, flight_test_scenario
from aerial_manipulator.nodes.virtual_crazyflie_node import VirtualCrazyflieNode
from aerial_manipulator.sim.scenarios import Trajectory
from aerial_manipulator.harness.bridge_graph import arm, ground_params
from aerial_manipulator.harness.procs import ProcessError, ProcessGroup, graph_ready, wait_until


#: The latest /diagnostics status of each node during the last :func:`fly_bridge` (node →
#: "message {key: value}"), for a failing check's message.
LAST_DIAGNOSTICS: dict[str, str] = {}


def rows_trajectory(rows, name: str, hold, t0: float) -> Trajectory:
    """A :class:`Trajectory` from recorder rows of 17 columns (stamp s, position 3, rpy 3,
    rpy reference 3, arm command 2, arm angles 2, augmentation, moment, thrust), the time
    axis from ``t0``, the reference ``hold`` throughout."""
    a = np.array(rows, dtype=float).reshape(-1, 17)
    n = len(a)
    return Trajectory(name, a[:, 0] - t0, a[:, 1:4], np.tile(hold, (n, 1)), a[:, 4:7],
                      a[:, 7:10], a[:, 10:12], a[:, 12:14], a[:, 14], np.zeros(n),
                      a[:, 15], a[:, 16])


class _Recorder:
    """Truth and firmware state at every ground-truth sample (sim thread → list)."""

    def __init__(self, backend) -> None:
        self.rows: list[list[float]] = []
        self._backend = backend
        self.command = (0.0, 0.0)
        self.active = False
        previous = backend._on_truth

        def on_truth(truth) -> None:
            if previous is not None:
                previous(truth)
            if self.active:
                fw = backend.sim.firmware
                self.rows.append([truth.stamp, *truth.position,
                                  *quat_to_euler_zyx(truth.quaternion), *fw.attitude_ref,
                                  *self.command, *truth.arm_angles, fw.augmentation[1],
                                  fw.moment[1], fw.thrust_n])
        backend._on_truth = on_truth

    def trajectory(self, name: str, hold, t0: float) -> Trajectory:
        return rows_trajectory(self.rows, name, hold, t0)


def fly_bridge(*, context, out_dir: Path, feedforward: str, l1: bool, duration_s: float = 6.0,
               payload_kg: float = FLIGHT_TEST_PAYLOAD_KG, seed: int = 0,
               settle_s: float = 2.0, real_time_factor: float = 0.5,
               l1_params: dict | None = None) -> Trajectory:
    """Fly the flight-test mission through the bridge; the trajectory of the mission window.

    The vehicle runs at ``real_time_factor`` × wall clock: the link, the ground processes and
    the bridge's wall-clock timeouts are real, and at 0.5 a 2-core machine shared with other
    work keeps their scheduling stalls (tens of ms) short against the vehicle's dynamics.
    ``l1_params``: l1_node parameters (e.g. its filter for the off-board graph).
    """
    scenario = flight_test_scenario(duration_s=duration_s, feedforward=feedforward, l1=l1,
                                    payload_kg=payload_kg, seed=seed)
    vcf = VirtualCrazyflieNode(context=context, parameter_overrides=[
        Parameter('port', value=0), Parameter('seed', value=seed),
        Parameter('real_time_factor', value=float(real_time_factor)),
        Parameter('start_airborne', value=True),
        Parameter('start_height_m', value=float(scenario.hold[2]))])
    vcf.vcf.freeze(True)            # hovering, held, until the graph is up around it
    rec = _Recorder(vcf.backend)
    probe = Node('mission', context=context,
                 parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = SingleThreadedExecutor(context=context)
    for n in (vcf, probe):
        ex.add_node(n)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    sim_t = vcf.backend.time_s
    diags = LAST_DIAGNOSTICS
    diags.clear()
    probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.update(
        {st.name: st.message + ' ' + str({kv.key: kv.value for kv in st.values})
         for st in m.status}), COMMAND_QOS)
    group = ProcessGroup(Path(out_dir) / 'logs')
    try:
        for exe, params in ground_params(feedforward, l1, l1_params).items():
            group.start(exe, params=params)
        group.start('bridge_node', params={'uri': vcf.vcf.uri, 'use_sim_time': True,
                                           'toc_cache_dir': str(Path(out_dir) / 'toc')})
        wait_until(lambda: graph_ready(probe, publishers={'odom': 1, 'control/feedforward': 1},
                                       subscribers={'odom': 1, 'imu': 2 + l1}),
                   spin=spin, timeout_s=60.0, what='the ground graph', group=group)
        wait_until(lambda: vcf.vcf.stats.received > 50, spin=spin, timeout_s=30.0,
                   what='the bridge connected', group=group)
        cmd = probe.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
        joints = probe.create_publisher(JointState, 'arm/command', COMMAND_QOS)
        hold = scenario.hold
        wait_until(lambda: cmd.get_subscription_count() > 0 and
                   joints.get_subscription_count() > 1, spin=spin, timeout_s=10.0,
                   what='cmd/pose and arm/command subscribed', group=group)
        last = [-1]

        def command(t_mission: float) -> None:
            stamp = convert.s_to_ns(sim_t())
            if stamp <= last[0]:                    # sim time has not moved: nothing new
                return
            last[0] = stamp
            rec.command = scenario.arm(max(t_mission, 0.0))
            joints.publish(convert.joint_state_msg(stamp, rec.command))
            cmd.publish(convert.pose_msg(stamp, hold, (0.0, 0.0, 0.0, 1.0)))

        arm(probe, spin, group)                     # as a ground station does, before it flies
        vcf.vcf.freeze(False)
        truth = vcf.backend.sim.ground_truth
        wait_until(lambda: (command(0.0), sim_t() > 0.5)[1], spin=spin, timeout_s=30.0,
                   what='the first half second', group=group)
        if vcf.backend.sim.firmware.state != 'flying':
            raise ProcessError(f'the vehicle is {vcf.backend.sim.firmware.state} at '
                               f'{truth().position}; diagnostics {diags}')
        t_settled = sim_t() + settle_s
        wait_until(lambda: (command(0.0), sim_t() > t_settled)[1], spin=spin, timeout_s=30.0,
                   what='settling', group=group)
        vcf.backend.request_payload(payload_kg)
        t0 = sim_t()
        rec.active = True
        end = time.monotonic() + 30.0 * duration_s / real_time_factor
        while sim_t() < t0 + duration_s:
            group.check_alive()
            command(sim_t() - t0)
            spin(0.01)
            if time.monotonic() > end:
                raise RuntimeError(f'mission did not finish; logs in {group.log_dir}')
        rec.active = False
    finally:
        group.stop()
        ex.shutdown()
        probe.destroy_node()
        vcf.destroy_node()
    return rec.trajectory(scenario.name, hold, t0)

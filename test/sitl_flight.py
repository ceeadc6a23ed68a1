"""The flight-test mission through the real firmware (SITL with the vehicle app): ground
graph + bridge_node + ``virtual_crazyflie`` with ``firmware: sitl``.

The counterpart of :func:`crazyflie_flight.fly_bridge` (the same ground processes and mission
driver) for the firmware in the loop. What differs follows from a real firmware: the vehicle
starts landed and calibrates its gyro on the ground, so the driver arms through the bridge's
``arm`` service, commands the hold point and waits for the take-off and ``settle_s`` before
the mission window; everything runs in wall time (the firmware's clock), and the onboard
attitude reference and pitch moment come from what the bridge publishes of the firmware's
logs (``control/attitude_reference``, ``control/moment``), the latest value at each 100 Hz
ground-truth sample of the hub. The feedforward and L1 nodes start once the vehicle hovers
(:data:`AT_HOVER`). After the window the driver lands (the hold point lowered at
:data:`LAND_RATE_M_S` to 0.05 m) and disarms. ``kill_bridge``: at hover, instead of the
mission, ``bridge_node`` is SIGKILLed and the firmware's own supervisor timed
(:func:`_kill_bridge`).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from aerial_manipulator.firmware_app.native import FIRMWARE_DIR
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS
from aerial_manipulator.sim.mission import FLIGHT_TEST_PAYLOAD_KG, flight_test_scenario
from aerial_manipulator.nodes.virtual_crazyflie_node import VirtualCrazyflieNode
from aerial_manipulator.sim.scenarios import Trajectory
from aerial_manipulator.harness.procs import ProcessError, ProcessGroup, graph_ready, wait_until
from aerial_manipulator.harness.bridge_graph import arm, ground_params
from crazyflie_flight import rows_trajectory


#: The facts of the last :func:`fly_bridge_sitl` (also after a failure): the 10 Hz trace of
#: (phase, sim time s, height m, pitch deg), the arming replies, the hub's counters.
LAST_FACTS: dict = {}
#: The landing's descent of the hold point, m/s (a step to the ground would be a take-off's
#: worth of overshoot downwards).
LAND_RATE_M_S = 0.3
#: The nodes started once the vehicle hovers: on the ground the ground reaction is a moment
#: the estimators see and L1 would integrate (the model path starts airborne, so there too
#: the augmentation runs from hover only).
AT_HOVER = ('feedforward_node', 'l1_node')


class _Recorder:
    """Truth at every ground-truth sample with the latest onboard reference and moment."""

    def __init__(self) -> None:
        self.rows: list[list[float]] = []
        self.command = (0.0, 0.0)
        self.ref = (0.0, 0.0, 0.0)
        self.moment_y = 0.0
        self.active = False

    def on_truth(self, truth) -> None:
        if self.active:
            self.rows.append([truth.stamp, *truth.position, *quat_to_euler_zyx(truth.quaternion),
                              *self.ref, *self.command, *truth.arm_angles, 0.0, self.moment_y,
                              0.0])

    def trajectory(self, name: str, hold, t0: float) -> Trajectory:
        return rows_trajectory(self.rows, name, hold, t0)


def _kill_bridge(hub, bridge, group: ProcessGroup, spin, watch_s: float = 4.0) -> dict:
    """SIGKILL ``bridge_node`` mid-hover and time the firmware's own supervisor from the
    hub's side at every ground-truth sample (sim s, the firmware's clock; watched for
    ``watch_s`` of it): the last CRTP packet from the ground
    reaching the firmware, the descent of the app's level-and-descend (vertical velocity
    below -0.1 m/s), the four motor duties all zero."""
    rows = []
    hub.tap_truth(lambda truth: rows.append(
        (truth.stamp, hub.stats.to_firmware, any(hub._u_sq), float(truth.velocity[2]))))
    end = time.monotonic() + 0.5               # the link's traffic before the kill
    while time.monotonic() < end:
        spin(0.01)
    z_at_kill = float(hub.sim.ground_truth().position[2])
    bridge.popen.kill()
    group.procs.remove(bridge)
    end, wall_end = hub.sim.time_s + watch_s, time.monotonic() + 10.0 * watch_s
    while hub.sim.time_s < end and time.monotonic() < wall_end:   # sim s: the firmware's
        spin(0.01)
    a = list(rows)
    last = max(i for i in range(1, len(a)) if a[i][1] > a[i - 1][1])
    t_last = a[last][0]
    descent = next((t for t, _, _, vz in a[last:] if vz < -0.1), None)
    off = next((t for t, _, on, _ in a[last:] if not on), None)
    if descent is None or off is None:
        raise AssertionError(f'no descent / motor stop within {watch_s} s after the last '
                             f'packet at {t_last:.2f} s (sim): rows {a[last::20][:40]}')
    return {'z_at_kill_m': z_at_kill, 't_last_packet_s': t_last, 'descent_after_s': descent - t_last,
            'motors_off_after_s': off - t_last, 'motors_on_before_off': all(
                on for t, _, on, _ in a[last:] if t < off - 0.02)}


def fly_bridge_sitl(*, context, out_dir: Path, feedforward: str, l1: bool,
                    duration_s: float = 6.0, payload_kg: float = FLIGHT_TEST_PAYLOAD_KG,
                    seed: int = 0, settle_s: float = 3.0, kill_bridge: bool = False,
                    real_time_factor: float = 1.0, l1_params: dict | None = None,
                    motor_wait_s: float = 0.0) -> tuple[Trajectory, dict]:
    """Fly the flight-test mission through the SITL firmware; (trajectory of the mission
    window, facts of the run: hub stats, final height, landing). Durations are sim time;
    ``real_time_factor`` < 1 runs the hub (and so the firmware) slower than the wall clock,
    as :func:`crazyflie_flight.fly_bridge` runs the model; ``motor_wait_s``: the node's
    ``sitl_motor_wait_s`` (the hub waits for the firmware's answer to each IMU sample)."""
    scenario = flight_test_scenario(duration_s=duration_s, feedforward=feedforward, l1=l1,
                                    payload_kg=payload_kg, seed=seed)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    vcf = VirtualCrazyflieNode(context=context, parameter_overrides=[
        Parameter('firmware', value='sitl'), Parameter('sitl_app', value=str(FIRMWARE_DIR)),
        Parameter('port', value=0), Parameter('seed', value=seed),
        Parameter('real_time_factor', value=float(real_time_factor)),
        Parameter('sitl_motor_wait_s', value=float(motor_wait_s)),
        Parameter('sitl_log', value=str(out_dir / 'firmware.log'))])
    hub = vcf.hub
    rec = _Recorder()
    hub.tap_truth(rec.on_truth)
    probe = Node('mission', context=context,
                 parameter_overrides=[Parameter('use_sim_time', value=True)])
    probe.create_subscription(Vector3Stamped, 'control/attitude_reference', lambda m: setattr(
        rec, 'ref', (m.vector.x, m.vector.y, m.vector.z)), COMMAND_QOS)
    probe.create_subscription(WrenchStamped, 'control/moment', lambda m: setattr(
        rec, 'moment_y', m.wrench.torque.y), COMMAND_QOS)
    ex = SingleThreadedExecutor(context=context)
    for n in (vcf, probe):
        ex.add_node(n)
    spin = lambda dt: ex.spin_once(timeout_sec=dt)  # noqa: E731
    sim_t = lambda: hub.sim.time_s  # noqa: E731
    z = lambda: hub.sim.ground_truth().position[2]  # noqa: E731
    group = ProcessGroup(out_dir / 'logs')
    facts = LAST_FACTS
    facts.clear()
    try:
        ground = ground_params(feedforward, l1, l1_params)
        augmentation = {n: ground.pop(n) for n in AT_HOVER if n in ground}
        for exe, params in ground.items():
            group.start(exe, params=params)
        bridge = group.start('bridge_node', params={'uri': hub.uri, 'use_sim_time': True,
                                           'toc_cache_dir': str(out_dir / 'toc')})
        wait_until(lambda: graph_ready(probe, publishers={'odom': 1},
                                       subscribers={'odom': 1, 'imu': 1}),
                   spin=spin, timeout_s=60.0, what='the ground graph', group=group)
        wait_until(lambda: hub.stats.to_firmware > 300, spin=spin, timeout_s=60.0,
                   what='the bridge connected', group=group)
        cmd = probe.create_publisher(PoseStamped, 'cmd/pose', COMMAND_QOS)
        joints = probe.create_publisher(JointState, 'arm/command', COMMAND_QOS)
        wait_until(lambda: cmd.get_subscription_count() > 0 and
                   joints.get_subscription_count() > 0, spin=spin, timeout_s=10.0,
                   what='cmd/pose and arm/command subscribed', group=group)
        hold = np.array(scenario.hold, dtype=float)
        target = [hold]

        def command(t_mission: float) -> None:
            stamp = convert.s_to_ns(sim_t())
            rec.command = scenario.arm(max(t_mission, 0.0))
            joints.publish(convert.joint_state_msg(stamp, rec.command))
            cmd.publish(convert.pose_msg(stamp, target[0], (0.0, 0.0, 0.0, 1.0)))

        last_trace = [0.0]

        def trace(what: str) -> None:        # 10 Hz of (phase, t, z, pitch deg) for a report
            if time.monotonic() - last_trace[0] >= 0.1:
                last_trace[0] = time.monotonic()
                truth = hub.sim.ground_truth()
                facts.setdefault('trace', []).append(
                    (what, round(sim_t(), 2), round(float(truth.position[2]), 3),
                     round(float(np.degrees(quat_to_euler_zyx(truth.quaternion)[1])), 1)))

        def run_for(seconds: float, t_of=lambda: 0.0, what='flying') -> None:
            end, wall_end = sim_t() + seconds, time.monotonic() + 3.0 * seconds / real_time_factor
            while sim_t() < end:
                if time.monotonic() > wall_end:
                    raise ProcessError(f'the hub stalled while {what} ({hub.stats})')
                group.check_alive()
                if hub.exit_code is not None:
                    raise ProcessError(f'the firmware exited ({hub.exit_code}) while {what}')
                command(t_of())
                spin(0.01)
                trace(what)

        facts['arm'] = arm(probe, spin, group, True)
        run_for(3.0, what='taking off')
        wait_until(lambda: (command(0.0), trace('climbing'), z() > hold[2] - 0.15)[2],
                   spin=spin, timeout_s=20.0, what='the take-off to the hold point', group=group)
        for exe, params in augmentation.items():    # engaged at hover
            group.start(exe, params=params)
        wait_until(lambda: (command(0.0), trace('engaging'), graph_ready(
            probe, publishers={'control/feedforward': 1}, subscribers={'imu': 2 + l1}))[2],
                   spin=spin, timeout_s=60.0, what='the augmentation nodes', group=group)
        run_for(settle_s, what='settling')
        if kill_bridge:
            facts.update(_kill_bridge(hub, bridge, group, spin))
            return rec.trajectory(scenario.name, hold, sim_t()), dict(facts)
        hub.request_payload(payload_kg)
        t0 = sim_t()
        rec.active = True
        run_for(duration_s, lambda: sim_t() - t0, what='the mission')
        rec.active = False
        t_land = sim_t()                # descend at LAND_RATE_M_S, the arm held where it is

        def landing_t() -> float:
            target[0] = np.array([hold[0], hold[1], max(
                0.05, hold[2] - LAND_RATE_M_S * (sim_t() - t_land))])
            return duration_s
        run_for(hold[2] / LAND_RATE_M_S + 2.0, landing_t, what='landing')
        facts['landed_z_m'] = z()
        facts['disarm'] = arm(probe, spin, group, False)
        facts['hub'] = str(hub.stats)
    finally:
        group.stop()
        ex.shutdown()
        probe.destroy_node()
        vcf.destroy_node()
    return rec.trajectory(scenario.name, hold, t0), dict(facts)

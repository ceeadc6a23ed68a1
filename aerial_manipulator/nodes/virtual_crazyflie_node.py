"""``virtual_crazyflie``: the simulated vehicle behind a CRTP-over-UDP link, and its room.

Runs :class:`~aerial_manipulator.crazyflie.virtual.VirtualCrazyflie` on ``host``:``port``
(cflib ``udp://127.0.0.1:19850`` by default) over
:class:`~aerial_manipulator.crazyflie.sim_backend.SimBackend`: the simulator steps on the
virtual Crazyflie's thread at ``real_time_factor`` × wall clock. The vehicle starts landed
and disarmed (or, ``start_airborne``, hovering and holding a setpoint it must get again
within the supervisor's 0.5 s); a bridge arms it and flies it through cflib.

Publishes what the room and the simulation would: ``mocap/pose`` (PoseStamped, ``world``,
best-effort — the Vicon, which the bridge must turn into extpose through ``mocap_node`` and
``odom``), ``/clock`` (sim time, at every simulator advance), ``sim/ground_truth``
(Odometry: pose in ``world``, twist in ``base_link``) at ``truth_rate_hz``. Subscribes
``sim/payload`` (std_msgs/Float64, kg: the physical tip payload, unknown to the vehicle).
Stamps are sim time. ``/diagnostics`` carries the link counters (malformed, unknown packets).

``firmware: sitl`` puts the real Crazyflie firmware in the loop instead of the Python model:
the node builds (cached) and starts the SITL executable and runs
:class:`~aerial_manipulator.crazyflie.sitl_hub.SitlHub` over the same simulator — IMU at
1 kHz of sim time, barometer, motor duties → rotor thrust, cflib's CRTP relayed on
``host``:``port`` — at ``real_time_factor`` (≤ 1: the firmware's clock is the hub's), with the
same three outputs. The firmware's own supervisor, estimator and
controllers then answer cflib. If the firmware process dies the node logs it and exits with
status 3.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from aerial_manipulator.crazyflie import sitl_build, sitl_protocol
from aerial_manipulator.crazyflie.appchannel_packet import VERSION
from aerial_manipulator.crazyflie.sim_backend import SimBackend
from aerial_manipulator.crazyflie.sitl_hub import SitlHub
from aerial_manipulator.crazyflie.virtual import DEFAULT_PORT, VirtualCrazyflie
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import (COMMAND_QOS, SENSOR_QOS, SUBSCRIBE_ANY_QOS,
                                             GraphNode, run)
from aerial_manipulator.runtime.params import NodeParams, param
from aerial_manipulator.sim.config import load_sim_config
from aerial_manipulator.sim.simulator import Simulator


@dataclass(frozen=True)
class VirtualCrazyflieParams(NodeParams):
    host: str = param('127.0.0.1', 'UDP address to bind.', read_only=True)
    port: int = param(DEFAULT_PORT, 'UDP port (cflib scans 19850–19859); 0 = any free one.',
                      lo=0, hi=65535, read_only=True)
    real_time_factor: float = param(1.0, 'Sim seconds per wall second; 0 = as fast as '
                                    'possible (lockstep steps of 2 ms).', lo=0.0, hi=20.0,
                                    read_only=True)
    sim_config: str = param('', "Path of the sim YAML; '' = the package's config/sim.yaml.",
                            read_only=True)
    seed: int = param(0, 'Seed of every noise stream of the simulator.', lo=0, hi=2 ** 31 - 1,
                      read_only=True)
    firmware_impl: str = param('python', 'The vehicle law the simulator flies: python (the firmware model) or c (firmware/src/law compiled for the host).',
                               choices=('python', 'c'), read_only=True)
    payload_mass: float = param(0.0, 'Physical tip payload at start, kg.', lo=0.0, hi=1.0,
                                read_only=True)
    truth_rate_hz: float = param(100.0, 'Rate of sim/ground_truth (sim time), Hz.',
                                 lo=1.0, hi=1000.0, read_only=True)
    battery_v: float = param(11.1, 'Pack voltage the vehicle reports, V.', lo=0.0, hi=60.0)
    start_airborne: bool = param(False, 'Start hovering (armed, holding start_height_m above '
                                 'the origin) instead of landed and disarmed.', read_only=True)
    start_height_m: float = param(1.0, 'Hover height of start_airborne, m.', lo=0.1, hi=10.0,
                                  read_only=True)
    app_version: int = param(VERSION, "The firmware app's amapp.version param; -1 = absent "
                             '(a firmware without the app).', lo=-1, hi=255, read_only=True)
    servo_max_rad: float = param(3.14159265, "model: the app's amapp.servoMaxRad at start, "
                                 'rad (servo commands clamped to ±it; 0 holds both servos '
                                 'centred).', lo=0.0, hi=3.14159265, read_only=True)

    firmware: str = param('model', "The vehicle's firmware: 'model' (the Python model) or "
                          "'sitl' (the real Crazyflie firmware, built natively).",
                          choices=('model', 'sitl'), read_only=True)
    physics_port: int = param(0, 'sitl: UDP port of the firmware-physics link on 127.0.0.1; '
                              '0 = any free one.', lo=0, hi=65535, read_only=True)
    sitl_app: str = param('', "sitl: folder of the out-of-tree app compiled into the "
                          "firmware; '' = the stock firmware.", read_only=True)
    sitl_log: str = param('', "sitl: file for the firmware's console output; '' = none.",
                          read_only=True)
    sitl_motor_wait_s: float = param(0.0, "sitl: longest wall-clock wait for the firmware's "
                                     'motor packet after each IMU sample, s; 0 = free-running '
                                     '(a late firmware misses samples; waiting slows the hub '
                                     'instead: below real time only).', lo=0.0, hi=1.0,
                                     read_only=True)

    def check(self) -> str | None:
        if self.firmware == 'sitl' and self.start_airborne:
            return ('start_airborne needs firmware: model (the SITL firmware calibrates its '
                    'gyro on the ground)')
        if self.firmware == 'sitl' and not 0.0 < self.real_time_factor <= 1.0:
            return ('real_time_factor must be in (0, 1] with firmware: sitl (the firmware '
                    'runs on the hub\'s clock, which the wall clock paces)')
        if self.firmware == 'model' and (self.sitl_app or self.physics_port
                                         or self.sitl_motor_wait_s):
            return 'sitl_app / physics_port / sitl_motor_wait_s are for firmware: sitl'
        return None


class VirtualCrazyflieNode(GraphNode):
    """The simulator behind a virtual Crazyflie, plus the room's streams (module docstring)."""

    PARAMS = VirtualCrazyflieParams
    #: Set (process-wide) to the firmware's exit code when the SITL firmware died.
    firmware_exit: int | None = None

    def __init__(self, *, context=None, name: str = 'virtual_crazyflie', **kw) -> None:
        super().__init__(name, context=context, **kw)
        prm = self.params
        scfg = load_sim_config(prm.sim_config or None)
        sim = Simulator(self.vehicle, scfg, seed=prm.seed, payload_kg=prm.payload_mass,
                        firmware_impl=prm.firmware_impl)
        if prm.start_airborne:
            sim.reset(airborne=True, position=(0.0, 0.0, prm.start_height_m))
        self.pub_mocap = self.create_publisher(PoseStamped, 'mocap/pose', SENSOR_QOS)
        self.pub_truth = self.create_publisher(Odometry, 'sim/ground_truth', COMMAND_QOS)
        self.pub_clock = self.create_publisher(Clock, '/clock', COMMAND_QOS)
        self.subscribe(Float64, 'sim/payload', self.on_payload,
                       qos=SUBSCRIBE_ANY_QOS)   # matches either publisher's QoS
        self.hub = self.vcf = self.backend = None
        if prm.firmware == 'sitl':
            self._start_sitl(sim)
        else:
            self._start_model(sim)

    def _start_model(self, sim) -> None:
        prm = self.params
        self.backend = SimBackend(sim, battery_v=prm.battery_v, on_mocap=self.publish_mocap,
                                  on_truth=self.publish_truth,
                                  truth_period_s=1.0 / prm.truth_rate_hz,
                                  app_version=None if prm.app_version < 0 else prm.app_version,
                                  servo_max_rad=prm.servo_max_rad)
        self.vcf = VirtualCrazyflie(self.backend, host=prm.host, port=prm.port,
                                    real_time_factor=prm.real_time_factor,
                                    on_advance=self.publish_clock)
        self.create_timer(0.5, self.update_diagnostics)
        self.vcf.start()
        self.get_logger().info(f'virtual Crazyflie on {self.vcf.uri}')

    def _start_sitl(self, sim) -> None:
        prm = self.params
        sysid = sitl_protocol.vehicle_sysid(self.vehicle)
        app = Path(prm.sitl_app) if prm.sitl_app else None
        self.get_logger().info('SITL firmware: building or taking it from the cache')
        binary = sitl_build.sitl_binary(app, sysid=sysid, vcfg=self.vehicle)
        self.hub = SitlHub(sim, binary, sysid, cflib_host=prm.host, cflib_port=prm.port,
                           physics_port=prm.physics_port,
                           log_path=Path(prm.sitl_log) if prm.sitl_log else None,
                           on_mocap=self.publish_mocap, on_truth=self.publish_truth,
                           truth_period_s=1.0 / prm.truth_rate_hz,
                           on_advance=self.publish_clock, on_exit=self.on_firmware_exit,
                           real_time_factor=prm.real_time_factor,
                           motor_wait_s=prm.sitl_motor_wait_s)
        self.hub.start()
        self.create_timer(0.5, self.update_diagnostics)
        self.get_logger().info(f'SITL firmware pid {self.hub.pid} ({binary}), physics on '
                               f'udp port {self.hub.physics_port}')
        if not self.hub.wait_ready(60.0):
            self.hub.stop()
            raise sitl_build.SitlBuildError('the SITL firmware did not calibrate within 60 s '
                                            f'({self.hub.stats})')
        self.get_logger().info(f'virtual Crazyflie (SITL firmware) on {self.hub.uri}')

    def on_firmware_exit(self, code: int) -> None:
        """The SITL process died (hub thread): say so and stop the node, status 3."""
        VirtualCrazyflieNode.firmware_exit = code
        self.get_logger().error(f'the SITL firmware (pid {self.hub.pid}) exited with status '
                                f'{code}: the vehicle is gone, stopping')
        rclpy.try_shutdown(context=self.context)

    def destroy_node(self) -> None:
        for part in (self.vcf, self.hub):
            if part is not None:
                part.stop()
        super().destroy_node()

    def on_payload(self, msg: Float64) -> None:
        kg = float(msg.data)
        if not 0.0 <= kg <= 1.0:
            raise convert.RejectedMessage('out_of_range', f'sim/payload = {kg!r} kg')
        (self.hub or self.backend).request_payload(kg)
        self.diag.values['payload_kg'] = f'{kg:.4f}'

    # --- called on the virtual Crazyflie's thread (quiet once the context is shut down) --
    def publish_clock(self, t_s: float) -> None:
        if not self.context.ok():
            return
        msg = Clock()
        msg.clock = convert.ns_to_stamp(convert.s_to_ns(t_s))
        self.pub_clock.publish(msg)

    def publish_mocap(self, pose) -> None:
        if not self.context.ok():
            return
        self.pub_mocap.publish(convert.pose_msg(convert.s_to_ns(pose.stamp), pose.position,
                                                pose.quaternion))

    def publish_truth(self, truth) -> None:
        if not self.context.ok():
            return
        self.pub_truth.publish(convert.odometry_from_world(
            convert.s_to_ns(truth.stamp), truth.position, truth.quaternion, truth.velocity,
            truth.body_rates))

    def update_diagnostics(self) -> None:
        if self.hub is not None:
            s = self.hub.stats
            self.diag.values.update({
                'uri': self.hub.uri, 'sim_time_s': f'{self.hub.sim.time_s:.3f}',
                'firmware': 'sitl', 'firmware.pid': str(self.hub.pid),
                'steps': str(s.steps), 'resyncs': str(s.resyncs),
                'lag_max_ms': f'{s.lag_max_steps * self.hub.wall_per_step_s * 1e3:.0f}',
                'motor_packets': str(s.motor_packets), 'crtp.to_firmware': str(s.to_firmware),
                'crtp.to_cflib': str(s.to_cflib), 'crtp.refused': str(s.refused)})
            return
        s = self.vcf.stats
        self.diag.values.update({
            'uri': self.vcf.uri, 'sim_time_s': f'{self.backend.time_s():.3f}',
            'firmware.state': self.backend.sim.firmware.state,
            'crtp.received': str(s.received), 'crtp.sent': str(s.sent),
            'crtp.malformed': str(s.malformed), 'crtp.unknown': str(s.unknown),
            'crtp.lost_while_paused': str(s.lost_while_paused),
            'extposes': str(self.backend.extposes)})


def main(args=None) -> None:
    """The console script: exit status 3 when the SITL firmware died under the node."""
    code = run([VirtualCrazyflieNode], args, prog='virtual_crazyflie')
    if VirtualCrazyflieNode.firmware_exit is not None:
        print(f'virtual_crazyflie: the SITL firmware exited with status '
              f'{VirtualCrazyflieNode.firmware_exit}', file=sys.stderr, flush=True)
        code = code or 3
    sys.exit(code)


if __name__ == '__main__':
    main()

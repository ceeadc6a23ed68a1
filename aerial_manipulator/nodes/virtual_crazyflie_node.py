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
"""
from __future__ import annotations

from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from aerial_manipulator.crazyflie.appchannel_packet import VERSION
from aerial_manipulator.crazyflie.sim_backend import SimBackend
from aerial_manipulator.crazyflie.virtual import DEFAULT_PORT, VirtualCrazyflie
from aerial_manipulator.nodes import convert
from aerial_manipulator.nodes.common import (COMMAND_QOS, SENSOR_QOS, SUBSCRIBE_ANY_QOS,
                                             GraphNode, main_for)
from aerial_manipulator.nodes.params import NodeParams, param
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


class VirtualCrazyflieNode(GraphNode):
    """The simulator behind a virtual Crazyflie, plus the room's streams (module docstring)."""

    PARAMS = VirtualCrazyflieParams

    def __init__(self, *, context=None, name: str = 'virtual_crazyflie', **kw) -> None:
        super().__init__(name, context=context, **kw)
        prm = self.params
        scfg = load_sim_config(prm.sim_config or None)
        sim = Simulator(self.vehicle, scfg, seed=prm.seed, payload_kg=prm.payload_mass)
        if prm.start_airborne:
            sim.reset(airborne=True, position=(0.0, 0.0, prm.start_height_m))
        self.pub_mocap = self.create_publisher(PoseStamped, 'mocap/pose', SENSOR_QOS)
        self.pub_truth = self.create_publisher(Odometry, 'sim/ground_truth', COMMAND_QOS)
        self.pub_clock = self.create_publisher(Clock, '/clock', COMMAND_QOS)
        self.backend = SimBackend(sim, battery_v=prm.battery_v, on_mocap=self.publish_mocap,
                                  on_truth=self.publish_truth,
                                  truth_period_s=1.0 / prm.truth_rate_hz,
                                  app_version=None if prm.app_version < 0 else prm.app_version)
        self.subscribe(Float64, 'sim/payload', self.on_payload,
                       qos=SUBSCRIBE_ANY_QOS)   # matches either publisher's QoS
        self.vcf = VirtualCrazyflie(self.backend, host=prm.host, port=prm.port,
                                    real_time_factor=prm.real_time_factor,
                                    on_advance=self.publish_clock)
        self.create_timer(0.5, self.update_diagnostics)
        self.vcf.start()
        self.get_logger().info(f'virtual Crazyflie on {self.vcf.uri}')

    def destroy_node(self) -> None:
        self.vcf.stop()
        super().destroy_node()

    def on_payload(self, msg: Float64) -> None:
        kg = float(msg.data)
        if not 0.0 <= kg <= 1.0:
            raise convert.RejectedMessage('out_of_range', f'sim/payload = {kg!r} kg')
        self.backend.request_payload(kg)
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
        s = self.vcf.stats
        self.diag.values.update({
            'uri': self.vcf.uri, 'sim_time_s': f'{self.backend.time_s():.3f}',
            'firmware.state': self.backend.sim.firmware.state,
            'crtp.received': str(s.received), 'crtp.sent': str(s.sent),
            'crtp.malformed': str(s.malformed), 'crtp.unknown': str(s.unknown),
            'crtp.lost_while_paused': str(s.lost_while_paused),
            'extposes': str(self.backend.extposes)})


main = main_for(VirtualCrazyflieNode, 'virtual_crazyflie')

if __name__ == '__main__':
    main()

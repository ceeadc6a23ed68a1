"""The geometric form of ``l1_node``: what it reads and publishes when the vehicle publishes
no baseline integrators (``controller: geometric``); the law is
:class:`~aerial_manipulator.control.l1_geometric.GeometricL1`.

Per imu sample t (stamp-matched by ``l1_node``'s matcher): Ω from the imu gyro (rad/s, body),
the applied moment without the feedforward, ``control/moment`` torque − the
``control/feedforward_applied`` torque stamped t (N·m, body; u_a included). Without an applied
feedforward (a vehicle that does not report it) the moment is taken whole and
``event.no_applied_feedforward`` counts it. Publishes, stamped t:

* ``control/l1`` (WrenchStamped, ``base_link``): torque = u_a, N·m;
* ``l1/disturbance`` (WrenchStamped): torque = d̂ (all three axes), N·m, when subscribed;
* ``l1/payload_mass`` (geometry_msgs/Vector3Stamped, ``base_link``): x = the payload mass
  estimate m̂_p (kg), y = its 1-σ (kg), z = the tip's lever arm x_tip of this sample (m,
  > 0 forward: the estimate's leverage); published only while the estimate is defined
  (:mod:`aerial_manipulator.control.l1_geometric_payload`: the arm still for a window), the
  reason otherwise in ``/diagnostics`` (``value.payload``).

A step between samples longer than the bandwidth condition allows (1.5 ω h > 30°) counts as
``event.sparse_samples``.

The payload estimate takes the arm's body-relative angles and rates from ``arm/joint_states``
(``feedforward_node``'s servo estimate; the latest received) and the pitch from the imu.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import JointState

from aerial_manipulator.control.l1_geometric import GeometricL1
from aerial_manipulator.control.l1_geometric_payload import GeometricPayloadEstimator
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS

MOMENT = 'control/moment'
APPLIED = 'control/feedforward_applied'
JOINTS = 'arm/joint_states'
PAYLOAD = 'l1/payload_mass'


class GeometricForm:
    """The geometric form's law, payload estimate, inputs and outputs on ``node``."""

    def __init__(self, node, *, pub, pub_sigma, max_gap_s: float) -> None:
        self.node = node
        self.l1 = GeometricL1.from_config(node.vehicle, max_gap_s=max_gap_s)
        self.payload = GeometricPayloadEstimator(node.vehicle)
        self.pub, self.pub_sigma = pub, pub_sigma
        self.pub_payload = node.create_publisher(Vector3Stamped, PAYLOAD, COMMAND_QOS)
        self._joints: convert.Joints | None = None

    def subscribe(self):
        """Subscribe ``arm/joint_states`` (the node holds it only while in this form);
        returns the :class:`~aerial_manipulator.runtime.intra.Input`."""
        return self.node.subscribe(JointState, JOINTS, self._on_joints, raw=True)

    def _on_joints(self, data: bytes) -> None:
        self._joints = convert.joint_state_from_cdr(data)

    def reset(self) -> None:
        self.l1.reset()
        self.payload.reset()

    def step(self, stamp_ns: int, imu, moment: convert.Wrench, applied) -> None:
        """One matched sample (module doc); ``applied`` the Wrench or None."""
        diag = self.node.diag
        ff = applied.torque if applied is not None else convert.ZERO3
        if applied is None:
            diag.event('no_applied_feedforward')
        coarse = self.l1.coarse_steps
        u_a = self.l1.update(stamp_ns, imu.gyro, np.subtract(moment.torque, ff))
        if self.l1.coarse_steps != coarse:
            diag.event('sparse_samples')     # a step longer than the bandwidth allows
        self.pub.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, u_a))
        d_hat = self.l1.d_hat
        if self.pub_sigma.has_subscribers():
            self.pub_sigma.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, d_hat))
        j = self._joints
        if j is None or j.velocity is None:
            diag.values['payload'] = f'no {JOINTS} with rates yet'
            return
        pitch = quat_to_euler_zyx(imu.quaternion)[1]
        est = self.payload.update(float(d_hat[1]), j.position, j.velocity, pitch,
                                  float(ff[1]))
        diag.values['payload'] = est.reason
        if est.mass_kg is not None:
            self.pub_payload.publish(convert.vector3_cdr(
                stamp_ns, (est.mass_kg, est.sigma_kg, self.payload.lever_arm_m)))
            diag.values['payload_kg'] = f'{est.mass_kg:.5f}'

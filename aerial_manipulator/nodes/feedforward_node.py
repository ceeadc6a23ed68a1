"""``feedforward_node``: the arm's reaction torque, cancelled (thesis 3.3).

Subscribes ``arm/command`` (JointState ``joint1``/``joint2``, body-relative rad), ``imu``
(attitude, gyro) and ``angular_acceleration`` (AccelStamped, rad/s²); publishes, per imu
sample t and stamped t:

* ``control/feedforward`` (WrenchStamped, ``base_link``, reliable): torque.y = u_ff, N·m,
  from :class:`~aerial_manipulator.control.feedforward.TorqueFeedforward` (signs in
  :mod:`aerial_manipulator.model.manipulator`: u_ff = τ̂1 + τ̂2 = −τ_m);
* ``arm/joint_states`` (JointState): the servo estimate — body-relative angles (rad) and
  rates (rad/s) — with effort = the estimated joint torques τ̂1, τ̂2 (N·m, full model).

With ``follow_payload_estimate`` it also subscribes ``l1/payload_mass`` (Vector3Stamped from the
geometric L1: x the payload estimate kg, y its 1-σ kg) and models ``payload_mass`` + x at the
tip whenever y ≤ ``follow_max_sigma_kg``, moving to it at most 0.05 kg/s (off by default).
The estimate comes from the disturbance *beyond* the applied feedforward, so following it
does not move it (:mod:`aerial_manipulator.control.l1_geometric_payload`); it arrives a tick
after the sample it was made from, so a lockstep run that follows it is not tick-for-tick
deterministic.

Inputs per sample: θ from the imu attitude (ZYX Euler pitch, > 0 nose down), θ̇ ≈ gyro q (the
pitch-rate term of the Euler-angle kinematics; exact at zero roll), θ̈ from
``angular_acceleration`` stamped t (waited for, :mod:`.matching`). Fallback when it does not
come (no ``accel_estimator_node`` publishing, or ``accel_timeout_s`` passed): θ̈ = 0, counted
as ``event.accel_fallback``. Zero rather than a backward difference of the gyro: the
difference amplifies gyro noise by 1/dt (thesis fig. 3.3) straight into the torque, while
zero only drops the M·θ̈ coupling term, which is small and bounded. The arm command is the
latest one received (a held set-point) — or, with ``match_command`` (lockstep runs, where
sim_node's mission publishes a command stamped t_k every tick, before that tick's samples),
the latest stamped at or before t, waited for like θ̈ (:data:`~.matching.Need.UP_TO`): the
command a real ground station holds when the sample of t reaches it. Over DDS the command
and the imu travel on different topics, and a command that came after its imu sample, or
not at all, would make the same run differ (so the matched subscription is reliable). The servo
estimator is stepped by the imu stamps' dt. After a gap longer than ``max_gap_s`` the servo
estimate restarts at the command (settled: the servo reaches a set-point within ~0.3 s).

Gravity reference (parameter ``gravity_reference``): ``world`` (default, the thesis and
DESIGN.md: gravity at the inertial angles) or ``specific_force`` — the gravity term from the
imu's linear_acceleration (the accelerometer's specific force, body frame), the apparent
gravity the arm feels on the free-flying vehicle; an implausible sample (|f| outside
0.3–3 g) falls back to ``world``, counted as ``event.gravity_fallback``
(:mod:`aerial_manipulator.control.feedforward` has the derivation).

Output bound: each servo can exert at most ``servo.torque_limit_nm`` on its link, so the
arm's reaction — and u_ff — cannot exceed twice that; u_ff is clamped there (counted as
``event.torque_clamped``), which keeps a wild input from becoming a torque spike.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import AccelStamped, Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu, JointState

from aerial_manipulator.control.feedforward import (GRAVITY_REFERENCES, MODES,
                                                   TorqueFeedforward)
from aerial_manipulator.control.l1_geometric_payload import PayloadFollower
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import (COMMAND_QOS, SUBSCRIBE_ANY_QOS,
                                             SUBSCRIBE_RELIABLE_QOS, GraphNode, main_for)
from aerial_manipulator.runtime.matching import Need, StampMatcher
from aerial_manipulator.runtime.params import NodeParams, param

ACCEL = 'angular_acceleration'
PAYLOAD = 'l1/payload_mass'
COMMAND = 'arm/command'


@dataclass(frozen=True)
class FeedforwardParams(NodeParams):
    mode: str = param('full', 'off | static (gravity only) | full (eq. 3.3); default the '
                      'vehicle config\'s feedforward.mode.', choices=MODES)
    payload_mass: float = param(0.0, 'The modelled payload at the tip, kg; default the vehicle '
                                'config\'s manipulator.modelled_payload_kg.', lo=0.0, hi=1.0)
    accel_timeout_s: float = param(0.02, 'Longest wall-clock wait for angular_acceleration(t), s.',
                                   lo=0.0, hi=1.0)
    gravity_reference: str = param('world', 'world (the thesis: inertial angles) | '
                                   'specific_force (apparent gravity from the imu '
                                   'accelerometer).', choices=GRAVITY_REFERENCES)
    max_gap_s: float = param(0.5, 'A longer gap between imu samples restarts the servo '
                             'estimate at the command, s.', lo=0.001, hi=1.0)
    match_command: bool = param(False, 'Use the arm command stamped at or before each imu '
                                'sample, waited for (lockstep: a command every tick); off: '
                                'the latest received.', read_only=True)
    follow_payload_estimate: bool = param(
        False, 'Model payload_mass + the l1/payload_mass estimate (geometric L1), reached at '
        '0.05 kg/s, whenever its 1-sigma is at most follow_max_sigma_kg.', read_only=True)
    follow_max_sigma_kg: float = param(0.005, 'Largest 1-sigma of a payload estimate '
                                       'followed, kg.', lo=1e-5, hi=1.0)


class FeedforwardNode(GraphNode):
    """Thin adapter over TorqueFeedforward (see module docstring)."""

    PARAMS = FeedforwardParams

    def __init__(self, *, context=None, name: str = 'feedforward_node', **kw) -> None:
        super().__init__(name, context=context, **kw)
        self.ff = TorqueFeedforward(self.vehicle, mode=self.params.mode,
                                    payload_kg=self.params.payload_mass,
                                    gravity_reference=self.params.gravity_reference)
        m = self.vehicle.manipulator
        self._limits = np.array([m.joint1_limits_rad, m.joint2_limits_rad])
        self.command = np.clip(np.zeros(2), self._limits[:, 0], self._limits[:, 1])
        self._torque_bound = 2.0 * self.vehicle.servo.torque_limit_nm
        self._last_stamp: int | None = None
        self.pub_ff = self.create_publisher(WrenchStamped, 'control/feedforward', COMMAND_QOS)
        self.pub_js = self.create_publisher(JointState, 'arm/joint_states', COMMAND_QOS)
        needs = {ACCEL: Need.SAME}
        if self.params.match_command:
            needs[COMMAND] = Need.UP_TO
        self.matcher = StampMatcher(self, needs, self.on_matched,
                                    timeout_s=self.params.accel_timeout_s)
        # matched commands are waited for: reliable, so a lost one is sent again (the
        # lockstep's publishers are reliable); otherwise any publisher's
        qos = SUBSCRIBE_RELIABLE_QOS if self.params.match_command else SUBSCRIBE_ANY_QOS
        self.subscribe(JointState, COMMAND, self.on_command, raw=True, qos=qos)
        self.subscribe(Imu, 'imu', self.on_imu, nominal_rate_hz=1000.0, stale_after_s=0.1,
                       raw=True)
        self.subscribe(AccelStamped, ACCEL, self.on_accel, raw=True)
        self.follower = PayloadFollower(self.params.payload_mass,
                                        max_sigma_kg=self.params.follow_max_sigma_kg)
        if self.params.follow_payload_estimate:
            self.subscribe(Vector3Stamped, PAYLOAD, self.on_payload_estimate, raw=True)

    def vehicle_defaults(self, cfg) -> dict:
        return {'mode': cfg.feedforward.mode, 'payload_mass': cfg.manipulator.modelled_payload_kg}

    def on_params_changed(self, new: FeedforwardParams) -> None:
        self.ff.set_mode(new.mode)
        self.ff.set_gravity_reference(new.gravity_reference)
        self.ff.set_payload(new.payload_mass)
        self.matcher.set_timeout(new.accel_timeout_s)

    def on_payload_estimate(self, data: bytes) -> None:
        """``l1/payload_mass`` (x kg, y 1-σ kg): the modelled payload moves towards
        ``payload_mass`` + x while y ≤ follow_max_sigma_kg, slew-limited
        (:class:`~aerial_manipulator.control.l1_geometric_payload.PayloadFollower`)."""
        v = convert.vector3_from_cdr(data, limit=1.0, name=PAYLOAD)
        self.check_stamp(PAYLOAD, v.stamp_ns)
        mass, sigma = float(v.vector[0]), float(v.vector[1])
        f = self.follower
        f.base_kg, f.max_sigma_kg = self.params.payload_mass, self.params.follow_max_sigma_kg
        if not 0.0 <= sigma <= f.max_sigma_kg:
            self.diag.event('payload_estimate_not_followed')
        self.ff.set_payload(f.update(v.stamp_ns * 1e-9, mass, sigma))
        self.diag.values['followed_payload_kg'] = f'{self.ff.payload_kg:.5f}'

    def on_command(self, data: bytes) -> None:
        j = convert.joint_state_from_cdr(data)
        self.check_stamp(COMMAND, j.stamp_ns)
        # np.clip's result (the angles are finite), without its Python wrapper
        clipped = np.minimum(np.maximum(j.position, self._limits[:, 0]), self._limits[:, 1])
        if np.count_nonzero(clipped != j.position):
            self.diag.event('command_clipped')
        self.command = clipped
        if COMMAND in self.matcher.needs:
            self.matcher.add_aux(COMMAND, j.stamp_ns, clipped)

    def on_imu(self, data: bytes) -> None:
        s = convert.imu_from_cdr(data)
        self.check_stamp('imu', s.stamp_ns)
        self.matcher.add_primary(s.stamp_ns, s)

    def on_accel(self, data: bytes) -> None:
        a = convert.angular_accel_from_cdr(data)
        self.check_stamp(ACCEL, a.stamp_ns)
        self.matcher.add_aux(ACCEL, a.stamp_ns, a.vector)

    def on_matched(self, stamp_ns: int, imu, matched: dict, missing) -> None:
        if matched[ACCEL] is None:
            self.diag.event('accel_fallback')
            pitch_accel = 0.0
        else:
            pitch_accel = float(matched[ACCEL][1][1])
        command = self.command
        if matched.get(COMMAND) is not None:
            command = matched[COMMAND][1]
        _, pitch, _ = quat_to_euler_zyx(imu.quaternion)
        gap = None if self._last_stamp is None else (stamp_ns - self._last_stamp) * 1e-9
        if gap is None or gap > self.params.max_gap_s:
            if gap is not None:
                self.diag.event('reset_gap')
            self.ff.reset(command)
            gap = 1e-3   # a settled servo: the first update only evaluates the model
        self._last_stamp = stamp_ns
        out = self.ff.update(command, pitch, float(imu.gyro[1]), pitch_accel, gap,
                             specific_force=imu.accel)
        if self.ff.gravity_reference != out.gravity_reference:
            self.diag.event('gravity_fallback')
        u_ff = min(max(out.torque_nm, -self._torque_bound), self._torque_bound)
        if u_ff != out.torque_nm:
            self.diag.event('torque_clamped')
        self.pub_ff.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, (0.0, u_ff, 0.0)))
        if self.pub_js.has_subscribers():
            self.pub_js.publish(convert.joint_state_cdr(stamp_ns, out.body_angles,
                                                        out.body_rates, out.joint_torques))


main = main_for(FeedforwardNode, 'feedforward_node')

if __name__ == '__main__':
    main()

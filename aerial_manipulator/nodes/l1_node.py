"""``l1_node``: L1 adaptive augmentation of the PI baseline (thesis 3.4).

Subscribes ``imu`` (attitude, gyro) and the vehicle's ``control/attitude_reference``,
``control/rate_integral`` (x_I1) and ``control/attitude_integral`` (x_I2), all
Vector3Stamped (roll, pitch, yaw components, ``base_link``). For each imu sample t it waits
for the three vehicle samples stamped t (:mod:`aerial_manipulator.runtime.matching`), forms per axis
x = [angle (rad, ZYX Euler), body rate (rad/s, gyro), x_I1 (rad), x_I2 (rad·s)] and the
reference r, runs :class:`~aerial_manipulator.control.l1.L1Augmentation` with dt from the
imu stamps, and publishes, stamped t, on reliable QoS:

* ``control/l1`` (WrenchStamped, ``base_link``): torque = u_a, N·m;
* ``l1/disturbance`` (WrenchStamped): torque = σ̂₁ per axis, N·m (the matched estimate).

A vehicle sample that does not come within ``match_timeout_s``, or came and was refused
(wrong frame, out of range: the tick leaves at once), is replaced by the last one received
(``event.held.<topic>``). Behind, the node sheds stale samples (:mod:`aerial_manipulator.runtime.matching`). The design
is checked at start-up (A_m Hurwitz, H₁ minimum-phase, C(s) stable): a failing one makes the
node refuse to start with the reason.

**Form.** The node takes the form of what the vehicle publishes: integrator topics with a
publisher → the PI form above; none (the geometric baseline publishes none) → the geometric
form (:mod:`.l1_geometric_form`: ``imu`` gyro, ``control/moment`` and
``control/feedforward_applied`` into
:class:`~aerial_manipulator.control.l1_geometric.GeometricL1`, also ``l1/payload_mass``),
whose design is checked at start-up as well. The choice is logged and on ``/diagnostics``
(``value.form``: ``pi`` | ``geometric``), looked at again every :data:`FORM_CHECK_S`; each form
waits only for its own topics. In the PI form the geometric form's inputs are dropped:
``arm/joint_states`` is subscribed only while the geometric form is in force or not yet
ruled out (``feedforward_node`` publishes it only to subscribers), and ``control/moment`` and
``control/feedforward_applied`` likewise on a live clock; under simulated time they stay
subscribed, not decoded (a lockstep ``sim_node`` holds its first tick until the subscriptions
it counted before the form was chosen have matched). A PI vehicle publishes
``control/moment`` at the control rate for ``accel_estimator_node``: taking and decoding
each sample here, and a servo estimate published for this reader alone, cost both nodes CPU
on every tick for nothing (docs/performance_realclock.md). Back in the geometric form the
moments are subscribed again, and their first samples come once the new subscriptions have
matched (the form change restarts the law anyway).

**Filter of the PI form** (``filter_bandwidth_rad_s`` ω, ``filter_order`` n of
C(s) = (ω/(s+ω))ⁿ, default the vehicle build's ``l1``): the committed 50 rad/s, n = 3 is sized
for the in-vehicle graph (2 ms latency). Its delay margin with no payload is 12.4 ms at the
bridge's 10 ms sampling (:mod:`aerial_manipulator.control.l1_margins`; 30.7 ms with 25 g).
Behind the bridge the augmentation reaches the mixer a 100 Hz log sample, the link both ways
and the graph later, more than that: with no payload the loop oscillates and grows until the
vehicle is lost (through the real firmware in real time, 1–5 s after engaging). There set
30 rad/s, n = 3: delay margin 201 ms with no payload (PM 87°), 69 ms with 10 g, 30.6 ms with
25 g (PM 17°) — the payload's margin is the baseline's slow mode, the same for either ω — at
the price of a slower rejection (ω). (20 rad/s, n = 4 has 290 / 45 ms, but through the bridge
its lag lost the vehicle in the payload swing of the flight-test mission in each of three
runs, on a host at load 10–14.)
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import Imu

from aerial_manipulator.control.l1 import L1Augmentation
from aerial_manipulator.model.rotation import quat_to_euler_zyx
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import COMMAND_QOS, GraphNode, main_for
from aerial_manipulator.nodes.l1_geometric_form import APPLIED, JOINTS, MOMENT, GeometricForm
from aerial_manipulator.runtime.matching import Need, StampMatcher
from aerial_manipulator.runtime.params import NodeParams, param

REFERENCE = 'control/attitude_reference'
RATE_INT = 'control/rate_integral'
ATT_INT = 'control/attitude_integral'
LIMIT = {REFERENCE: convert.LIMITS.angle_rad, RATE_INT: convert.LIMITS.integrator,
         ATT_INT: convert.LIMITS.integrator}
#: How often the node looks again at which form the vehicle's topics call for, s.
FORM_CHECK_S = 1.0


@dataclass(frozen=True)
class L1NodeParams(NodeParams):
    matched_only: bool = param(False, 'Drop the unmatched term C H1⁻¹ H2 σ̂₂ of eq. 3.7.',
                               read_only=True)
    match_timeout_s: float = param(0.02, 'Longest wall-clock wait for the vehicle topics, s.',
                                   lo=0.0, hi=1.0)
    max_gap_s: float = param(0.5, 'A longer gap between imu samples restarts the predictor, s.',
                             lo=0.001, hi=1.0)
    filter_bandwidth_rad_s: float = param(50.0, 'ω of C(s) of the PI form, rad/s; default the '
                                          'vehicle build (l1.filter_bandwidth_rad_s).',
                                          lo=1.0, hi=500.0, read_only=True)
    filter_order: int = param(3, 'n of C(s) of the PI form; default the vehicle build '
                              '(l1.filter_order).', lo=1, hi=6, read_only=True)


class L1Node(GraphNode):
    """Thin adapter over L1Augmentation (see module docstring)."""

    PARAMS = L1NodeParams

    def __init__(self, *, context=None, name: str = 'l1_node', **kw) -> None:
        super().__init__(name, context=context, **kw)
        prm = self.params
        cfg = dataclasses.replace(self.vehicle, l1=dataclasses.replace(
            self.vehicle.l1, filter_bandwidth_rad_s=prm.filter_bandwidth_rad_s,
            filter_order=prm.filter_order))
        self.l1 = L1Augmentation.from_config(cfg, matched_only=prm.matched_only)
        self._last_stamp: int | None = None
        self.pub = self.create_publisher(WrenchStamped, 'control/l1', COMMAND_QOS)
        self.pub_sigma = self.create_publisher(WrenchStamped, 'l1/disturbance', COMMAND_QOS)
        self.geometric = GeometricForm(self, pub=self.pub, pub_sigma=self.pub_sigma,
                                       max_gap_s=self.params.max_gap_s)
        # first: the executor takes ready subscriptions in creation order, so a pass that
        # takes both has the joint states in before the moment that releases a sample
        self._geometric_inputs = {JOINTS: self.geometric.subscribe(), MOMENT: None,
                                  APPLIED: None}
        needs = {REFERENCE: Need.SAME, RATE_INT: Need.SAME, ATT_INT: Need.SAME,
                 MOMENT: Need.SAME, APPLIED: Need.SAME}
        self.matcher = StampMatcher(self, needs, self.on_matched,
                                    timeout_s=self.params.match_timeout_s)
        self.subscribe(Imu, 'imu', self.on_imu, nominal_rate_hz=1000.0, stale_after_s=0.1,
                       raw=True)
        for topic in (REFERENCE, RATE_INT, ATT_INT):
            self.subscribe(Vector3Stamped, topic, self.on_vehicle(topic), raw=True)
        self._hold_geometric_inputs(None)
        self.form: str | None = None
        self._form_checked_ns = 0

    def vehicle_defaults(self, cfg) -> dict:
        return {'filter_bandwidth_rad_s': cfg.l1.filter_bandwidth_rad_s,
                'filter_order': cfg.l1.filter_order}

    def on_params_changed(self, new: L1NodeParams) -> None:
        self.matcher.set_timeout(new.match_timeout_s)

    def on_imu(self, data: bytes) -> None:
        s = convert.imu_from_cdr(data)
        self.check_stamp('imu', s.stamp_ns)
        self._choose_form()
        self.matcher.add_primary(s.stamp_ns, s)

    def _choose_form(self) -> None:
        """PI form while an integrator topic has a publisher, else geometric (module doc)."""
        now = self.steady_ns()
        if self.form is not None and now - self._form_checked_ns < FORM_CHECK_S * 1e9:
            return
        self._form_checked_ns = now
        last = self.matcher.last_delivered_ns(RATE_INT)    # a publisher not yet discovered
        pi = (self.count_publishers(RATE_INT) + self.count_publishers(ATT_INT) > 0
              or (last is not None and now - last < FORM_CHECK_S * 1e9))
        form = 'pi' if pi else 'geometric'
        if form == self.form:
            return
        self.form = form
        self.diag.values['form'] = form
        for topic in (REFERENCE, RATE_INT, ATT_INT):
            self.matcher.set_read(topic, form == 'pi')
        self._hold_geometric_inputs(form)
        for topic in (MOMENT, APPLIED):
            self.matcher.set_read(topic, form == 'geometric')
        self._last_stamp = None
        self.l1.reset()
        self.geometric.reset()
        self.get_logger().info(
            'L1 form: ' + ('PI (integrator topics present: thesis 3.4)' if form == 'pi' else
                           'geometric (no integrator topics: control.l1_geometric on '
                           'control/moment)'))

    def _hold_geometric_inputs(self, form: str | None) -> None:
        """Subscribe the geometric form's inputs while ``form`` may need them, drop the
        others (module doc): ``arm/joint_states`` unless ``pi``; the moments unless ``pi``
        on a live clock."""
        moments = form != 'pi' or self.clock_simulated()
        for topic, held in ((MOMENT, moments), (APPLIED, moments), (JOINTS, form != 'pi')):
            inp = self._geometric_inputs[topic]
            if held and inp is None:
                self._geometric_inputs[topic] = (
                    self.geometric.subscribe() if topic == JOINTS else
                    self.subscribe(WrenchStamped, topic, self.on_wrench(topic), raw=True))
            elif not held and inp is not None:
                self.destroy_subscription(inp.created_with)
                self._geometric_inputs[topic] = None
                self.diag.watch_qos(topic, None)

    def on_wrench(self, topic: str):
        def handler(data: bytes) -> None:
            if self.form == 'pi':     # the geometric form's input: not read (module doc)
                return
            w = convert.wrench_from_cdr(data)
            self.check_stamp(topic, w.stamp_ns)
            self.matcher.add_aux(topic, w.stamp_ns, w)
        return handler

    def on_vehicle(self, topic: str):
        def handler(data: bytes) -> None:
            v = convert.vector3_from_cdr(data, limit=LIMIT[topic], name=topic)
            self.check_stamp(topic, v.stamp_ns)
            self.matcher.add_aux(topic, v.stamp_ns, v.vector)
        return handler

    def _vehicle_value(self, stamp_ns: int, topic: str, matched: dict) -> np.ndarray | None:
        if matched[topic] is not None:
            return matched[topic][1]
        held = self.matcher.buffers[topic].last_before(stamp_ns, inclusive=True)
        if held is None:
            return None
        self.diag.event(f'held.{topic}')
        return held[1]

    def on_matched(self, stamp_ns: int, imu, matched: dict, missing) -> None:
        if self.form == 'geometric':
            self._on_geometric(stamp_ns, imu, matched)
            return
        values = {t: self._vehicle_value(stamp_ns, t, matched)
                  for t in (REFERENCE, RATE_INT, ATT_INT)}
        if values[RATE_INT] is None or values[ATT_INT] is None or values[REFERENCE] is None:
            self._publish_zero(stamp_ns, values)
            return
        self.diag.warning = ''
        self.diag.values['mode'] = 'augmenting'
        gap = None if self._last_stamp is None else (stamp_ns - self._last_stamp) * 1e-9
        if gap is None or gap > self.params.max_gap_s:
            if gap is not None:
                self.diag.event('reset_gap')
            self.l1.reset()
            gap = self.vehicle.l1.adaptation_period_s
        self._last_stamp = stamp_ns
        # rows angle, rate, x_I1, x_I2; transposed: one row per axis (np.column_stack's
        # result, without its per-array Python work)
        states = np.array([quat_to_euler_zyx(imu.quaternion), imu.gyro, values[RATE_INT],
                           values[ATT_INT]]).T
        u_a = self.l1.update(states, values[REFERENCE], gap)
        self.pub.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, u_a))
        if self.pub_sigma.has_subscribers():   # σ̂ is for plots and bags: often nobody
            self.pub_sigma.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3,
                                                      self.l1.disturbance_torque_nm))

    def _on_geometric(self, stamp_ns: int, imu, matched: dict) -> None:
        moment = self._vehicle_value(stamp_ns, MOMENT, matched)
        if moment is None:
            self._publish_zero(stamp_ns, {MOMENT: None})
            return
        applied = matched[APPLIED][1] if matched[APPLIED] is not None else None
        self.diag.warning = ''
        self.diag.values['mode'] = 'augmenting'
        self.geometric.step(stamp_ns, imu, moment, applied)

    def _publish_zero(self, stamp_ns: int, values: dict) -> None:
        absent = [t for t, v in values.items() if v is None]
        why = f'no sample yet on {", ".join(absent)}: publishing zero augmentation'
        self.diag.warning = why
        self.diag.values['mode'] = 'zero'
        self.diag.event('zero_output')
        self.warn(why)
        self._last_stamp = None
        self.pub.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, convert.ZERO3))
        self.pub_sigma.publish(convert.wrench_cdr(stamp_ns, convert.ZERO3, convert.ZERO3))


main = main_for(L1Node, 'l1_node')

if __name__ == '__main__':
    main()

"""``accel_estimator_node``: body angular acceleration from the gyro and the moment (3.5.1).

Subscribes ``imu`` (Imu), ``control/moment``, ``control/feedforward_applied`` and, while
that is not live, ``control/feedforward`` (WrenchStamped, body frame); publishes
``angular_acceleration`` (AccelStamped, angular part, rad/s², ``base_link``, best-effort)
once per imu sample, stamped with that sample's stamp, from
:class:`~aerial_manipulator.estimation.angular_acceleration.AngularAccelerationFilter`.

Which moment the model prediction uses
--------------------------------------
Euler's equation needs the *total* moment on the airframe, ``u_c = u_m + τ_m`` (thesis 2.1):
the rotors' moment u_m plus the arm's reaction τ_m. ``control/moment`` is the body moment the
onboard controller commanded, augmentation included (DESIGN.md), i.e. u_m = baseline + u_ff +
u_a. The feedforward exists to cancel the arm, ``u_ff = −τ̂_m``, so the best estimate of the
arm's reaction is ``−u_ff`` and

.. math:: \\hat u_c = u_m + \\hat τ_m = \\text{control/moment} - \\text{control/feedforward}

on pitch. Adding the feedforward (instead of subtracting it) would count it twice; feeding
``control/moment`` alone closes the loop u_ff → θ̈̂ → u_ff with the gain
(arm inertia about A) / I_yy ≈ 1.7 here, which diverges (found by the in-process graph,
``sim/graph.py``, which uses the same rule). With ``moment_includes_augmentation: false``
(a vehicle reporting only its baseline moment), u_m = control/moment + u_ff and the two
feedforward terms cancel: û_c = control/moment. Without any ``control/moment`` the prediction uses zero moment (the
gyro-coupling terms only) and the PI on the gyro does the rest; this is counted.

Timing (``moment_match``): ``same`` (default) uses the ``control/moment`` stamped like the imu
sample — the firmware's moment of that tick, as the in-process graph (``sim/graph.py``) and
the Crazyflie's log blocks pair them; ``before`` uses the latest one stamped before it, the
moment that was held over the interval ending at t. With the filter's triangle hold the
first leads by half a sample and the second lags by half a sample. Either way it is paired
with the feedforward that is *inside* that moment: ``control/feedforward_applied`` stamped
like the moment, where the vehicle publishes it (``sim_node`` does: the radio delays the
feedforward by a tick or two, and subtracting a different one than the firmware added
re-opens the u_ff → θ̈̂ → u_ff loop, which then diverges under the payload scenario); else
the latest ``control/feedforward`` stamped before that moment — the answer to an earlier
tick. What is used is waited for (:mod:`.matching`) so lockstep runs stay deterministic,
except ``control/feedforward`` on a live clock: it is the graph's own answer to an earlier
tick, matched from what has arrived, never waited for (the matcher's ``answers``);
``control/feedforward`` is not waited for while ``control/feedforward_applied`` has a
publisher (it is not used then, and waiting would tie the estimate of tick k to the graph's
answer to tick k−1: at 500 Hz on the wall clock one slow round trip then delays every tick
after it — ``bench_graph`` measured 22 ms median imu→feedforward with the wait, most
of it feedforward_node giving up on ``angular_acceleration``), nor subscribed to: the node
looks every :data:`FOLLOW_PERIOD_S` whether ``control/feedforward_applied`` is live (a
publisher, and a sample within :data:`APPLIED_LIVE_S`) and holds a ``control/feedforward``
subscription only while it is not (``value.feedforward_from`` on ``/diagnostics`` says
which it reads). Each of its samples woke this process for nothing and gave
feedforward_node a second reader to publish its answer to; dropping it took imu → ``control/feedforward`` from 1.05 / 1.15 / 1.05 to 1.01 / 0.95 /
0.93 ms median across processes (``bench_graph``'s 500 Hz run, 15 s, interleaved runs on
a quiet host) and the lockstep factor from 1.37 / 1.39 / 1.48 to 1.51 / 1.50 / 1.48.
Without a ``control/feedforward_applied`` sample stamped like the moment (its wait timed
out) the latest ``control/feedforward`` before it is used where subscribed, else the latest
applied one at most ``HELD_APPLIED_S`` older, else the moment alone
(``event.no_feedforward``: the arm is then counted twice): the rule is
:func:`~aerial_manipulator.estimation.angular_acceleration.total_moment`, which
``bag rerun`` applies too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import AccelStamped, WrenchStamped
from sensor_msgs.msg import Imu

from aerial_manipulator.estimation.angular_acceleration import (AngularAccelerationFilter,
                                                                total_moment)
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import SENSOR_QOS, GraphNode, main_for
from aerial_manipulator.runtime.matching import Need, StampBuffer, StampMatcher
from aerial_manipulator.runtime.params import NodeParams, param

MOMENT, FEEDFORWARD = 'control/moment', 'control/feedforward'
APPLIED = 'control/feedforward_applied'
#: How often the node checks whether ``control/feedforward_applied`` is live, s.
FOLLOW_PERIOD_S = 0.5
#: ``control/feedforward_applied`` is live while it has a publisher and delivered a sample
#: within this long, s.
APPLIED_LIVE_S = 1.0


@dataclass(frozen=True)
class AccelEstimatorParams(NodeParams):
    moment_includes_augmentation: bool = param(
        True, 'control/moment already contains feedforward + L1 (DESIGN.md: true).')
    moment_match: str = param('same', 'Which control/moment goes with imu sample t: the one '
                              'stamped t (same) or the latest before t (before).',
                              choices=('same', 'before'), read_only=True)
    match_timeout_s: float = param(
        0.02, 'Longest wall-clock wait for control/moment and control/feedforward, s.',
        lo=0.0, hi=1.0)
    max_gap_s: float = param(0.5, 'A longer gap between imu samples restarts the filter, s.',
                             lo=0.001, hi=1.0)


class AccelEstimatorNode(GraphNode):
    """Thin adapter over AngularAccelerationFilter (see module docstring)."""

    PARAMS = AccelEstimatorParams

    def __init__(self, *, context=None, name: str = 'accel_estimator_node', **kw) -> None:
        super().__init__(name, context=context, **kw)
        self.filter = AngularAccelerationFilter.from_config(self.vehicle)
        self._last_stamp: int | None = None
        self.pub = self.create_publisher(AccelStamped, 'angular_acceleration', SENSOR_QOS)
        need = Need.SAME if self.params.moment_match == 'same' else Need.BEFORE
        self.matcher = StampMatcher(self, {MOMENT: need, FEEDFORWARD: Need.BEFORE,
                                           APPLIED: need},
                                    self.on_matched, timeout_s=self.params.match_timeout_s,
                                    substitutes={FEEDFORWARD: APPLIED},
                                    answers=(FEEDFORWARD,))
        self.subscribe(Imu, 'imu', self.on_imu, nominal_rate_hz=1000.0, stale_after_s=0.1,
                       raw=True)
        for topic in (MOMENT, APPLIED):
            self.subscribe(WrenchStamped, topic, self.on_aux(topic), raw=True)
        self._ff_input = None
        self._follow_applied()
        self.steady_timer(FOLLOW_PERIOD_S, self._follow_applied)

    def _follow_applied(self) -> None:
        """Subscribe ``control/feedforward`` only while ``control/feedforward_applied`` is
        not live (:data:`APPLIED_LIVE_S`; checked every :data:`FOLLOW_PERIOD_S`): it is not
        used then, and its every sample woke this process and cost the feedforward node one
        more reader to publish to, on the graph's answer path (module doc). Not subscribed,
        it is not waited for either."""
        last = self.matcher.last_delivered_ns(APPLIED)
        live = (last is not None and self.steady_ns() - last <= APPLIED_LIVE_S * 1e9
                and self.count_publishers(self.resolve_topic_name(APPLIED)) > 0)
        if live and self._ff_input is not None:
            self.destroy_subscription(self._ff_input.created_with)
            self._ff_input = None
            self.diag.watch_qos(FEEDFORWARD, None)
            self.matcher.set_read(FEEDFORWARD, False)
            # a sample taken in the executor pass that ran this may still land; unused
            self.matcher.buffers[FEEDFORWARD] = StampBuffer()
        elif not live and self._ff_input is None:
            self._ff_input = self.subscribe(WrenchStamped, FEEDFORWARD,
                                            self.on_aux(FEEDFORWARD), raw=True)
            self.matcher.set_read(FEEDFORWARD, True)
        self.diag.values['feedforward_from'] = APPLIED if live else FEEDFORWARD

    def on_params_changed(self, new: AccelEstimatorParams) -> None:
        self.matcher.set_timeout(new.match_timeout_s)

    def on_imu(self, data: bytes) -> None:
        s = convert.imu_from_cdr(data)
        self.check_stamp('imu', s.stamp_ns)
        self.matcher.add_primary(s.stamp_ns, s.gyro)

    def on_aux(self, topic: str):
        def handler(data: bytes) -> None:
            w = convert.wrench_from_cdr(data)
            self.check_stamp(topic, w.stamp_ns)
            self.matcher.add_aux(topic, w.stamp_ns, w.torque)
        return handler

    def total_moment(self, matched: dict) -> np.ndarray:
        """û_c (3,), N·m, body frame, from the matched moment and feedforward."""
        m = matched[MOMENT]
        if m is None:
            self.diag.event('no_moment')
            return np.zeros(3)
        if not self.params.moment_includes_augmentation:
            return m[1]
        buffers = self.matcher.buffers
        applied = buffers[APPLIED].exact(m[0])
        ff = held = None
        if applied is None:
            if self._ff_input is not None:
                ff = buffers[FEEDFORWARD].last_before(m[0])
            held = buffers[APPLIED].last_before(m[0])
        total, which = total_moment(m[1], applied=applied,
                                    feedforward=None if ff is None else ff[1],
                                    held_applied=None if held is None
                                    else ((m[0] - held[0]) * 1e-9, held[1]))
        if which == 'none':
            self.diag.event('no_feedforward')
        return total

    def on_matched(self, stamp_ns: int, gyro: np.ndarray, matched: dict, missing) -> None:
        moment = self.total_moment(matched)
        if self._last_stamp is None or (stamp_ns - self._last_stamp) * 1e-9 > self.params.max_gap_s:
            if self._last_stamp is not None:
                self.diag.event('reset_gap')
            self.filter.reset(gyro)
            est = np.zeros(3)
        else:
            est = self.filter.update(gyro, moment, (stamp_ns - self._last_stamp) * 1e-9)
        self._last_stamp = stamp_ns
        self.pub.publish(convert.angular_accel_cdr(stamp_ns, est))


main = main_for(AccelEstimatorNode, 'accel_estimator_node')

if __name__ == '__main__':
    main()

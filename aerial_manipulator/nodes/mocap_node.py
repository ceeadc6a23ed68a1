"""``mocap_node``: Vicon pose → checked, filtered ``odom`` (nav_msgs/Odometry).

Subscribes ``mocap/pose`` (PoseStamped in ``world_frame_id``, default ``world``, best-effort:
another mocap driver's frame, e.g. ``mocap``, is taken as the world frame); publishes ``odom`` at the
input rate (best-effort, a sensor stream): pose in ``world`` (position from the
constant-velocity Kalman filter of :mod:`aerial_manipulator.estimation.mocap`, attitude the
normalised Vicon quaternion), twist in ``base_link`` (linear velocity rotated into the body;
angular velocity is not estimated here: zero with variance 1e6, as REP-105 consumers expect
for an unknown field). Covariances (6×6, x y z rot-x rot-y rot-z) come from the filter.

During a dropout (no pose for ``stale_after_s`` of node-clock time since the last one
arrived) a node-clock timer at ``stale_rate_hz`` publishes the held pose with the covariance
grown to the time elapsed, stamped last pose stamp + elapsed time (so the stamps stay in the
source's clock domain and increasing), so consumers see the stream go stale instead of
silently stopping; ``/diagnostics`` warns.

``odom`` stamps only increase. A held pose is stamped ahead of the last measurement by the
node-clock time since it arrived; when delivery stalled rather than the Vicon (the poses
were sent, then arrive late in a burst), the late poses carry stamps *before* the held
odom already published. Each still updates the filter, but its odom is not published
(``event.odom_behind_held``): a consumer's stamp check would reject it as going backwards.
Publishing resumes with the first pose stamped after the last odom.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from aerial_manipulator.estimation.mocap import MocapFilter, MocapFilterParams, MocapRejection
from aerial_manipulator.runtime import convert
from aerial_manipulator.runtime.common import SENSOR_QOS, GraphNode, main_for
from aerial_manipulator.runtime.params import NodeParams, param

UNKNOWN_VAR = 1.0e6
NOMINAL_RATE_HZ = 240.0


@dataclass(frozen=True)
class MocapNodeParams(NodeParams):
    position_noise_m: float = param(5.0e-4, 'σ of one mocap position sample, m.',
                                    lo=1.0e-6, hi=0.1)
    orientation_noise_rad: float = param(5.0e-3, 'σ of one mocap attitude sample, rad.',
                                         lo=1.0e-6, hi=0.5)
    accel_noise_density: float = param(
        0.1, 'White-acceleration spectral density q of the constant-velocity model, m²/s³.',
        lo=1.0e-4, hi=1.0e3)
    quaternion_tolerance: float = param(
        0.05, 'Quaternion norm within this of 1 is normalised, further off rejected.',
        lo=1.0e-6, hi=0.5)
    max_speed_m_s: float = param(10.0, 'Implied speed above this marks an outlier, m/s.',
                                 lo=0.1, hi=100.0)
    max_rate_rad_s: float = param(40.0, 'Implied rotation rate above this: outlier, rad/s.',
                                  lo=1.0, hi=1000.0)
    stale_after_s: float = param(0.1, 'No pose for this long: odom flagged stale, s.',
                                 lo=0.005, hi=10.0)
    reset_after_s: float = param(1.0, 'No pose for this long: filter restarts, s.',
                                 lo=0.01, hi=60.0)
    stale_rate_hz: float = param(10.0, 'Rate of held-pose odom during a dropout, Hz.',
                                 lo=0.1, hi=1000.0)
    world_frame_id: str = param(
        'world', 'header.frame_id of mocap/pose taken as the world frame (e.g. mocap for '
        'motion_capture_tracking); odom is published in world.', read_only=True)

    def check(self) -> str | None:
        if self.reset_after_s < self.stale_after_s:
            return (f'reset_after_s ({self.reset_after_s}) must be >= stale_after_s '
                    f'({self.stale_after_s})')
        return None

    def filter_params(self) -> MocapFilterParams:
        return MocapFilterParams(
            position_noise_m=self.position_noise_m,
            orientation_noise_rad=self.orientation_noise_rad,
            accel_noise_density_m2_s3=self.accel_noise_density,
            quaternion_tolerance=self.quaternion_tolerance, max_speed_m_s=self.max_speed_m_s,
            max_rate_rad_s=self.max_rate_rad_s, stale_after_s=self.stale_after_s,
            reset_after_s=self.reset_after_s)


class MocapNode(GraphNode):
    """Checks, filters and republishes the mocap pose (see module docstring)."""

    PARAMS = MocapNodeParams

    def __init__(self, *, context=None, name: str = 'mocap_node', **kw) -> None:
        super().__init__(name, context=context, **kw)
        self.filter = MocapFilter(self.params.filter_params())
        self.pub = self.create_publisher(Odometry, 'odom', SENSOR_QOS)
        self.subscribe(PoseStamped, 'mocap/pose', self.on_pose, nominal_rate_hz=NOMINAL_RATE_HZ,
                       stale_after_s=self.params.stale_after_s, raw=True)
        self._arrival: tuple[int, int] | None = None    # (stamp, node-clock arrival), ns
        self._last_out_ns = 0                             # stamp of the last odom published
        self._stale_timer = self.create_timer(1.0 / self.params.stale_rate_hz, self.on_stale_tick)

    def on_params_changed(self, new: MocapNodeParams) -> None:
        self.filter.params = new.filter_params()
        self._stale_timer.timer_period_ns = int(1e9 / new.stale_rate_hz)
        self._stale_timer.reset()

    def on_pose(self, data: bytes) -> None:
        pose = convert.pose_from_cdr(data, frame=self.params.world_frame_id,
                                     quat_tolerance=self.params.quaternion_tolerance)
        self.check_stamp('mocap/pose', pose.stamp_ns)
        est = self.filter.update(pose.stamp_ns * 1e-9, pose.position, pose.quaternion)
        if isinstance(est, MocapRejection):
            raise convert.RejectedMessage(est.reason, est.detail)
        self.diag.warning = ''
        self._arrival = (pose.stamp_ns, self.now_ns())
        self.publish(pose.stamp_ns, est)

    def on_stale_tick(self) -> None:
        if self._arrival is None:
            return
        stamp = self._arrival[0] + max(0, self.now_ns() - self._arrival[1])
        est = self.filter.predict(stamp * 1e-9)
        if est is None or not est.stale:
            return
        self.diag.warning = f'mocap stale for {est.age_s:.2f} s'
        self.diag.event('stale_odom')
        self.warn(f'mocap/pose: no pose for {est.age_s:.2f} s, publishing held pose')
        self.publish(stamp, est)

    def publish(self, stamp_ns: int, est) -> None:
        if stamp_ns <= self._last_out_ns:      # behind a held pose already sent (see doc)
            self.diag.event('odom_behind_held')
            return
        self._last_out_ns = stamp_ns
        if not self.pub.has_subscribers():
            return
        pose_cov = np.diag([est.position_var] * 3 + [est.orientation_var] * 3)
        # The velocity covariance is isotropic (one 2×2 P for all axes), hence the same in
        # the body frame.
        twist_cov = np.diag([est.velocity_var] * 3 + [UNKNOWN_VAR] * 3)
        self.pub.publish(convert.odometry_from_world(
            stamp_ns, est.position, est.quaternion, est.velocity, np.zeros(3),
            pose_covariance=pose_cov, twist_covariance=twist_cov))


main = main_for(MocapNode, 'mocap_node')

if __name__ == '__main__':
    main()

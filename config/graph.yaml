# Parameters of the ground-side nodes (mocap_node, accel_estimator_node, feedforward_node,
# l1_node), their defaults, loadable by any of them or by `composed`:
#   mocap_node --ros-args -r __ns:=/cf1 --params-file config/graph.yaml
# Each section applies to one node in any namespace (`/**/name`); a key a node does not
# declare makes it refuse to start, so keep each key in its node's section.
# Every node also takes `vehicle_config` (path of the vehicle build; empty = the package's
# config/vehicle.yaml) and `use_sim_time`. Units in the names; ranges in the node modules.
/**/mocap_node:
  ros__parameters:
    diagnostics_period_s: 1.0
    max_future_stamp_s: 0.5
    log_throttle_s: 2.0
    position_noise_m: 0.0005          # σ of one Vicon position sample
    orientation_noise_rad: 0.005
    accel_noise_density: 0.1          # q of the constant-velocity Kalman filter, m²/s³
    quaternion_tolerance: 0.05        # normalise within, reject beyond
    max_speed_m_s: 10.0               # implied speed above: outlier
    max_rate_rad_s: 40.0
    stale_after_s: 0.1
    reset_after_s: 1.0
    stale_rate_hz: 10.0

/**/accel_estimator_node:
  ros__parameters:
    diagnostics_period_s: 1.0
    max_future_stamp_s: 0.5
    log_throttle_s: 2.0
    moment_includes_augmentation: true
    moment_match: same                # control/moment stamped like the imu sample
    match_timeout_s: 0.02
    max_gap_s: 0.5

/**/feedforward_node:
  ros__parameters:
    diagnostics_period_s: 1.0
    max_future_stamp_s: 0.5
    log_throttle_s: 2.0
    # mode and payload_mass default to vehicle.yaml (feedforward.mode,
    # manipulator.modelled_payload_kg); set them here to override.
    accel_timeout_s: 0.02
    max_gap_s: 0.5

/**/l1_node:
  ros__parameters:
    diagnostics_period_s: 1.0
    max_future_stamp_s: 0.5
    log_throttle_s: 2.0
    matched_only: false
    match_timeout_s: 0.02
    max_gap_s: 0.5

# The simulated world around the vehicle of vehicle.yaml: physics, servo realisation, firmware
# choices, sensors and the radio link. Read by aerial_manipulator.sim.config.load_sim_config().
# SI units throughout (m, s, kg, rad, N, N·m). Simulation-only choices live here; the vehicle
# (masses, gains) lives in vehicle.yaml. Every value is an ASSUMPTION unless marked [thesis].
schema_version: 1

physics:
  timestep_s: 0.001                # 1 kHz physics
  # MuJoCo integrator: Euler | implicitfast | implicit | RK4. Chosen by the accuracy test
  # (sim/accuracy.py, docs/performance_sim.md): the fastest whose chapter-5 metrics stay
  # within tolerance of a 0.25 ms RK4 reference.
  integrator: implicitfast
  gravity_m_s2: 9.80665
  ground_plane: true               # landed start on a plane at z = 0
  # Extra shift of the arm's base A from the airframe's centre of mass, added to
  # manipulator.base_offset_m: lets tests move A away from where the thesis' model puts it.
  extra_base_offset_m: {x: 0.0, z: 0.0}
  # Landing-gear height: the airframe's centre sits this far above the ground when landed.
  landing_gear_height_m: 0.05

servo:
  # The physical joints follow the servo model's own trajectory (thesis 2.2.1) through a
  # stiff, torque-limited PD (limit: vehicle servo.torque_limit_nm). omega_n of link 1
  # about A: sqrt(k / I_A) with I_A ~ 2.2e-4 kg m^2 -> ~ 95 rad/s at k = 2.0.
  stiffness_nm_per_rad: 2.0
  damping_nm_s_per_rad: 0.03
  joint_damping_nm_s_per_rad: 1.0e-5   # gear friction, always present

firmware:
  controller: pi                   # pi (PIBaseline + PositionPI) | geometric
  setpoint_timeout_s: 0.5          # Crazyflie supervisor: no setpoint -> level
  motors_off_timeout_s: 2.0        # no setpoint -> motors off
  augmentation_timeout_s: 0.1      # each augmentation source (ff, l1) drops to zero
  arm_command_timeout_s: 3600.0    # servos hold the last command (effectively no timeout)
  level_descent_rate_m_s: 0.3      # while levelled: slow descent (thrust ~ hover)
  # Onboard attitude estimate: Mahony complementary filter on gyro + accelerometer (the
  # Crazyflie's sensfusion6 defaults are Kp 0.4, Ki 0.001). With Vicon attitude aiding on,
  # the accelerometer term is off: at Kp 0.4 against the aiding gain 10 it still biased a 5 deg
  # hover tilt by 0.2 deg (the thrust-direction problem below).
  mahony_kp_1_s: 0.0
  mahony_ki_1_s2: 0.0
  # Vicon attitude aiding of that filter, 1/s (0 = accelerometer only, as the thesis flew):
  # the accelerometer of a multirotor sees the thrust direction, not gravity, so alone it
  # believes a tilted, accelerating vehicle level (see sim/onboard.py).
  mocap_attitude_gain_1_s: 10.0
  # Onboard position/velocity: per-axis constant-velocity Kalman filter driven by the
  # accelerometer (rotated to world) and corrected by the received mocap positions.
  kalman_accel_noise_m_s2: 2.0
  kalman_position_noise_m: 0.002

imu:
  rate_hz: 1000.0
  gyro_noise_density_rad_s_sqrt_hz: 1.0e-4   # BMI088 class: 0.014 deg/s/sqrt(Hz)
  # Biases: residuals after the firmware's start-up calibration (see sim/onboard.py).
  gyro_bias_rad_s: [2.0e-4, -1.0e-4, 1.5e-4]
  accel_noise_density_m_s2_sqrt_hz: 1.6e-3   # 160 ug/sqrt(Hz)
  accel_bias_m_s2: [0.005, -0.004, 0.02]

mocap:
  rate_hz: 240.0                   # [thesis] Vicon T40 at 240 Hz
  position_noise_m: 0.0002
  attitude_noise_rad: 0.002
  latency_s: 0.008                 # camera + processing + network
  # Dropout windows: no poses during [start, start + duration), s of sim time.
  dropout_starts_s: []
  dropout_durations_s: []

radio:
  latency_s: 0.004                 # setpoints / augmentation in, logs out (one way)
  log_rate_hz: 100.0               # Crazyflie log blocks (>= 10 ms period)

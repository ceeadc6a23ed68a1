# The vehicle build, described once: airframe, rotors, arm, servos and the onboard tune.
# Read by aerial_manipulator.vehicle_config.load_vehicle_config(); every node, tool and the
# simulator take their physical numbers from here. SI units throughout (m, s, kg, rad, N, N·m).
#
# Numbers from the thesis (ch. 4) are marked [thesis]; every other value is an ASSUMPTION
# with its reasoning beside it, chosen to be consistent with those figures.
schema_version: 1

quadrotor:
  # [thesis] T/W > 7 before the manipulator with > 1.6 kg total thrust  =>  mass < 0.23 kg.
  # ASSUMPTION 0.220 kg: 2 mm carbon frame ~45 g, 4x MT-1306 ~46 g, 4 ESC + CF 2.0 + Bigquad
  # deck ~40 g, 3S 800 mAh pack ~68 g, props/wiring ~21 g. Gives T/W = 7.5 (see max thrust).
  mass_kg: 0.220
  # ASSUMPTION: motors+props (4 x 15 g) at 0.09 m from the centre on the diagonals,
  # plus ~0.3e-4 for the board/battery stack. I_xz from the arm mount sitting below centre.
  inertia_kg_m2: {xx: 2.7e-4, yy: 2.7e-4, zz: 5.2e-4, xz: 1.5e-6}
  # ASSUMPTION: centre to motor axis for 5x3 props (127 mm) on a ~180 mm diagonal frame.
  arm_length_m: 0.09
  # Motor command u_i is the squared rotor speed (rad/s)^2: thrust_i = k_F u_i,
  # drag torque_i = k_Q u_i (thesis 2.1.4).
  # [thesis] max total thrust > 1.6 kg: ASSUMPTION 4.05 N per rotor (1.65 kgf total) at
  # 2800 rad/s (MT-1306 3100 KV on 3S, loaded) => k_F = 4.05 / 2800^2.
  thrust_coefficient_n_per_rad2_s2: 5.166e-7
  # ASSUMPTION: k_Q / k_F = 8.5 mm, typical of 5-inch 3-blade props.
  torque_coefficient_nm_per_rad2_s2: 4.39e-9
  rotor_speed_min_rad_s: 0.0
  rotor_speed_max_rad_s: 2800.0
  # ASSUMPTION: first-order lag of a small brushless motor with a 5-inch prop.
  motor_time_constant_s: 0.025
  battery:
    capacity_mah: 800.0        # [thesis]
    cells: 3                   # [thesis] 3S, 11.1 V nominal
    nominal_voltage_v: 11.1    # [thesis]
    # ASSUMPTION: usable fraction before the low-voltage cut-off.
    usable_fraction: 0.8

manipulator:
  # Both servos sit on the airframe at the first joint A (the thesis' counterbalanced design);
  # link 2 is cable-driven, so both joint angles are globally defined (from the vertical).
  # ASSUMPTION: two 9 g micro servos, lumped into the airframe at A.
  servo_mass_kg: 0.018
  # ASSUMPTION: A sits at the airframe's centre of mass, as the thesis' model assumes.
  # The simulator can move it (sim config) to test against physics the model did not write.
  base_offset_m: {x: 0.0, z: 0.0}
  link1:
    length_m: 0.12             # l_a, A to B. ASSUMPTION (workspace ~ one rotor diameter).
    com_distance_m: 0.055      # l_1, from A. ASSUMPTION (truss, heavier near the hub).
    mass_kg: 0.016             # m_1. ASSUMPTION (printed open-truss link with cable).
    inertia_com_kg_m2: 1.92e-5 # J_1 about link 1's own centre of mass: m l_a^2 / 12.
  link2:
    length_m: 0.10             # l_b, B to the end effector. ASSUMPTION.
    com_distance_m: 0.045      # l_2, from B. ASSUMPTION.
    mass_kg: 0.010             # m_2, incl. end effector. ASSUMPTION.
    inertia_com_kg_m2: 8.3e-6  # J_2 about link 2's own centre of mass: m l_b^2 / 12.
  # Body-relative servo limits (rad). Angle 0 hangs straight down; positive about +y_B.
  joint1_limits_rad: [-1.745, 1.745]   # ASSUMPTION: +-100 deg servo travel.
  joint2_limits_rad: [-1.745, 1.745]   # ASSUMPTION: +-100 deg servo travel.
  # ASSUMPTION: the links cannot fold closer than 45 deg: |beta - alpha| <= 135 deg.
  relative_limit_rad: 2.356
  # Payload the controllers know about (the "modelled" payload), kg.
  modelled_payload_kg: 0.0

servo:
  # Servo law of thesis 2.2.1: acc = sat(-k_vis rate + sat(k_p (cmd - angle), T_c), T_a).
  # ASSUMPTION: a fast digital micro servo, omega_n = 20 rad/s, zeta = 0.7,
  # top speed T_c / k_vis = 8.9 rad/s (about 0.12 s per 60 deg).
  k_vis_1_s: 28.0
  k_p_1_s2: 400.0
  control_saturation_rad_s2: 250.0   # T_c
  torque_saturation_rad_s2: 300.0    # T_a
  # ASSUMPTION: stall torque of a metal-gear micro servo, ~2 kg·cm.
  torque_limit_nm: 0.2

estimator:
  # Complementary angular-acceleration filter (thesis 3.5.1): s^2 + K_P s + K_I.
  # ASSUMPTION: omega_n = 20 rad/s, zeta = 1.
  k_p_1_s: 40.0
  k_i_1_s2: 400.0

feedforward:
  mode: full          # off | static | full

baseline_pi:
  # Thesis eq. 3.1 per axis [roll, pitch, yaw]; the Crazyflie's PID cascade, both at 500 Hz.
  # ASSUMPTION, retuned for this vehicle (thesis 4.1.5 says the CF tune was retuned). Design
  # basis (computed from this file: python -m aerial_manipulator.control.sizing):
  # * inertia: the servos hold the arm rigid, so the loops move the WHOLE vehicle about its
  #   CoM (model.vehicle_inertia): 5.94e-4 kg m^2 on roll/pitch with the arm hanging
  #   (2.2x the airframe's 2.7e-4); yaw 5.2e-4 (the hanging arm adds nothing about z).
  # * rate P k_p1 = J * 20 rad/s and rate I k_i1 = k_p1 * 3.7 rad/s on that J; attitude P/I
  #   unchanged (they are ratios), so A_m on J is the old one: -8.2+-5.9j, -2.3, -1.2.
  # * margins, loop broken at the plant input with the 25 ms motor lag and 2 ms delay:
  #   pitch crossover 18.8 rad/s, PM 38 deg, delay margin 35 ms; roll with the arm reaching
  #   (J = 2.7e-4) 34 rad/s, 32 deg, 16 ms; pitch with an unmodelled 25 g payload
  #   (1.6e-3) 8.6 rad/s, 24 deg, 50 ms (the old tune had 0 deg there: lost control).
  rate_hz: 500.0
  k_p1: [0.01188, 0.01188, 0.0104]  # rate P, N·m/(rad/s)
  k_i1: [0.044, 0.044, 0.03]        # rate I, N·m/rad
  k_p2: [4.5, 4.5, 3.0]           # attitude P, 1/s
  k_i2: [4.0, 4.0, 1.0]           # attitude I, 1/s^2
  k_d: [0.0, 0.0, 0.0]            # q_c = ... + k_D q exactly as eq. 3.1 prints, dimensionless
  # Anti-windup: clamping of the integrator states x_I1 (rad) and x_I2 (rad·s). The steady
  # moment they can hold, k_i1*L1 + k_p1*k_i2*L2, is sized (control.sizing.rate_integral_limit)
  # at 1.5x the worst static moment, the arm + the thesis' 25 g payload reaching horizontally
  # (0.0787 N·m): 0.101 + 0.017 = 0.118 N·m on pitch; roll the same by symmetry; yaw has no
  # arm moment. L2 = 20 deg·s as the Crazyflie's attitude iLimit.
  rate_integral_limit: [2.3, 2.3, 2.0]
  attitude_integral_limit: [0.35, 0.35, 0.35]

position_pi:
  # 100 Hz position loop above the PI baseline: world-frame PID on position -> desired
  # acceleration -> tilt (yaw-rotated, limited) + collective thrust / cos(tilt).
  # ASSUMPTION: x/y omega_n ~ 1.7-2 rad/s, damping ~0.9-1, about 4x below the
  # attitude loop (7.7 rad/s) so the cascade separates. z is not behind the attitude loop
  # (thrust through the 25 ms motor lag only): omega_n 4 rad/s, damping 0.9 (k_p 16, k_d 7.2),
  # k_i 4 (integrator pole 0.29 1/s); crossover 7.3 rad/s, PM 56 deg, delay margin 134 ms
  # with 15 ms of mocap + loop delay (control.sizing). An unmodelled 25 g then sags it
  # dm g / (m k_p) = 5.8 cm before the integrator acts (k_p 4 gave 23 cm: the thesis'
  # pick-up left the 0.15 m bound). The integrand is the error clipped to +-0.1 m (no wind-up
  # on steps); the clamp gives z an authority of k_i*limit = 1.5 m/s^2, enough to carry an
  # unknown payload up to ~15 % of the vehicle's weight (~40 g).
  rate_hz: 100.0
  k_p_1_s2: [3.0, 3.0, 16.0]
  k_i_1_s3: [0.3, 0.3, 4.0]
  k_d_1_s: [3.0, 3.0, 7.2]
  tilt_limit_rad: 0.5
  integral_limit_m_s: [0.5, 0.5, 0.375]

geometric:
  # Lee et al. SE(3) controller (thesis 3.2.2) as the Crazyflie's controller_lee.
  # Scaling: the CF's K_R 0.0055 N·m/rad, K_Omega 0.0013 N·m·s/rad for I ~ 1.66e-5 kg m^2 are
  # K_R/I = 331 1/s^2, K_Omega/I = 78 1/s; that ~50 rad/s loop leaves ~28 deg phase margin
  # with this vehicle's 25 ms motor lag. Design inertia: the WHOLE vehicle with the arm held
  # rigid (model.vehicle_inertia, 5.94e-4 on roll/pitch with the arm hanging, 2.2x the
  # airframe). Loop (K_R + K_Omega s) / (J s^2 (tau s + 1)) with a 2 ms delay:
  # * roll K_R/J = 120, K_Omega/J = 25 (crossover 22 rad/s, PM 46 deg, delay margin 36 ms;
  #   with the arm reaching roll J drops to 2.7e-4: 39 rad/s, 34 deg, 15 ms);
  # * pitch (J does not change as a straight arm swings) K_R/J = 218, K_Omega/J = 45.5:
  #   35 rad/s, PM 37 deg, delay margin 19 ms (with a 25 g payload, 1.6e-3: 16 rad/s, 50 deg).
  #   The stiffer pitch loop is what keeps the full compensation's position error small
  #   against the feedforward's residual (it arrives over the radio: 100 Hz logs + 4 ms
  #   each way);
  # * yaw K_R/I = 60, K_Omega/I = 15 on I_zz = 5.2e-4 (the hanging arm adds nothing).
  # Position gains scale with mass (0.264 kg total): x/y omega 1.8 rad/s, zeta 0.9
  # (K_x = m 1.8^2, K_v = m 2 0.9 1.8), ~19x below the pitch loop; z omega 2.5 rad/s.
  # CALIBRATED to thesis 5.2 (docs/thesis_ch5.md): with no integral term the arm's static
  # moment tau leaves the position offset e = g tau / ((K_R/J) J omega^2); "with the
  # manipulator fully extended ... the translation exceeds 0.5 m" needs omega <~ 2 with this
  # arm (omega 3 gave 0.24 m, 2 gave 0.50, 1.8 gives 0.61). The Crazyflie's controller_lee
  # default is omega 2.6 (Kpos_P 7 /s^2). A modelled payload rescales K_x, K_v by mass and
  # K_R by inertia, K_Omega kept (control.sizing.modelled_payload_scale): with 25 g the
  # pitch loop has crossover 18.6 rad/s, PM 28 deg, delay margin 26 ms.
  rate_hz: 500.0
  k_x_n_per_m: [0.855, 0.855, 1.65]
  k_v_n_s_per_m: [0.855, 0.855, 1.19]
  k_r_nm_per_rad: [0.0713, 0.1296, 0.0312]
  k_omega_nm_s_per_rad: [0.01485, 0.027, 0.0078]

l1:
  # L1 augmentation (thesis 3.4) on the axes listed; pitch as in the thesis.
  # J_0 (control.l1.L1Augmentation.from_config): the whole vehicle, arm hanging, at the
  # geometric centre of the range it must cover — no payload (5.94e-4) to the thesis' 25 g
  # (1.61e-3): J_0 = 9.76e-4 kg m^2 on pitch, off by 1.65x either way.
  axes: [pitch]
  adaptation_period_s: 0.002       # T_s = the 500 Hz attitude loop the augmentation enters
  # omega, n of C(s) = (omega / (s + omega))^n; n >= 2 for a strictly proper C*H1^-1*H2.
  # Chosen against what the L1 model leaves out — the 25 ms motor lag, the inertia range and
  # the in-vehicle graph's ~2 ms latency — with control.l1_margins (loop broken at u_a, exact
  # ZOH at T_s, 2 ms delay): delay margin 11.8 ms (PM 20 deg, crossover 29 rad/s) with no
  # payload, 30 ms with 10 g, 32 ms with 25 g. Higher omega cuts the pick-up error further but
  # thins the no-payload margin (omega 60: 7.7 ms); n = 4 at omega 50 gives 17 ms but 12 %
  # more RMS error on the pick-up. Over the radio (off-board graph: 4 ms each way + 100 Hz
  # logs, ~13 ms) the no-payload margin is not enough: there use omega 30, n 4 (222 ms no
  # payload, 27 ms with 25 g).
  filter_bandwidth_rad_s: 50.0
  filter_order: 3
  # Clamp on sigma_hat_1 (N·m, ~2.5x the arm + a 25 g payload at full reach); each
  # sigma_hat_2 entry is clamped at sigma_limit / (J0 * omega) (control.l1 module doc).
  sigma_limit_nm: 0.2

servo_pwm:
  # The two arm servos on the deck's PWM pins (firmware/, docs/firmware.md): 50 Hz frames,
  # pulse = centre + gain * angle (1 us steps). ASSUMPTION: a micro servo with +-100 deg
  # over 1000..2000 us, mounted so that a longer pulse swings the link backward (+y_B).
  centre_us: [1500.0, 1500.0]
  gain_us_per_rad: [286.5, 286.5]
  min_us: 900.0
  max_us: 2100.0

l1_geometric:
  # L1 augmentation of the geometric controller (control.l1_geometric: predictor on the body
  # rates, matched sigma in the three moment channels, C(s) = omega / (s + omega)).
  axes: [roll, pitch, yaw]
  adaptation_period_s: 0.002       # T_s: the 500 Hz grid of the vehicle's samples
  predictor_pole_1_s: 40.0         # a_s of A_s = -a_s I
  filter_bandwidth_rad_s: 20.0     # omega of C(s); 1.5 omega T_s <= 30 deg is checked
  sigma_limit_nm: 0.2              # clamp on each sigma_hat component, N·m

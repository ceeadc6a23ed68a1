/*
 * am_sim_loop.h - host library only: the simulated vehicle's 1 kHz loop, compiled.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * The same loop as aerial_manipulator.sim.simulator.Simulator.step flying the C law
 * (firmware_impl c): per physics step the radio uplink delivery, the Vicon poses due, the IMU
 * sample (MuJoCo gyro/accelerometer + bias + pre-drawn noise), the onboard estimator (Mahony
 * + CV Kalman, double as in sim/onboard.py), the supervisor and the law of am_control.c at
 * 500 Hz (float32, the cf2 build's sources), the motor lag, the servo law (thesis 2.2.1), the
 * log samples into the radio downlink, mj_step and the Vicon capture. Python reads the outputs
 * (IMU samples, delivered poses, delivered logs) from buffers after each call.
 *
 * Every double expression keeps the operand order of the Python it mirrors, and the build
 * uses -ffp-contract=off, so the loop reproduces the Python one to the last bit wherever both
 * call the same libm and MuJoCo functions.
 *
 * Mirrored field for field by aerial_manipulator.sim.compiled (checked with am_sim_abi).
 */
#ifndef AM_SIM_LOOP_H
#define AM_SIM_LOOP_H

#include <stdint.h>

#include <mujoco/mujoco.h>

#include "am_control.h"
#include "am_rx.h"

#define AM_SIM_WINDOWS 16     /* Vicon dropout windows */
#define AM_SIM_UPLINK 1024    /* commands in flight on the uplink */
#define AM_SIM_QUEUE 64       /* poses / logs in flight */
#define AM_SIM_TEL 40         /* doubles per log row (see am_sim_telemetry) */
#define AM_SIM_POSE 8         /* stamp, position (3), quaternion (x, y, z, w) */
#define AM_SIM_IMU 7          /* stamp, gyro (3), accel (3) */

/* Uplink command kinds (Simulator.set_*) and supervisor states (sim.firmware.STATES). */
enum { AM_UP_POSITION = 0, AM_UP_ATTITUDE = 1, AM_UP_ARM = 2, AM_UP_FF = 3, AM_UP_L1 = 4 };
enum { AM_ST_DISARMED = 0, AM_ST_IDLE, AM_ST_FLYING, AM_ST_LEVELLING, AM_ST_TIMEOUT,
       AM_ST_STOPPED };

typedef struct {
  /* ---- constants, s / SI (filled by Python from the configs) */
  double dt, imu_period, lag, k_f, w_min, w_max, servo_lead;
  double servo_kv, servo_kp, servo_tc, servo_ta, servo_lo[2], servo_hi[2];
  double imu_sg, imu_sa, imu_bg[3], imu_ba[3];
  double mocap_period, mocap_sp, mocap_sr, mocap_latency;
  double drop_lo[AM_SIM_WINDOWS], drop_hi[AM_SIM_WINDOWS];
  double radio_latency, mahony_kp, mahony_ki, mocap_gain;
  double kf_h2, kf_q4, kf_q3, kf_q2, kf_rp;   /* CV Kalman: dt^2/2, Q terms, R */
  double setpoint_timeout, motors_off_timeout, arm_timeout, gravity;
  int32_t imu_every, ctrl_every, log_every, controller, n_windows, pad0;
  /* ---- plant: rotor speeds rad/s, servo trajectories rad, rad/s (body-relative) */
  double rotor_speed[4], rotor_cmd[4], servo_angle[2], servo_rate[2], servo_cmd[2];
  double diverged_at;
  int32_t motors_on, diverged;
  /* ---- firmware: estimator (q = w, x, y, z body->world), supervisor, law outputs */
  double q[4], mahony_i[3], kal_p[3], kal_v[3], kal_P[3][3], gyro[3], accel[3];
  double setpoint_a[3], setpoint_b, setpoint_time, arm_command[2], arm_command_time;
  double mocap_time, attitude_ref[3], moment[3], augmentation[3], feedforward[3], thrust_n;
  double u_sq[4];
  int32_t state, setpoint_kind, tick, ignored_arm_commands;   /* kind -1: none yet */
  am_params_t law_params;
  am_control_t law;
  am_rx_t rx[2];                /* the 'ff' and 'l1' augmentation holds */
  /* ---- sensors: noise rows pre-drawn by Python (6 normals a row), Vicon schedule */
  double *imu_noise, *mocap_noise;
  int64_t imu_noise_rows, imu_noise_pos, mocap_noise_rows, mocap_noise_pos;
  double mocap_next;
  int64_t mocap_k, step_count;
  /* ---- radio uplink (due s, kind, a, b), Vicon and log downlinks (due s, row) */
  double up_due[AM_SIM_UPLINK], up_a[AM_SIM_UPLINK][3], up_b[AM_SIM_UPLINK];
  int32_t up_kind[AM_SIM_UPLINK];
  int64_t up_head, up_count, mo_head, mo_count, dn_head, dn_count;
  double mo_due[AM_SIM_QUEUE], mo_row[AM_SIM_QUEUE][AM_SIM_POSE];
  double dn_due[AM_SIM_QUEUE], dn_row[AM_SIM_QUEUE][AM_SIM_TEL];
  /* ---- outputs of the last am_sim_run: rows of AM_SIM_IMU / AM_SIM_POSE / AM_SIM_TEL */
  double *imu_out, *mocap_out, *log_out;
  int64_t out_cap;              /* rows of each output buffer */
  int64_t counts[4];            /* IMU rows, pose rows, log rows, steps done */
  mjModel *m;
  mjData *d;
} am_sim_t;

/* sizeof(am_sim_t) and the offsets of a few fields, for the binding's layout check; last the
 * offset of mjData.time (the binding reads the simulation time without a bindings call). */
void am_sim_abi(uint64_t out[7]);
/* Firmware power-on (Firmware.reset): disarmed, estimator at pos (3) / quat (x, y, z, w). */
void am_sim_fw_reset(am_sim_t *s, const double pos[3], const double quat[4],
                     const double arm[2]);
/* Deliver a command now (Firmware.receive_*): kind AM_UP_*, a (3,), b. */
void am_sim_deliver(am_sim_t *s, int32_t kind, double t, const double a[3], double b);
/* Queue a command sent at t (delivered radio_latency later); -1 when the uplink is full. */
int32_t am_sim_put(am_sim_t *s, int32_t kind, double t, double a0, double a1, double a2,
                   double b);
/* am_sim_put at the data's time, after checking that a, b and the command's stamp are
 * finite: -2 (nothing queued) when one is not. */
int32_t am_sim_put_now(am_sim_t *s, int32_t kind, double a0, double a1, double a2, double b,
                       double stamp);
/* The log row of now (Firmware.telemetry). */
void am_sim_telemetry(const am_sim_t *s, double t, double row[AM_SIM_TEL]);
/* Advance up to n physics steps; returns the steps done (fewer only when a noise buffer ran
 * out or an output buffer filled: Python refills and calls again). counts[] tell the rows. */
int64_t am_sim_run(am_sim_t *s, int64_t n);

/* The onboard estimator (am_sim_onboard.c; sim/onboard.py): dt s, vectors body or world. */
void am_est_mahony_update(am_sim_t *s, const double gyro[3], const double acc[3], double dt);
void am_est_mahony_correct_attitude(am_sim_t *s, const double quat_xyzw[4], double gain_dt);
void am_est_mahony_euler(const am_sim_t *s, double euler[3]);
void am_est_mahony_to_world(const am_sim_t *s, const double v[3], double out[3]);
void am_est_kalman_predict(am_sim_t *s, const double accel_world[3], double dt);
void am_est_kalman_correct(am_sim_t *s, const double pos[3]);

#endif /* AM_SIM_LOOP_H */

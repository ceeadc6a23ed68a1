/*
 * am_sim_loop.c - host library only: the simulated vehicle's loop (see am_sim_loop.h).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * Each function names the Python it mirrors; the arithmetic is written in the same order.
 * The estimator is am_sim_onboard.c.
 */
#include "am_sim_loop.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

void am_sim_abi(uint64_t out[7]) {
  out[0] = sizeof(am_sim_t);
  out[1] = offsetof(am_sim_t, law_params);
  out[2] = offsetof(am_sim_t, rx);
  out[3] = offsetof(am_sim_t, up_due);
  out[4] = offsetof(am_sim_t, counts);
  out[5] = offsetof(am_sim_t, d);
  out[6] = offsetof(mjData, time);
}

static int motors_on(int32_t state) {
  return state == AM_ST_FLYING || state == AM_ST_LEVELLING;
}

static uint64_t to_us(double t) {   /* int(round(t * 1e6)), round half to even */
  return (uint64_t)llrint(t * 1e6);
}

/* ------------------------------------------------- firmware model (sim/firmware{,_c}.py) */

static void reset_controllers(am_sim_t *s) {
  am_control_reset(&s->law);
}

void am_sim_fw_reset(am_sim_t *s, const double pos[3], const double quat[4],
                     const double arm[2]) {
  s->state = AM_ST_DISARMED;
  s->q[0] = quat[3];
  s->q[1] = quat[0];
  s->q[2] = quat[1];
  s->q[3] = quat[2];
  memset(s->mahony_i, 0, sizeof(s->mahony_i));
  for (int i = 0; i < 3; i++) {
    s->kal_p[i] = pos[i];
    s->kal_v[i] = 0.0;
    s->kal_P[i][0] = 1e-4;
    s->kal_P[i][1] = 0.0;
    s->kal_P[i][2] = 1e-4;
    s->gyro[i] = 0.0;
    s->accel[i] = 0.0;
    s->attitude_ref[i] = s->moment[i] = s->augmentation[i] = s->feedforward[i] = 0.0;
  }
  s->accel[2] = s->gravity;
  reset_controllers(s);
  s->setpoint_kind = -1;
  s->setpoint_time = -INFINITY;
  s->arm_command[0] = arm[0];
  s->arm_command[1] = arm[1];
  s->arm_command_time = -INFINITY;
  s->ignored_arm_commands = 0;
  s->tick = 0;
  s->mocap_time = -INFINITY;
  s->thrust_n = 0.0;
  memset(s->u_sq, 0, sizeof(s->u_sq));
  s->rx[0].has_torque = 0;
  s->rx[1].has_torque = 0;
}

/* Firmware._on_setpoint */
static void on_setpoint(am_sim_t *s, double t) {
  s->setpoint_time = t;
  if (s->state == AM_ST_IDLE || s->state == AM_ST_LEVELLING || s->state == AM_ST_TIMEOUT) {
    if (s->state != AM_ST_LEVELLING) {
      reset_controllers(s);
    }
    s->state = AM_ST_FLYING;
  }
}

/* Firmware.receive_* (CFirmware.receive_augmentation for the holds) */
void am_sim_deliver(am_sim_t *s, int32_t kind, double t, const double a[3], double b) {
  if (kind == AM_UP_POSITION || kind == AM_UP_ATTITUDE) {
    s->setpoint_kind = kind;
    memcpy(s->setpoint_a, a, 3 * sizeof(double));
    s->setpoint_b = b;
    on_setpoint(s, t);
  } else if (kind == AM_UP_ARM) {
    if (s->state == AM_ST_DISARMED || s->state == AM_ST_STOPPED) {
      s->ignored_arm_commands++;
      return;
    }
    s->arm_command[0] = a[0];
    s->arm_command[1] = a[1];
    s->arm_command_time = t;
  } else {
    const float torque[3] = {(float)a[0], (float)a[1], (float)a[2]};
    am_rx_hold_torque(&s->rx[kind == AM_UP_FF ? 0 : 1], torque, to_us(t));
  }
}

int32_t am_sim_put(am_sim_t *s, int32_t kind, double t, double a0, double a1, double a2,
                   double b) {
  if (s->up_count >= AM_SIM_UPLINK) {
    return -1;
  }
  const int64_t i = (s->up_head + s->up_count) % AM_SIM_UPLINK;
  s->up_due[i] = t + s->radio_latency;
  s->up_kind[i] = kind;
  s->up_a[i][0] = a0;
  s->up_a[i][1] = a1;
  s->up_a[i][2] = a2;
  s->up_b[i] = b;
  s->up_count++;
  return 0;
}

int32_t am_sim_put_now(am_sim_t *s, int32_t kind, double a0, double a1, double a2, double b,
                       double stamp) {
  if (!isfinite(a0) || !isfinite(a1) || !isfinite(a2) || !isfinite(b) || !isfinite(stamp)) {
    return -2;
  }
  return am_sim_put(s, kind, s->d->time, a0, a1, a2, b);
}

/* Firmware.on_imu */
static void on_imu(am_sim_t *s, const double gyro[3], const double acc[3]) {
  memcpy(s->gyro, gyro, 3 * sizeof(double));
  memcpy(s->accel, acc, 3 * sizeof(double));
  am_est_mahony_update(s, gyro, acc, s->imu_period);
  double w[3];
  am_est_mahony_to_world(s, acc, w);
  w[2] = w[2] - s->gravity;
  am_est_kalman_predict(s, w, s->imu_period);
}

/* Firmware.on_mocap, row = stamp, position, quaternion (x, y, z, w) */
static void on_mocap(am_sim_t *s, double t, const double row[AM_SIM_POSE]) {
  am_est_kalman_correct(s, row + 1);
  if (s->mocap_gain > 0.0) {
    double dt = t - s->mocap_time;
    dt = 0.1 < dt ? 0.1 : dt;
    if (dt > 0.0) {
      am_est_mahony_correct_attitude(s, row + 4, s->mocap_gain * dt);
    }
  }
  s->mocap_time = t;
}

/* Firmware._supervise */
static void supervise(am_sim_t *s, double t) {
  if (!motors_on(s->state)) {
    return;
  }
  const double age = t - s->setpoint_time;
  if (age > s->motors_off_timeout) {
    s->state = AM_ST_TIMEOUT;
  } else if (age > s->setpoint_timeout) {
    s->state = AM_ST_LEVELLING;
  }
}

/* CFirmware._law via law_cycle: the C law on the onboard state */
static void law(am_sim_t *s) {
  am_setpoint_t sp;
  am_state_t st;
  am_output_t out;
  double e[3];
  if (s->state == AM_ST_LEVELLING) {
    sp.mode = AM_MODE_LEVEL;
    sp.a[0] = sp.a[1] = sp.a[2] = 0.0f;
    sp.b = 0.0f;
  } else {
    sp.mode = s->setpoint_kind == AM_UP_POSITION ? AM_MODE_POSITION : AM_MODE_ATTITUDE;
    for (int i = 0; i < 3; i++) {
      sp.a[i] = (float)s->setpoint_a[i];
    }
    sp.b = (float)s->setpoint_b;
  }
  am_est_mahony_euler(s, e);
  for (int i = 0; i < 3; i++) {
    st.pos[i] = (float)s->kal_p[i];
    st.vel[i] = (float)s->kal_v[i];
    st.euler[i] = (float)e[i];
    st.gyro[i] = (float)s->gyro[i];
    st.quat[i] = (float)s->q[i + 1];
  }
  st.quat[3] = (float)s->q[0];
  const float aug[3] = {(float)s->augmentation[0], (float)s->augmentation[1],
                        (float)s->augmentation[2]};
  am_control_cycle(&s->law, &s->law_params, s->controller, &sp, &st, aug,
                   (uint32_t)(s->tick - 1), &out);
  for (int i = 0; i < 3; i++) {
    s->attitude_ref[i] = out.attitude_ref[i];
    s->moment[i] = out.moment[i];
  }
  s->thrust_n = out.achieved[0];
  for (int i = 0; i < 4; i++) {
    s->u_sq[i] = out.u_sq[i];
  }
}

/* Firmware.control with CFirmware._augmentation */
static void control(am_sim_t *s, double t) {
  supervise(s, t);
  s->tick++;
  if (!motors_on(s->state)) {
    reset_controllers(s);
    for (int i = 0; i < 3; i++) {
      s->moment[i] = s->augmentation[i] = s->feedforward[i] = 0.0;
    }
    s->thrust_n = 0.0;
    memset(s->u_sq, 0, sizeof(s->u_sq));
    return;
  }
  float ff[3], l1[3];
  const uint64_t us = to_us(t);
  am_rx_torque(&s->rx[0], us, ff);
  am_rx_torque(&s->rx[1], us, l1);
  for (int i = 0; i < 3; i++) {
    s->feedforward[i] = ff[i];
    s->augmentation[i] = (double)ff[i] + (double)l1[i];
  }
  law(s);
}

void am_sim_telemetry(const am_sim_t *s, double t, double row[AM_SIM_TEL]) {
  double *r = row;
  *r++ = t;
  am_est_mahony_euler(s, r);
  r += 3;
  *r++ = s->q[1];
  *r++ = s->q[2];
  *r++ = s->q[3];
  *r++ = s->q[0];
  const double *vecs[6] = {s->gyro, s->accel, s->attitude_ref, s->moment, s->augmentation,
                           s->feedforward};
  for (int k = 0; k < 6; k++) {
    memcpy(r, vecs[k], 3 * sizeof(double));
    r += 3;
  }
  *r++ = s->thrust_n;
  for (int i = 0; i < 3; i++) {
    r[i] = s->law.x_i1[i];
    r[3 + i] = s->law.x_i2[i];
  }
  r += 6;
  memcpy(r, s->kal_p, 3 * sizeof(double));
  memcpy(r + 3, s->kal_v, 3 * sizeof(double));
  r[6] = s->state;
}

/* ----------------------------------------------------------------- plant (sim/physics.py) */

/* Plant.set_rotor_commands */
static void set_rotor_commands(am_sim_t *s, int on) {
  s->motors_on = on;
  for (int i = 0; i < 4; i++) {
    const double u = s->u_sq[i];
    const double w = u > 0.0 ? sqrt(u) : 0.0;
    s->rotor_cmd[i] = on ? (w < s->w_min ? s->w_min : (w > s->w_max ? s->w_max : w)) : 0.0;
  }
}

/* model.servo._accel */
static double servo_accel(const am_sim_t *s, double a, double v, double c) {
  double u = s->servo_kp * (c - a);
  if (u > s->servo_tc) {
    u = s->servo_tc;
  } else if (u < -s->servo_tc) {
    u = -s->servo_tc;
  }
  const double x = u - s->servo_kv * v;
  return x > s->servo_ta ? s->servo_ta : (x < -s->servo_ta ? -s->servo_ta : x);
}

/* Plant.step: rotor lag, servo trajectories (Plant._servo_step), ctrl, mj_step */
static void plant_step(am_sim_t *s) {
  for (int i = 0; i < 4; i++) {
    s->rotor_speed[i] += s->lag * (s->rotor_cmd[i] - s->rotor_speed[i]);
  }
  for (int i = 0; i < 2; i++) {
    const double lo = s->servo_lo[i], hi = s->servo_hi[i];
    double c = s->servo_cmd[i];
    c = c < lo ? lo : (c > hi ? hi : c);
    double v = s->servo_rate[i] + s->dt * servo_accel(s, s->servo_angle[i], s->servo_rate[i], c);
    double a = s->servo_angle[i] + s->dt * v;
    if (a < lo) {
      a = lo;
      v = 0.0 > v ? 0.0 : v;        /* max(v, 0.0) */
    } else if (a > hi) {
      a = hi;
      v = 0.0 < v ? 0.0 : v;        /* min(v, 0.0) */
    }
    s->servo_angle[i] = a;
    s->servo_rate[i] = v;
  }
  mjtNum *ctrl = s->d->ctrl;
  for (int i = 0; i < 4; i++) {
    ctrl[i] = s->k_f * s->rotor_speed[i] * s->rotor_speed[i];
  }
  ctrl[4] = s->servo_angle[0] + s->servo_lead * s->servo_rate[0];
  ctrl[5] = s->servo_angle[1] + s->servo_lead * s->servo_rate[1];
  mj_step(s->m, s->d);
  if (s->d->warning[mjWARN_BADQACC].number && !s->diverged) {
    s->diverged = 1;
    s->diverged_at = s->d->time;
  }
}

/* --------------------------------------------------------- sensors (sim/sensors.py) */

static void imu_sample(am_sim_t *s, double t) {
  const double *n = s->imu_noise + 6 * s->imu_noise_pos++;
  const mjtNum *sd = s->d->sensordata;
  double *row = s->imu_out + AM_SIM_IMU * s->counts[0]++;
  row[0] = t;
  for (int i = 0; i < 3; i++) {
    row[1 + i] = sd[i] + s->imu_bg[i] + s->imu_sg * n[i];
    row[4 + i] = sd[3 + i] + s->imu_ba[i] + s->imu_sa * n[3 + i];
  }
  on_imu(s, row + 1, row + 4);
}

/* Mocap.capture from Simulator._capture_mocap */
static void mocap_capture(am_sim_t *s) {
  const double t = s->d->time;
  const mjtNum *q = s->d->qpos;
  s->mocap_k++;
  s->mocap_next = (double)s->mocap_k * s->mocap_period;
  for (int i = 0; i < s->n_windows; i++) {
    if (s->drop_lo[i] <= t && t < s->drop_hi[i]) {
      return;
    }
  }
  const double *n = s->mocap_noise + 6 * s->mocap_noise_pos++;
  const int64_t k = (s->mo_head + s->mo_count++) % AM_SIM_QUEUE;
  double *row = s->mo_row[k];
  s->mo_due[k] = t + s->mocap_latency;
  row[0] = t;
  for (int i = 0; i < 3; i++) {
    row[1 + i] = q[i] + s->mocap_sp * n[i];
  }
  const double rx = 0.5 * s->mocap_sr * n[3], ry = 0.5 * s->mocap_sr * n[4];
  const double rz = 0.5 * s->mocap_sr * n[5];
  const double u = 1.0 - rx * rx - ry * ry - rz * rz;
  const double rw = sqrt(u > 0.0 ? u : 0.0);
  const double ax = q[4], ay = q[5], az = q[6], aw = q[3];   /* _quat_mul(a, dq) */
  row[4] = aw * rx + ax * rw + ay * rz - az * ry;
  row[5] = aw * ry - ax * rz + ay * rw + az * rx;
  row[6] = aw * rz + ax * ry - ay * rx + az * rw;
  row[7] = aw * rw - ax * rx - ay * ry - az * rz;
}

/* ---------------------------------------------------------- the loop (Simulator.step) */

static int can_step(const am_sim_t *s) {
  return s->imu_noise_pos < s->imu_noise_rows && s->mocap_noise_pos < s->mocap_noise_rows
         && s->counts[0] < s->out_cap && s->counts[1] + AM_SIM_QUEUE < s->out_cap
         && s->counts[2] + AM_SIM_QUEUE < s->out_cap && s->mo_count < AM_SIM_QUEUE
         && s->dn_count < AM_SIM_QUEUE;
}

static void deliver_due(am_sim_t *s, double t, double t_due) {
  while (s->up_count && s->up_due[s->up_head] <= t_due) {
    const int64_t i = s->up_head;
    am_sim_deliver(s, s->up_kind[i], t, s->up_a[i], s->up_b[i]);
    s->up_head = (i + 1) % AM_SIM_UPLINK;
    s->up_count--;
  }
  while (s->mo_count && s->mo_due[s->mo_head] <= t_due) {
    double *row = s->mocap_out + AM_SIM_POSE * s->counts[1]++;
    memcpy(row, s->mo_row[s->mo_head], AM_SIM_POSE * sizeof(double));
    on_mocap(s, t, row);
    s->mo_head = (s->mo_head + 1) % AM_SIM_QUEUE;
    s->mo_count--;
  }
}

int64_t am_sim_run(am_sim_t *s, int64_t n) {
  int64_t done = 0;
  memset(s->counts, 0, sizeof(s->counts));
  for (; done < n && can_step(s); done++) {
    const double t = s->d->time, t_due = t + 1e-9;
    const int64_t k = s->step_count;
    deliver_due(s, t, t_due);
    if (k % s->imu_every == 0) {
      imu_sample(s, t);
    }
    if (k % s->ctrl_every == 0) {
      control(s, t);
      set_rotor_commands(s, motors_on(s->state));
      const int fresh = !(t - s->arm_command_time > s->arm_timeout);
      s->servo_cmd[0] = fresh ? s->arm_command[0] : 0.0;
      s->servo_cmd[1] = fresh ? s->arm_command[1] : 0.0;
    }
    if (k % s->log_every == 0) {
      const int64_t i = (s->dn_head + s->dn_count++) % AM_SIM_QUEUE;
      s->dn_due[i] = t + s->radio_latency;
      am_sim_telemetry(s, t, s->dn_row[i]);
    }
    while (s->dn_count && s->dn_due[s->dn_head] <= t_due) {
      memcpy(s->log_out + AM_SIM_TEL * s->counts[2]++, s->dn_row[s->dn_head],
             AM_SIM_TEL * sizeof(double));
      s->dn_head = (s->dn_head + 1) % AM_SIM_QUEUE;
      s->dn_count--;
    }
    plant_step(s);
    s->step_count = k + 1;
    if (s->d->time + 1e-9 >= s->mocap_next) {
      mocap_capture(s);
    }
  }
  s->counts[3] = done;
  return done;
}

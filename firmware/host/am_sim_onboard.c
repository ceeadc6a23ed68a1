/*
 * am_sim_onboard.c - host library only: the onboard estimator of the compiled loop.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * aerial_manipulator.sim.onboard in C, double precision, each expression in the Python's
 * operand order: the Mahony attitude filter (quaternion q = w, x, y, z body -> world, the
 * PI correction from the accelerometer, the Vicon attitude aiding) and the per-axis constant
 * velocity Kalman filter (state in kal_p / kal_v, covariance [Ppp, Ppv, Pvv] per axis).
 */
#include "am_sim_loop.h"

#include <math.h>


/* MahonyFilter._corrected_rates */
static void mahony_corrected(am_sim_t *s, double g[3], const double acc[3], double dt) {
  double ax = acc[0], ay = acc[1], az = acc[2];
  const double n = ax * ax + ay * ay + az * az;
  if (n <= 1e-6) {
    return;
  }
  const double qw = s->q[0], qx = s->q[1], qy = s->q[2], qz = s->q[3];
  const double r = 1.0 / sqrt(n);
  ax = ax * r;
  ay = ay * r;
  az = az * r;
  const double vx = 2.0 * (qx * qz - qw * qy);
  const double vy = 2.0 * (qw * qx + qy * qz);
  const double vz = qw * qw - qx * qx - qy * qy + qz * qz;
  const double e[3] = {ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx};
  double *i = s->mahony_i;
  if (s->mahony_ki > 0.0) {
    for (int k = 0; k < 3; k++) {
      i[k] += s->mahony_ki * e[k] * dt;
    }
  }
  for (int k = 0; k < 3; k++) {
    g[k] = g[k] + (s->mahony_kp * e[k] + i[k]);
  }
}

/* MahonyFilter.update */
void am_est_mahony_update(am_sim_t *s, const double gyro[3], const double acc[3], double dt) {
  double g[3] = {gyro[0], gyro[1], gyro[2]};
  const double *i = s->mahony_i;
  if (s->mahony_kp != 0.0 || s->mahony_ki != 0.0 || i[0] != 0.0 || i[1] != 0.0
      || i[2] != 0.0) {
    mahony_corrected(s, g, acc, dt);
  }
  const double qw = s->q[0], qx = s->q[1], qy = s->q[2], qz = s->q[3];
  const double h = 0.5 * dt;
  const double w = qw - h * (qx * g[0] + qy * g[1] + qz * g[2]);
  const double x = qx + h * (qw * g[0] + qy * g[2] - qz * g[1]);
  const double y = qy + h * (qw * g[1] - qx * g[2] + qz * g[0]);
  const double z = qz + h * (qw * g[2] + qx * g[1] - qy * g[0]);
  const double r = 1.0 / sqrt(w * w + x * x + y * y + z * z);
  s->q[0] = w * r;
  s->q[1] = x * r;
  s->q[2] = y * r;
  s->q[3] = z * r;
}

/* MahonyFilter.correct_attitude, m = (x, y, z, w) */
void am_est_mahony_correct_attitude(am_sim_t *s, const double m[4], double gain_dt) {
  const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
  const double mx = m[0], my = m[1], mz = m[2], mw = m[3];
  const double ew = w * mw + x * mx + y * my + z * mz;
  double ex = w * mx - x * mw - y * mz + z * my;
  double ey = w * my + x * mz - y * mw - z * mx;
  double ez = w * mz - x * my + y * mx - z * mw;
  if (ew < 0.0) {
    ex = -ex;
    ey = -ey;
    ez = -ez;
  }
  const double f = gain_dt < 1.0 ? gain_dt : 1.0;
  const double dx = f * ex, dy = f * ey, dz = f * ez;
  const double qw = w - x * dx - y * dy - z * dz, qx = x + w * dx + y * dz - z * dy;
  const double qy = y + w * dy - x * dz + z * dx, qz = z + w * dz + x * dy - y * dx;
  const double r = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
  s->q[0] = qw * r;
  s->q[1] = qx * r;
  s->q[2] = qy * r;
  s->q[3] = qz * r;
}

/* MahonyFilter.euler */
void am_est_mahony_euler(const am_sim_t *s, double e[3]) {
  const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
  e[0] = atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
  const double sp = 2.0 * (w * y - z * x);
  e[1] = asin(sp < -1.0 ? -1.0 : (sp > 1.0 ? 1.0 : sp));
  e[2] = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
}

/* MahonyFilter.rotate_to_world */
void am_est_mahony_to_world(const am_sim_t *s, const double v[3], double o[3]) {
  const double w = s->q[0], x = s->q[1], y = s->q[2], z = s->q[3];
  const double vx = v[0], vy = v[1], vz = v[2];
  o[0] = (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - z * w) * vy + 2 * (x * z + y * w) * vz;
  o[1] = 2 * (x * y + z * w) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - x * w) * vz;
  o[2] = 2 * (x * z - y * w) * vx + 2 * (y * z + x * w) * vy + (1 - 2 * (x * x + y * y)) * vz;
}

/* CVKalman.predict */
void am_est_kalman_predict(am_sim_t *s, const double a[3], double dt) {
  for (int i = 0; i < 3; i++) {
    s->kal_p[i] += s->kal_v[i] * dt + s->kf_h2 * a[i];
  }
  for (int i = 0; i < 3; i++) {
    s->kal_v[i] += a[i] * dt;
  }
  for (int i = 0; i < 3; i++) {
    double *P = s->kal_P[i];
    const double pp = P[0], pv = P[1], vv = P[2];
    P[0] = pp + dt * (2.0 * pv + dt * vv) + s->kf_q4;
    P[1] = pv + dt * vv + s->kf_q3;
    P[2] = vv + s->kf_q2;
  }
}

/* CVKalman.correct */
void am_est_kalman_correct(am_sim_t *s, const double pos[3]) {
  for (int i = 0; i < 3; i++) {
    double *P = s->kal_P[i];
    const double pp = P[0], pv = P[1], vv = P[2];
    const double sum = pp + s->kf_rp;
    const double kp = pp / sum, kv = pv / sum;
    const double r = pos[i] - s->kal_p[i];
    s->kal_p[i] += kp * r;
    s->kal_v[i] += kv * r;
    P[0] = (1.0 - kp) * pp;
    P[1] = (1.0 - kp) * pv;
    P[2] = vv - kv * pv;
  }
}

/*
 * am_control.c - the onboard control law (see am_control.h for the contract).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * The same law as the Python firmware model (aerial_manipulator.sim.firmware), in float32:
 *
 * PI cascade, thesis eq. 3.1, per axis, backward Euler at dt (integrate, clamp, then use):
 *   e2 = wrap(ref - att);  x_I2 = clip(x_I2 + e2 dt, +-L2);  q_c = k_P2 e2 + k_I2 x_I2 + k_D q
 *   e1 = q_c - q;          x_I1 = clip(x_I1 + e1 dt, +-L1);  u = k_P1 e1 + k_I1 x_I1
 * Position PID (world): a = K_P e - K_D v + K_I int(clip(e, +-band)), a_z += g, a_z >= g/10,
 *   horizontal part scaled to the tilt limit; in the heading frame a' = Rz(yaw)^T a:
 *   pitch_c = atan2(a'_x, a'_z), roll_c = atan2(-a'_y, hypot(a'_x, a'_z)),
 *   thrust = m a_z / (cos roll_c cos pitch_c), clipped to [0, max].
 * Geometric (Lee SE(3), Omega_d = 0): F = K_x e_x - K_v v + m g e_z, u_f = F . z_B,
 *   R_d from F and yaw, e_R = 1/2 (R_d^T R - R^T R_d)^v, u = -K_R e_R - K_W W + W x I W.
 * Mixer (thesis 2.1.4): u = u_T + s_rp u_RP + s_y u_Y with the largest s in [0, 1] that keeps
 *   each u_i in [u_min, u_max], thrust clipped first (priority thrust > roll/pitch > yaw).
 */
#include "am_control.h"

#include <math.h>
#include <string.h>

#define AM_PI_F 3.14159265358979f

static float clampf(float v, float lo, float hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

static float wrap_pi(float a) {
  float x = fmodf(a + AM_PI_F, 2.0f * AM_PI_F);
  if (x < 0.0f) {
    x += 2.0f * AM_PI_F;
  }
  return x - AM_PI_F;
}

void am_control_reset(am_control_t *c) {
  memset(c, 0, sizeof(*c));
}

void am_pi_update(am_control_t *c, const am_params_t *p, const float ref[3],
                  const float att[3], const float rates[3], float dt, float moment[3]) {
  for (int i = 0; i < 3; i++) {
    const float e2 = wrap_pi(ref[i] - att[i]);
    c->x_i2[i] = clampf(c->x_i2[i] + e2 * dt, -p->att_ilimit[i], p->att_ilimit[i]);
    const float w = rates[i];
    const float qc = p->k_p2[i] * e2 + p->k_i2[i] * c->x_i2[i] + p->k_d[i] * w;
    c->rate_cmd[i] = qc;
    const float e1 = qc - w;
    c->x_i1[i] = clampf(c->x_i1[i] + e1 * dt, -p->rate_ilimit[i], p->rate_ilimit[i]);
    moment[i] = p->k_p1[i] * e1 + p->k_i1[i] * c->x_i1[i];
  }
}

float am_position_update(am_control_t *c, const am_params_t *p, const float pos_ref[3],
                         const float pos[3], const float vel[3], float yaw_ref, float yaw,
                         float dt, float ref_out[3]) {
  float a[3];
  for (int i = 0; i < 3; i++) {
    const float e = pos_ref[i] - pos[i];
    const float eb = clampf(e, -p->pos_band_m, p->pos_band_m);
    c->pos_integral[i] = clampf(c->pos_integral[i] + eb * dt, -p->pos_ilimit[i],
                                p->pos_ilimit[i]);
    a[i] = p->pos_kp[i] * e - p->pos_kd[i] * vel[i] + p->pos_ki[i] * c->pos_integral[i];
  }
  a[2] = fmaxf(a[2] + p->gravity, 0.1f * p->gravity);
  const float horizontal = hypotf(a[0], a[1]);
  const float limit = a[2] * p->tan_tilt;
  if (horizontal > limit) {
    const float f = limit / horizontal;
    a[0] *= f;
    a[1] *= f;
  }
  const float cy = cosf(yaw), sy = sinf(yaw);
  const float ax = cy * a[0] + sy * a[1], ay = -sy * a[0] + cy * a[1];
  const float pitch = atan2f(ax, a[2]);
  const float roll = atan2f(-ay, hypotf(ax, a[2]));
  ref_out[0] = roll;
  ref_out[1] = pitch;
  ref_out[2] = yaw_ref;
  const float thrust = p->mass_kg * a[2] / (cosf(roll) * cosf(pitch));
  return clampf(thrust, 0.0f, p->max_thrust_n);
}

static void quat_to_matrix(const float q[4], float R[3][3]) {
  const float x = q[0], y = q[1], z = q[2], w = q[3];
  const float n = x * x + y * y + z * z + w * w;
  const float s = n > 1e-12f ? 2.0f / n : 0.0f;
  R[0][0] = 1.0f - s * (y * y + z * z);
  R[0][1] = s * (x * y - z * w);
  R[0][2] = s * (x * z + y * w);
  R[1][0] = s * (x * y + z * w);
  R[1][1] = 1.0f - s * (x * x + z * z);
  R[1][2] = s * (y * z - x * w);
  R[2][0] = s * (x * z - y * w);
  R[2][1] = s * (y * z + x * w);
  R[2][2] = 1.0f - s * (x * x + y * y);
}

void am_euler_from_quat(const float q[4], float euler[3]) {
  const float x = q[0], y = q[1], z = q[2], w = q[3];
  euler[0] = atan2f(2.0f * (w * x + y * z), 1.0f - 2.0f * (x * x + y * y));
  euler[1] = asinf(clampf(2.0f * (w * y - z * x), -1.0f, 1.0f));
  euler[2] = atan2f(2.0f * (w * z + x * y), 1.0f - 2.0f * (y * y + z * z));
}

static void cross(const float a[3], const float b[3], float out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

/* R_d = [x_Bd y_Bd z_Bd] with z_Bd along F and x_Bd in the plane of yaw. A zero or a
 * horizontal-along-yaw F (no thrust direction / heading) keeps the level frame of yaw. */
static void desired_rotation(const float F[3], float yaw, float Rd[3][3]) {
  float zb[3] = {0.0f, 0.0f, 1.0f}, yb[3], xb[3];
  const float n = sqrtf(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]);
  if (n >= 1e-9f) {
    for (int i = 0; i < 3; i++) {
      zb[i] = F[i] / n;
    }
  }
  const float xc[3] = {cosf(yaw), sinf(yaw), 0.0f};
  cross(zb, xc, yb);
  float ny = sqrtf(yb[0] * yb[0] + yb[1] * yb[1] + yb[2] * yb[2]);
  if (ny < 1e-9f) {
    yb[0] = -sinf(yaw);
    yb[1] = cosf(yaw);
    yb[2] = 0.0f;
    ny = 1.0f;
  }
  for (int i = 0; i < 3; i++) {
    yb[i] /= ny;
  }
  cross(yb, zb, xb);
  for (int i = 0; i < 3; i++) {
    Rd[i][0] = xb[i];
    Rd[i][1] = yb[i];
    Rd[i][2] = zb[i];
  }
}

float am_geometric_update(const am_params_t *p, const float pos_ref[3], float yaw_ref,
                          const am_state_t *s, float moment[3], float ref_out[3]) {
  float R[3][3], Rd[3][3], M[3][3], F[3], Iw[3], wxIw[3];
  for (int i = 0; i < 3; i++) {
    F[i] = p->geo_kx[i] * (pos_ref[i] - s->pos[i]) + p->geo_kv[i] * (0.0f - s->vel[i]);
  }
  F[2] += p->mass_kg * p->gravity;
  quat_to_matrix(s->quat, R);
  const float thrust = clampf(F[0] * R[0][2] + F[1] * R[1][2] + F[2] * R[2][2], 0.0f,
                              p->max_thrust_n);
  desired_rotation(F, yaw_ref, Rd);
  for (int i = 0; i < 3; i++) {           /* M = R^T R_d */
    for (int j = 0; j < 3; j++) {
      M[i][j] = R[0][i] * Rd[0][j] + R[1][i] * Rd[1][j] + R[2][i] * Rd[2][j];
    }
  }
  /* e_R = 1/2 vee(M^T - M) */
  const float e_r[3] = {0.5f * (M[1][2] - M[2][1]), 0.5f * (M[2][0] - M[0][2]),
                        0.5f * (M[0][1] - M[1][0])};
  for (int i = 0; i < 3; i++) {
    Iw[i] = p->inertia[3 * i] * s->gyro[0] + p->inertia[3 * i + 1] * s->gyro[1]
            + p->inertia[3 * i + 2] * s->gyro[2];
  }
  cross(s->gyro, Iw, wxIw);
  for (int i = 0; i < 3; i++) {
    moment[i] = -p->geo_kr[i] * e_r[i] - p->geo_kw[i] * s->gyro[i] + wxIw[i];
  }
  ref_out[0] = atan2f(Rd[2][1], Rd[2][2]);
  ref_out[1] = -asinf(clampf(Rd[2][0], -1.0f, 1.0f));
  ref_out[2] = atan2f(Rd[1][0], Rd[0][0]);
  return thrust;
}

/* Largest s in [0, 1] with lo <= base + s delta <= hi, base assumed inside. */
static void add_fitted(float base[4], const float delta[4], float lo, float hi) {
  int inside = 1;
  for (int i = 0; i < 4; i++) {
    const float x = base[i] + delta[i];
    inside = inside && x >= lo && x <= hi;
  }
  float s = 1.0f;
  if (!inside) {
    for (int i = 0; i < 4; i++) {
      const float x = base[i] + delta[i], d = delta[i];
      if (x > hi) {
        if (d > 0.0f) {
          s = fminf(s, fmaxf(0.0f, (hi - base[i]) / d));
        }
      } else if (x < lo && d < 0.0f) {
        s = fminf(s, fmaxf(0.0f, (lo - base[i]) / d));
      }
    }
  }
  for (int i = 0; i < 4; i++) {
    base[i] = inside ? base[i] + delta[i] : base[i] + s * delta[i];
  }
}

void am_mix(const am_params_t *p, float thrust, const float moment[3], float u_sq[4],
            float achieved[4]) {
  const float t = clampf(thrust, p->thrust_min, p->thrust_max);
  float u[4], d[4];
  for (int i = 0; i < 4; i++) {
    u[i] = p->mix_inv[i][0] * t;
    d[i] = p->mix_inv[i][1] * moment[0] + p->mix_inv[i][2] * moment[1];
  }
  add_fitted(u, d, p->u_min, p->u_max);
  for (int i = 0; i < 4; i++) {
    d[i] = p->mix_inv[i][3] * moment[2];
  }
  add_fitted(u, d, p->u_min, p->u_max);
  for (int i = 0; i < 4; i++) {
    u_sq[i] = clampf(u[i], p->u_min, p->u_max);
  }
  for (int k = 0; k < 4; k++) {
    achieved[k] = p->mix_fwd[k][0] * u_sq[0] + p->mix_fwd[k][1] * u_sq[1]
                  + p->mix_fwd[k][2] * u_sq[2] + p->mix_fwd[k][3] * u_sq[3];
  }
}

static float cascade(am_control_t *c, const am_params_t *p, const am_setpoint_t *sp,
                     const am_state_t *s, uint32_t cycle, float moment[3], float ref[3]) {
  if (cycle % p->pos_every == 0) {
    const float dt_pos = (float)p->pos_every * p->dt;
    float r[3];
    if (sp->mode == AM_MODE_POSITION) {
      c->held_thrust = am_position_update(c, p, sp->a, s->pos, s->vel, sp->b, s->euler[2],
                                          dt_pos, r);
      memcpy(c->held_ref, r, sizeof(r));
    } else {
      const float target[3] = {s->pos[0], s->pos[1], sp->b};
      c->held_thrust = am_position_update(c, p, target, s->pos, s->vel, sp->a[2],
                                          s->euler[2], dt_pos, r);
      memcpy(c->held_ref, sp->a, sizeof(c->held_ref));
    }
  }
  memcpy(ref, c->held_ref, 3 * sizeof(float));
  am_pi_update(c, p, ref, s->euler, s->gyro, p->dt, moment);
  return c->held_thrust;
}

static float level(am_control_t *c, const am_params_t *p, const am_state_t *s,
                   float moment[3], float ref[3]) {
  ref[0] = 0.0f;
  ref[1] = 0.0f;
  ref[2] = s->euler[2];
  const float tilt = fmaxf(0.5f, cosf(s->euler[0]) * cosf(s->euler[1]));
  const float thrust = p->mass_kg * (p->gravity + p->pos_kd[2] * (-p->level_descent_m_s
                                                                   - s->vel[2]));
  am_pi_update(c, p, ref, s->euler, s->gyro, p->dt, moment);
  return fmaxf(0.0f, thrust / tilt);
}

void am_control_cycle(am_control_t *c, const am_params_t *p, int32_t controller,
                      const am_setpoint_t *sp, const am_state_t *s, const float aug[3],
                      uint32_t cycle, am_output_t *out) {
  float m[3], ref[3], thrust;
  if (sp->mode == AM_MODE_LEVEL) {
    thrust = level(c, p, s, m, ref);
  } else if (controller == AM_CONTROLLER_GEOMETRIC && sp->mode == AM_MODE_POSITION) {
    thrust = am_geometric_update(p, sp->a, sp->b, s, m, ref);
  } else {
    thrust = cascade(c, p, sp, s, cycle, m, ref);
  }
  for (int i = 0; i < 3; i++) {
    out->moment[i] = m[i] + aug[i];
    out->attitude_ref[i] = ref[i];
  }
  out->thrust_n = thrust;
  am_mix(p, thrust, out->moment, out->u_sq, out->achieved);
}

/*
 * am_control.h - the onboard control law of the aerial manipulator, plain C.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * No firmware header is included here: the same file compiles into the Crazyflie app
 * (arm-none-eabi-gcc, float32) and into the host library the test suite loads with ctypes.
 *
 * One control cycle (500 Hz) = am_control_cycle():
 *   - AM_MODE_POSITION under AM_CONTROLLER_PI: position PID (100 Hz, every pos_every-th
 *     cycle) -> thrust + attitude reference -> PI cascade of thesis eq. 3.1;
 *   - AM_MODE_POSITION under AM_CONTROLLER_GEOMETRIC: Lee SE(3) (thesis 3.2.2);
 *   - AM_MODE_ATTITUDE: absolute roll/pitch/yaw with altitude hold (position loop in z);
 *   - AM_MODE_LEVEL: reference (0, 0, yaw), thrust for a slow descent;
 *   then moment += augmentation torque (exactly once per cycle) and the thesis mixer
 *   (2.1.4, thrust > roll/pitch > yaw priority) -> squared rotor speeds.
 *
 * Frames and units: world z up, body x forward / y left / z up; SI (m, s, N, N*m, rad);
 * Euler ZYX (roll, pitch, yaw) with pitch > 0 nose down; quaternions (x, y, z, w),
 * body -> world. Motor order M1 front-right, M2 back-right, M3 back-left, M4 front-left.
 */
#ifndef AM_CONTROL_H
#define AM_CONTROL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { AM_CONTROLLER_PI = 0, AM_CONTROLLER_GEOMETRIC = 1 };
enum { AM_MODE_POSITION = 0, AM_MODE_ATTITUDE = 1, AM_MODE_LEVEL = 2 };

/* Every constant of the law; am_params_default() fills it from the generated header. */
typedef struct {
  float dt;                      /* attitude-loop period, s */
  uint32_t pos_every;            /* position loop every pos_every-th cycle */
  float k_p1[3], k_i1[3], k_p2[3], k_i2[3], k_d[3];      /* eq. 3.1 per axis */
  float rate_ilimit[3], att_ilimit[3];                    /* clamps on x_I1 rad, x_I2 rad*s */
  float pos_kp[3], pos_ki[3], pos_kd[3], pos_ilimit[3];   /* 1/s^2, 1/s^3, 1/s, m*s */
  float pos_band_m, tan_tilt;
  float mass_kg, gravity, max_thrust_n;
  float geo_kx[3], geo_kv[3], geo_kr[3], geo_kw[3];
  float inertia[9];              /* body frame, row-major, kg*m^2 */
  float level_descent_m_s;       /* descent rate while levelled, m/s */
  float mix_inv[4][4];           /* [motor][thrust, roll, pitch, yaw] -> u_sq */
  float mix_fwd[4][4];           /* [thrust, roll, pitch, yaw][motor] */
  float u_min, u_max, thrust_min, thrust_max;
} am_params_t;

/* The law's state: the integrators and what the slower loop holds between its ticks. */
typedef struct {
  float x_i1[3];                 /* rate integrators x_I1, rad */
  float x_i2[3];                 /* attitude integrators x_I2, rad*s */
  float rate_cmd[3];             /* q_c of the last cycle, rad/s */
  float pos_integral[3];         /* m*s, world */
  float held_thrust;             /* position loop output, N */
  float held_ref[3];             /* position loop attitude reference, rad */
} am_control_t;

/* The onboard estimate the law flies on. */
typedef struct {
  float pos[3], vel[3];          /* world, m, m/s */
  float quat[4];                 /* (x, y, z, w), body -> world */
  float euler[3];                /* roll, pitch, yaw, rad (ZYX of quat) */
  float gyro[3];                 /* body rates, rad/s */
} am_state_t;

/* What the commander asks for. POSITION: a = position m, b = yaw rad;
 * ATTITUDE: a = (roll, pitch, yaw) rad, b = altitude m; LEVEL: unused. */
typedef struct {
  int32_t mode;
  float a[3];
  float b;
} am_setpoint_t;

typedef struct {
  float thrust_n;                /* requested collective thrust, N */
  float moment[3];               /* baseline + augmentation, N*m, body */
  float attitude_ref[3];         /* rad */
  float u_sq[4];                 /* squared rotor speeds, rad^2/s^2 */
  float achieved[4];             /* wrench of u_sq: thrust N, moments N*m */
} am_output_t;

void am_params_default(am_params_t *p);
/* ZYX Euler angles (roll, pitch, yaw) rad of a quaternion (x, y, z, w). */
void am_euler_from_quat(const float q[4], float euler[3]);
void am_control_reset(am_control_t *c);
/* One 500 Hz cycle. `cycle` counts the cycles since the controllers were reset (the position
 * loop runs when cycle % pos_every == 0); aug (3,) N*m is added to the moment once. */
void am_control_cycle(am_control_t *c, const am_params_t *p, int32_t controller,
                      const am_setpoint_t *sp, const am_state_t *s, const float aug[3],
                      uint32_t cycle, am_output_t *out);
/* Pieces, exposed for the tests. */
void am_pi_update(am_control_t *c, const am_params_t *p, const float ref[3],
                  const float att[3], const float rates[3], float dt, float moment[3]);
float am_position_update(am_control_t *c, const am_params_t *p, const float pos_ref[3],
                         const float pos[3], const float vel[3], float yaw_ref, float yaw,
                         float dt, float ref_out[3]);
float am_geometric_update(const am_params_t *p, const float pos_ref[3], float yaw_ref,
                          const am_state_t *s, float moment[3], float ref_out[3]);
void am_mix(const am_params_t *p, float thrust, const float moment[3], float u_sq[4],
            float achieved[4]);

#ifdef __cplusplus
}
#endif

#endif /* AM_CONTROL_H */

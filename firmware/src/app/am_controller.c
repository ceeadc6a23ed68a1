/*
 * am_controller.c - the law (src/law/am_control.c) as the firmware's out-of-tree controller;
 * log group amctl.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * The stabilizer calls the controller every 1 kHz tick and keeps control_t between calls;
 * the law runs on the 500 Hz ticks only (RATE_DO_EXECUTE(ATTITUDE_RATE)), so control_t holds
 * one cycle's output, augmentation torque included, and the torque is added exactly once per
 * control cycle. Output: controlModeForce, per motor the force over its maximum,
 * k_F u_i / (k_F omega_max^2) = u_i / u_max, after the thesis mixer (am_mix), because the
 * platform's force/torque distribution is built on the stock airframe's arm length, thrust
 * constant and THRUST_MAX, not this vehicle's (config/vehicle.yaml).
 *
 * Inputs: the firmware's state estimate (quaternion (x, y, z, w), position, velocity,
 * world) and gyro (deg/s -> rad/s); setpoints: position mode (x, y, z absolute, yaw deg),
 * absolute roll/pitch/yaw with z (altitude hold), and the supervisor's levelling override
 * (x/y disabled, roll = pitch = 0, after 500 ms without a setpoint) -> AM_MODE_LEVEL.
 */
#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "FreeRTOS.h"
#include "task.h"

#if __has_include("autoconf.h")       /* Kconfig builds; SITL passes -D flags */
#include "autoconf.h"
#endif
#include "controller.h"
#include "log.h"
#include "stabilizer_types.h"
#include "usec_time.h"

#include "am_app.h"
#include "am_control.h"

#define DEG2RAD 0.017453292519943295f
#define AM_LEVEL_AFTER_MS 500u

static am_params_t params;
static am_control_t ctl;
static am_output_t out;
uint8_t amControllerChoice = AM_CONTROLLER_PI;
static float logAug[3];
static uint16_t logSeq;

void controllerOutOfTreeInit(void) {
  am_params_default(&params);
  am_control_reset(&ctl);
  memset(&out, 0, sizeof(out));
}

bool controllerOutOfTreeTest(void) {
  return true;
}

static int32_t modeOf(const setpoint_t *sp) {
  const setpoint_mode_t *m = &sp->mode;
  if (m->x == modeAbs && m->y == modeAbs && m->z == modeAbs) {
    return AM_MODE_POSITION;
  }
  if (m->roll == modeAbs && m->pitch == modeAbs) {
    const uint32_t age = xTaskGetTickCount() - sp->timestamp;
    if (m->x == modeDisable && sp->attitude.roll == 0.0f && sp->attitude.pitch == 0.0f
        && age > M2T(AM_LEVEL_AFTER_MS)) {
      return AM_MODE_LEVEL;
    }
    if (m->z == modeAbs) {
      return AM_MODE_ATTITUDE;
    }
  }
  return -1;
}

static void readState(const sensorData_t *sensors, const state_t *state, am_state_t *s) {
  s->pos[0] = state->position.x;
  s->pos[1] = state->position.y;
  s->pos[2] = state->position.z;
  s->vel[0] = state->velocity.x;
  s->vel[1] = state->velocity.y;
  s->vel[2] = state->velocity.z;
  s->quat[0] = state->attitudeQuaternion.x;
  s->quat[1] = state->attitudeQuaternion.y;
  s->quat[2] = state->attitudeQuaternion.z;
  s->quat[3] = state->attitudeQuaternion.w;
  am_euler_from_quat(s->quat, s->euler);
  s->gyro[0] = sensors->gyro.x * DEG2RAD;
  s->gyro[1] = sensors->gyro.y * DEG2RAD;
  s->gyro[2] = sensors->gyro.z * DEG2RAD;
}

static void readSetpoint(const setpoint_t *sp, int32_t mode, const am_state_t *s,
                         am_setpoint_t *out_sp) {
  out_sp->mode = mode;
  const float yaw = sp->mode.yaw == modeAbs ? sp->attitude.yaw * DEG2RAD : s->euler[2];
  if (mode == AM_MODE_POSITION) {
    out_sp->a[0] = sp->position.x;
    out_sp->a[1] = sp->position.y;
    out_sp->a[2] = sp->position.z;
    out_sp->b = yaw;
  } else {
    out_sp->a[0] = sp->attitude.roll * DEG2RAD;
    out_sp->a[1] = sp->attitude.pitch * DEG2RAD;
    out_sp->a[2] = yaw;
    out_sp->b = sp->position.z;
  }
}

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t stabilizerStep) {
  if (!RATE_DO_EXECUTE(ATTITUDE_RATE, stabilizerStep)) {
    return;                              /* control_t keeps this cycle's output */
  }
  const uint32_t cycle = stabilizerStep / (RATE_MAIN_LOOP / ATTITUDE_RATE);
  control->controlMode = controlModeForce;
  const int32_t mode = modeOf(setpoint);
  if (mode < 0) {                        /* no flight setpoint: motors off, law reset */
    am_control_reset(&ctl);
    memset(&out, 0, sizeof(out));
    memset(logAug, 0, sizeof(logAug));
    for (int i = 0; i < STABILIZER_NR_OF_MOTORS; i++) {
      control->normalizedForces[i] = 0.0f;
    }
    return;
  }
  am_state_t s;
  am_setpoint_t sp;
  readState(sensors, state, &s);
  readSetpoint(setpoint, mode, &s, &sp);
  amAppTorque(usecTimestamp(), logAug, &logSeq);
  am_control_cycle(&ctl, &params, amControllerChoice, &sp, &s, logAug, cycle, &out);
  for (int i = 0; i < STABILIZER_NR_OF_MOTORS; i++) {
    control->normalizedForces[i] = out.u_sq[i] / params.u_max;
  }
}

LOG_GROUP_START(amctl)
LOG_ADD(LOG_FLOAT, thrust, &out.achieved[0])
LOG_ADD(LOG_FLOAT, mx, &out.moment[0])
LOG_ADD(LOG_FLOAT, my, &out.moment[1])
LOG_ADD(LOG_FLOAT, mz, &out.moment[2])
LOG_ADD(LOG_FLOAT, rollRef, &out.attitude_ref[0])
LOG_ADD(LOG_FLOAT, pitchRef, &out.attitude_ref[1])
LOG_ADD(LOG_FLOAT, yawRef, &out.attitude_ref[2])
LOG_ADD(LOG_FLOAT, xI1Roll, &ctl.x_i1[0])
LOG_ADD(LOG_FLOAT, xI1Pitch, &ctl.x_i1[1])
LOG_ADD(LOG_FLOAT, xI1Yaw, &ctl.x_i1[2])
LOG_ADD(LOG_FLOAT, xI2Roll, &ctl.x_i2[0])
LOG_ADD(LOG_FLOAT, xI2Pitch, &ctl.x_i2[1])
LOG_ADD(LOG_FLOAT, xI2Yaw, &ctl.x_i2[2])
LOG_ADD(LOG_UINT16, seq, &logSeq)
LOG_ADD(LOG_FLOAT, augX, &logAug[0])
LOG_ADD(LOG_FLOAT, augY, &logAug[1])
LOG_ADD(LOG_FLOAT, augZ, &logAug[2])
LOG_GROUP_STOP(amctl)

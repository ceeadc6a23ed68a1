/*
 * am_app.c - the app task: app-channel packets in, acks out, servos driven; param amapp.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * Packets (CRTP port 13, app channel) go through am_rx (rules 1-6 of
 * aerial_manipulator/crazyflie/appchannel_packet.py); the torque it holds is read by the
 * controller (am_controller.c) every control cycle; servo commands are clamped to each
 * servo's travel and held (no timeout). At start the app selects itself as the firmware's
 * controller (stabilizer.controller = ControllerTypeOot, whatever its index in this tree).
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>

#include "FreeRTOS.h"
#include "task.h"

#if __has_include("autoconf.h")       /* Kconfig builds; SITL passes -D flags */
#include "autoconf.h"
#endif
#include "app.h"
#include "app_channel.h"
#include "controller.h"
#include "log.h"
#include "param.h"
#include "param_logic.h"
#include "usec_time.h"

#include "am_app.h"
#include "am_rx.h"
#include "am_servo.h"

#define AM_APP_VERSION AM_RX_VERSION     /* amapp.version: the packet version this app speaks */
#define AM_RX_WAIT_MS 10

static am_rx_t rx;
static am_servo_params_t servo;
static uint8_t appVersion = AM_APP_VERSION;
static uint16_t timeoutMs = AM_RX_TIMEOUT_MS_DEFAULT;
static float servoMaxRad = 3.14159265f;
static uint16_t servoPulseUs[AM_SERVO_COUNT];
static uint32_t rxAccepted, rxRefused;

static void selectController(void) {
  const paramVarId_t id = paramGetVarId("stabilizer", "controller");
  if (PARAM_VARID_IS_VALID(id)) {
    paramSetInt(id, ControllerTypeOot);
  }
}

static void driveServos(const float angle[AM_SERVO_COUNT]) {
  for (int i = 0; i < AM_SERVO_COUNT; i++) {
    float a = angle[i];
    a = a < -servoMaxRad ? -servoMaxRad : (a > servoMaxRad ? servoMaxRad : a);
    const uint16_t us = am_servo_pulse_us(&servo, i, a);
    if (us != servoPulseUs[i]) {
      servoPulseUs[i] = us;
      amServoPwmSet(i, us);
    }
  }
}

void appMain(void) {
  static uint8_t buf[APPCHANNEL_MTU];
  uint8_t ack[AM_RX_ACK_SIZE];
  am_rx_init(&rx, timeoutMs);
  am_servo_params_default(&servo);
  amServoPwmInit();
  const float centre[AM_SERVO_COUNT] = {0.0f, 0.0f};
  driveServos(centre);
  selectController();
  while (true) {
    const size_t n = appchannelReceiveDataPacket(buf, sizeof(buf), AM_RX_WAIT_MS);
    const uint64_t now = usecTimestamp();
    size_t ackLen = 0;
    float angle[AM_SERVO_COUNT];
    taskENTER_CRITICAL();
    rx.timeout_us = (timeoutMs < 1u ? 1u : (uint32_t)timeoutMs) * 1000u;
    if (n > 0u) {
      ackLen = am_rx_receive(&rx, buf, n, now, ack);
    }
    const bool hasServo = rx.has_servo != 0u;
    angle[0] = rx.servo_rad[0];
    angle[1] = rx.servo_rad[1];
    rxAccepted = rx.accepted;
    rxRefused = rx.refused;
    taskEXIT_CRITICAL();
    if (ackLen > 0u) {
      appchannelSendDataPacket(ack, ackLen);
    }
    if (hasServo) {
      driveServos(angle);
    }
  }
}

void amAppTorque(uint64_t now_us, float out[3], uint16_t *seq) {
  taskENTER_CRITICAL();
  am_rx_torque(&rx, now_us, out);
  *seq = rx.torque_seq;
  taskEXIT_CRITICAL();
}

PARAM_GROUP_START(amapp)
PARAM_ADD(PARAM_UINT8 | PARAM_RONLY, version, &appVersion)
PARAM_ADD(PARAM_UINT16, timeoutMs, &timeoutMs)
PARAM_ADD(PARAM_UINT8, controller, &amControllerChoice)
PARAM_ADD(PARAM_FLOAT, servoMaxRad, &servoMaxRad)
PARAM_ADD(PARAM_FLOAT, s1CentreUs, &servo.centre_us[0])
PARAM_ADD(PARAM_FLOAT, s1GainUsRad, &servo.gain_us_per_rad[0])
PARAM_ADD(PARAM_FLOAT, s1MinRad, &servo.min_rad[0])
PARAM_ADD(PARAM_FLOAT, s1MaxRad, &servo.max_rad[0])
PARAM_ADD(PARAM_FLOAT, s2CentreUs, &servo.centre_us[1])
PARAM_ADD(PARAM_FLOAT, s2GainUsRad, &servo.gain_us_per_rad[1])
PARAM_ADD(PARAM_FLOAT, s2MinRad, &servo.min_rad[1])
PARAM_ADD(PARAM_FLOAT, s2MaxRad, &servo.max_rad[1])
PARAM_GROUP_STOP(amapp)

LOG_GROUP_START(amapp)
LOG_ADD(LOG_UINT16, s1Us, &servoPulseUs[0])
LOG_ADD(LOG_UINT16, s2Us, &servoPulseUs[1])
LOG_ADD(LOG_UINT32, accepted, &rxAccepted)
LOG_ADD(LOG_UINT32, refused, &rxRefused)
LOG_GROUP_STOP(amapp)

/*
 * am_servo_pwm_sitl_link.c - the servo outputs of the app in a SITL build, sent to the
 * physics process (aerial_manipulator.crazyflie.sitl_hub) instead of to timers.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * Replaces firmware/src/app/am_servo_pwm_sitl.c in the hub's SITL build: the same two
 * functions of am_app.h, and every change of a pulse goes out as one CRTP packet on port 9
 * (the simulation port) channel 1: the two pulses as uint16 little-endian, microseconds.
 * The physics turns them back into the servos' commanded angles with the pulse law of
 * config/vehicle.yaml (servo_pwm), exactly what a real servo reads from its pin.
 */
#include <stdint.h>
#include <string.h>

#include "crtp.h"

#include "am_app.h"

#define AM_SIM_SERVO_CHANNEL 1

static uint16_t pulses[2] = {0, 0};

void amServoPwmInit(void) {
}

void amServoPwmSet(int index, uint16_t pulse_us) {
  if (index < 0 || index > 1) {
    return;
  }
  pulses[index] = pulse_us;
  CRTPPacket p;
  p.header = CRTP_HEADER(CRTP_PORT_SETPOINT_SIM, AM_SIM_SERVO_CHANNEL);
  p.size = sizeof(pulses);
  memcpy(p.data, pulses, sizeof(pulses));
  crtpSendPacket(&p);
}

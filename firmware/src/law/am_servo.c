/*
 * am_servo.c - servo angle -> pulse width (see am_servo.h).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 */
#include "am_servo.h"

#include <math.h>
#include <string.h>

#include "am_vehicle_config.h"

void am_servo_params_default(am_servo_params_t *p) {
  const float centre[] = AM_CFG_SERVO_CENTRE_US, gain[] = AM_CFG_SERVO_GAIN_US_PER_RAD;
  const float lo[] = AM_CFG_SERVO_MIN_RAD, hi[] = AM_CFG_SERVO_MAX_RAD;
  memcpy(p->centre_us, centre, sizeof(centre));
  memcpy(p->gain_us_per_rad, gain, sizeof(gain));
  memcpy(p->min_rad, lo, sizeof(lo));
  memcpy(p->max_rad, hi, sizeof(hi));
  p->min_us = AM_CFG_SERVO_MIN_US;
  p->max_us = AM_CFG_SERVO_MAX_US;
}

uint16_t am_servo_pulse_us(const am_servo_params_t *p, int index, float angle_rad) {
  const int i = index <= 0 ? 0 : 1;
  float a = isfinite(angle_rad) ? angle_rad : 0.0f;
  a = a < p->min_rad[i] ? p->min_rad[i] : (a > p->max_rad[i] ? p->max_rad[i] : a);
  float us = roundf(p->centre_us[i] + p->gain_us_per_rad[i] * a);
  us = us < p->min_us ? p->min_us : (us > p->max_us ? p->max_us : us);
  return (uint16_t)us;
}

/*
 * am_servo.h - servo angle -> pulse width, plain C (no firmware header).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * pulse_us = round(centre_us + gain_us_per_rad * clamp(angle, min_rad, max_rad)), then
 * clamped to [min_us, max_us]: rule 5 of the packet (clamped to the servo's travel). Angles
 * body-relative rad (0 hanging straight down, > 0 swings the link backward, about +y_B).
 * Defaults from config/vehicle.yaml (servo_pwm, manipulator.jointN_limits_rad).
 */
#ifndef AM_SERVO_H
#define AM_SERVO_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define AM_SERVO_COUNT 2
#define AM_SERVO_FRAME_US 20000u      /* 50 Hz */

typedef struct {
  float centre_us[AM_SERVO_COUNT];
  float gain_us_per_rad[AM_SERVO_COUNT];
  float min_rad[AM_SERVO_COUNT], max_rad[AM_SERVO_COUNT];
  float min_us, max_us;
} am_servo_params_t;

void am_servo_params_default(am_servo_params_t *p);
/* The pulse (us) for servo `index` (0 or 1) at `angle_rad`; a non-finite angle gives the
 * centre pulse. */
uint16_t am_servo_pulse_us(const am_servo_params_t *p, int index, float angle_rad);

#ifdef __cplusplus
}
#endif

#endif /* AM_SERVO_H */

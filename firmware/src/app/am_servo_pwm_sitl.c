/*
 * am_servo_pwm_sitl.c - the servo output of a software-in-the-loop build: no timer; the
 * pulses are what amapp.s1Us / s2Us log (am_app.c keeps them).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 */
#include <stdint.h>

#include "am_app.h"

void amServoPwmInit(void) {
}

void amServoPwmSet(int index, uint16_t pulse_us) {
  (void)index;
  (void)pulse_us;
}

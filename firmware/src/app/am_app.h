/*
 * am_app.h - what the app task shares with the out-of-tree controller.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 */
#ifndef AM_APP_H
#define AM_APP_H

#include <stdint.h>

/* The augmentation torque (N*m, body) in force at now_us (zero after amapp.timeoutMs) and
 * the seq of the packet that carried it. Safe to call from the stabilizer task. */
void amAppTorque(uint64_t now_us, float out[3], uint16_t *seq);

/* amapp.controller: AM_CONTROLLER_PI (0) or AM_CONTROLLER_GEOMETRIC (1). */
extern uint8_t amControllerChoice;

/* The servo outputs (am_servo_pwm_*.c): init the timers, set one pulse (us). */
void amServoPwmInit(void);
void amServoPwmSet(int index, uint16_t pulse_us);

#endif /* AM_APP_H */

/*
 * am_host_abi.c - host library only: the struct sizes, so the Python binding
 * (aerial_manipulator.firmware_app.claw) can refuse a layout it does not match.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 */
#include <stdint.h>

#include "am_control.h"
#include "am_rx.h"
#include "am_servo.h"

void am_abi_sizes(uint32_t out[7]) {
  out[0] = (uint32_t)sizeof(am_params_t);
  out[1] = (uint32_t)sizeof(am_control_t);
  out[2] = (uint32_t)sizeof(am_state_t);
  out[3] = (uint32_t)sizeof(am_setpoint_t);
  out[4] = (uint32_t)sizeof(am_output_t);
  out[5] = (uint32_t)sizeof(am_rx_t);
  out[6] = (uint32_t)sizeof(am_servo_params_t);
}

/*
 * am_sitl_compat.h - what the app's sources take from upstream firmware headers and the
 * SITL fork (about 2.5 years older) spells differently; force-included into the app's files
 * only, by aerial_manipulator.crazyflie.sitl_build.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * setpoint_mode_t: upstream names the type of setpoint_t.mode; the fork declares the
 * member as an anonymous struct of the same fields (x, y, z, roll, pitch, yaw, quat).
 */
#ifndef AM_SITL_COMPAT_H
#define AM_SITL_COMPAT_H

#include "stabilizer_types.h"

typedef __typeof__(((setpoint_t *)0)->mode) setpoint_mode_t;

#endif /* AM_SITL_COMPAT_H */

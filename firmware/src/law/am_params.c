/*
 * am_params.c - the law's constants from the generated am_vehicle_config.h.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * am_vehicle_config.h is written from config/vehicle.yaml by firmware/tools/gen_config.py
 * (the build runs it); nothing numeric about the vehicle is typed here.
 */
#include "am_control.h"

#include <string.h>

#include "am_vehicle_config.h"

#define AM_LEVEL_DESCENT_M_S_DEFAULT 0.3f

#define COPY(dst, init) do { const float v_[] = init; memcpy((dst), v_, sizeof(v_)); } while (0)

void am_params_default(am_params_t *p) {
  memset(p, 0, sizeof(*p));
  p->dt = AM_CFG_DT_S;
  p->pos_every = AM_CFG_POS_EVERY;
  COPY(p->k_p1, AM_CFG_K_P1);
  COPY(p->k_i1, AM_CFG_K_I1);
  COPY(p->k_p2, AM_CFG_K_P2);
  COPY(p->k_i2, AM_CFG_K_I2);
  COPY(p->k_d, AM_CFG_K_D);
  COPY(p->rate_ilimit, AM_CFG_RATE_ILIMIT);
  COPY(p->att_ilimit, AM_CFG_ATT_ILIMIT);
  COPY(p->pos_kp, AM_CFG_POS_KP);
  COPY(p->pos_ki, AM_CFG_POS_KI);
  COPY(p->pos_kd, AM_CFG_POS_KD);
  COPY(p->pos_ilimit, AM_CFG_POS_ILIMIT);
  p->pos_band_m = AM_CFG_POS_BAND_M;
  p->tan_tilt = AM_CFG_TAN_TILT;
  p->mass_kg = AM_CFG_MASS_KG;
  p->gravity = AM_CFG_GRAVITY;
  p->max_thrust_n = AM_CFG_MAX_THRUST_N;
  COPY(p->geo_kx, AM_CFG_GEO_KX);
  COPY(p->geo_kv, AM_CFG_GEO_KV);
  COPY(p->geo_kr, AM_CFG_GEO_KR);
  COPY(p->geo_kw, AM_CFG_GEO_KW);
  COPY(p->inertia, AM_CFG_INERTIA);
  p->level_descent_m_s = AM_LEVEL_DESCENT_M_S_DEFAULT;
  COPY(p->mix_inv, AM_CFG_MIX_INV);
  COPY(p->mix_fwd, AM_CFG_MIX_FWD);
  p->u_min = AM_CFG_U_MIN;
  p->u_max = AM_CFG_U_MAX;
  p->thrust_min = AM_CFG_THRUST_MIN;
  p->thrust_max = AM_CFG_THRUST_MAX;
}

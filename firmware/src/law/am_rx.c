/*
 * am_rx.c - the augmentation packet receiver (see am_rx.h; the rules are those of
 * aerial_manipulator/crazyflie/appchannel_packet.py, numbered there).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 */
#include "am_rx.h"

#include <math.h>
#include <string.h>

void am_rx_init(am_rx_t *rx, uint32_t timeout_ms) {
  memset(rx, 0, sizeof(*rx));
  rx->timeout_us = (timeout_ms < 1u ? 1u : timeout_ms) * 1000u;
}

float am_half_to_float(uint16_t h) {
  const uint32_t sign = (uint32_t)(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1Fu;
  uint32_t mant = h & 0x3FFu;
  uint32_t bits;
  if (exp == 0x1Fu) {                           /* inf / nan */
    bits = sign | 0x7F800000u | (mant << 13);
  } else if (exp != 0u) {                       /* normal */
    bits = sign | ((exp + 112u) << 23) | (mant << 13);
  } else if (mant == 0u) {                      /* zero */
    bits = sign;
  } else {                                      /* subnormal: normalise */
    uint32_t e = 113u;
    while ((mant & 0x400u) == 0u) {
      mant <<= 1;
      e--;
    }
    bits = sign | (e << 23) | ((mant & 0x3FFu) << 13);
  }
  float f;
  memcpy(&f, &bits, sizeof(f));
  return f;
}

int am_seq_is_newer(uint16_t seq, uint16_t last) {
  const uint16_t d = (uint16_t)(seq - last);
  return d > 0u && d < 32768u;
}

static uint16_t u16le(const uint8_t *b) {
  return (uint16_t)(b[0] | (b[1] << 8));
}

static int older_than(uint64_t now_us, uint64_t then_us, uint32_t timeout_us) {
  return (int64_t)(now_us - then_us) > (int64_t)timeout_us;
}

static size_t write_ack(uint8_t ack[AM_RX_ACK_SIZE], uint16_t seq, uint8_t status) {
  ack[0] = AM_RX_VERSION;
  ack[1] = AM_RX_TYPE_ACK;
  ack[2] = (uint8_t)(seq & 0xFFu);
  ack[3] = (uint8_t)(seq >> 8);
  ack[4] = status;
  return AM_RX_ACK_SIZE;
}

/* Rule 1: 1 if the packet is a well-formed version-1 command with finite torque. */
static int well_formed(const uint8_t *d, size_t len, float torque[3]) {
  if (len != AM_RX_COMMAND_SIZE || d[0] != AM_RX_VERSION || d[1] != AM_RX_TYPE_COMMAND) {
    return 0;
  }
  if (d[4] & (uint8_t)~(AM_RX_FLAG_TORQUE | AM_RX_FLAG_SERVOS | AM_RX_FLAG_ACK)) {
    return 0;
  }
  for (int i = 0; i < 3; i++) {
    torque[i] = am_half_to_float(u16le(d + 5 + 2 * i));
    if (!isfinite(torque[i])) {
      return 0;
    }
  }
  return 1;
}

size_t am_rx_receive(am_rx_t *rx, const uint8_t *d, size_t len, uint64_t now_us,
                     uint8_t ack_out[AM_RX_ACK_SIZE]) {
  float torque[3];
  if (!well_formed(d, len, torque)) {
    rx->refused++;
    if (len >= 4u && d[0] == AM_RX_VERSION && d[1] == AM_RX_TYPE_COMMAND) {
      return write_ack(ack_out, u16le(d + 2), AM_RX_ACK_REFUSED);
    }
    return 0;
  }
  const uint16_t seq = u16le(d + 2);
  const uint8_t flags = d[4];
  const int stale = !rx->has_seq || older_than(now_us, rx->last_us, rx->timeout_us);
  if (!stale && !am_seq_is_newer(seq, rx->last_seq)) {      /* rule 2 */
    rx->refused++;
    return 0;
  }
  uint8_t status = 0;
  if (!rx->has_torque || older_than(now_us, rx->torque_us, rx->timeout_us)) {
    status |= AM_RX_ACK_TORQUE_TIMED_OUT;
  }
  rx->has_seq = 1;
  rx->last_seq = seq;
  rx->last_us = now_us;
  rx->accepted++;
  if (flags & AM_RX_FLAG_TORQUE) {                          /* rule 3 */
    am_rx_hold_torque(rx, torque, now_us);
    rx->torque_seq = seq;
    status |= AM_RX_ACK_TORQUE_APPLIED;
  }
  if (flags & AM_RX_FLAG_SERVOS) {                          /* rule 5 */
    rx->servo_rad[0] = (float)(int16_t)u16le(d + 11) * AM_RX_SERVO_RAD_PER_COUNT;
    rx->servo_rad[1] = (float)(int16_t)u16le(d + 13) * AM_RX_SERVO_RAD_PER_COUNT;
    rx->has_servo = 1;
    status |= AM_RX_ACK_SERVOS_COMMANDED;
  }
  if (flags & AM_RX_FLAG_ACK) {                             /* rule 6 */
    return write_ack(ack_out, seq, status);
  }
  return 0;
}

void am_rx_hold_torque(am_rx_t *rx, const float torque[3], uint64_t now_us) {
  memcpy(rx->torque, torque, 3 * sizeof(float));
  rx->torque_us = now_us;
  rx->has_torque = 1;
}

int am_rx_torque(const am_rx_t *rx, uint64_t now_us, float out[3]) {
  const int held = rx->has_torque && !older_than(now_us, rx->torque_us, rx->timeout_us);
  for (int i = 0; i < 3; i++) {
    out[i] = held ? rx->torque[i] : 0.0f;
  }
  return held;
}

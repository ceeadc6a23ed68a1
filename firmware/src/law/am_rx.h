/*
 * am_rx.h - the vehicle side of the augmentation packet (app channel), plain C.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * Rules 1-6 of aerial_manipulator/crazyflie/appchannel_packet.py, version 1, byte for byte:
 * command 15 bytes little-endian (u8 version = 1, u8 type = 0x01, u16 seq, u8 flags,
 * 3 x binary16 torque N*m body, 2 x i16 servo 1e-4 rad); ack 5 bytes (version, type 0x02,
 * u16 seq, u8 status). Times are microseconds of the vehicle clock. No firmware header.
 */
#ifndef AM_RX_H
#define AM_RX_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define AM_RX_VERSION 1u
#define AM_RX_TYPE_COMMAND 0x01u
#define AM_RX_TYPE_ACK 0x02u
#define AM_RX_COMMAND_SIZE 15u
#define AM_RX_ACK_SIZE 5u
#define AM_RX_FLAG_TORQUE 0x01u
#define AM_RX_FLAG_SERVOS 0x02u
#define AM_RX_FLAG_ACK 0x04u
#define AM_RX_ACK_TORQUE_APPLIED 0x01u
#define AM_RX_ACK_SERVOS_COMMANDED 0x02u
#define AM_RX_ACK_REFUSED 0x04u
#define AM_RX_ACK_TORQUE_TIMED_OUT 0x08u
#define AM_RX_SERVO_RAD_PER_COUNT 1e-4f
#define AM_RX_TIMEOUT_MS_DEFAULT 100u

typedef struct {
  uint32_t timeout_us;       /* rule 2 (stale link) and rule 4 (torque hold), us */
  float torque[3];           /* last valid torque, N*m, body */
  uint64_t torque_us;        /* its arrival */
  uint16_t torque_seq;       /* the seq that carried it (log amctl.seq) */
  uint8_t has_torque;
  uint8_t has_seq;
  uint8_t has_servo;
  uint16_t last_seq;         /* last accepted seq */
  uint64_t last_us;          /* its arrival */
  float servo_rad[2];        /* last servo command, body-relative rad (not clamped here) */
  uint32_t accepted, refused;
} am_rx_t;

void am_rx_init(am_rx_t *rx, uint32_t timeout_ms);
/* Handle one packet at now_us; writes the ack into ack_out and returns its length
 * (AM_RX_ACK_SIZE), or 0 when no ack is due. rx->accepted / rx->refused count packets. */
size_t am_rx_receive(am_rx_t *rx, const uint8_t *data, size_t len, uint64_t now_us,
                     uint8_t ack_out[AM_RX_ACK_SIZE]);
/* Hold `torque` from now_us on, as a valid packet's torque is held (rule 3); for a torque
 * source that is not a packet (the simulator's in-process graph). */
void am_rx_hold_torque(am_rx_t *rx, const float torque[3], uint64_t now_us);
/* The torque to add at now_us: the last valid one, zero once older than the timeout (rule 4).
 * Returns 1 while it is held, 0 when zero. */
int am_rx_torque(const am_rx_t *rx, uint64_t now_us, float out[3]);
/* IEEE binary16 bits -> float (exact). */
float am_half_to_float(uint16_t h);
/* Rule 2: 0 < (seq - last) mod 65536 < 32768. */
int am_seq_is_newer(uint16_t seq, uint16_t last);

#ifdef __cplusplus
}
#endif

#endif /* AM_RX_H */

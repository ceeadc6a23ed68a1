"""The augmentation packet: torque + servo commands to the vehicle over the app channel.

The stock Crazyflie firmware has no torque input, so the bridge talks to an out-of-tree
controller app on the vehicle through the app channel (CRTP port 13, channel 2, ≤ 30 bytes
a packet). One :class:`AugmentationCommand` goes up per control tick; the app answers with
an :class:`AugmentationAck` when asked to. Little-endian throughout.

Command, host → vehicle, version 1, 15 bytes
--------------------------------------------
====== ==== ======= ==========================================================================
offset size type    field
====== ==== ======= ==========================================================================
0      1    u8      ``version`` = 1
1      1    u8      ``type`` = 0x01 (command)
2      2    u16     ``seq``: +1 per packet, wraps at 65536
4      1    u8      ``flags``: bit 0 torque valid, bit 1 servos valid, bit 2 ack requested;
                    bits 3–7 zero
5      6    3×f16   augmentation torque τ_x, τ_y, τ_z, N·m, body frame ``base_link`` (x
                    forward, y left, z up; τ_y > 0 pitches the nose down), IEEE binary16
11     4    2×i16   servo commands joint1, joint2: body-relative angles, 1e-4 rad per count
                    (±3.2767 rad); 0 = hanging straight down, > 0 swings the link backward
                    (about +y_B) — the conventions of :mod:`aerial_manipulator.model.manipulator`
====== ==== ======= ==========================================================================

Ack, vehicle → host, version 1, 5 bytes: ``version`` = 1, ``type`` = 0x02, ``seq`` (u16, of
the command acknowledged), ``status`` (u8: bit 0 torque applied, bit 1 servos commanded,
bit 2 the command was refused, bit 3 the torque had timed out before this packet).

What the vehicle app must do
----------------------------
1. Accept a packet only if its length is 15, ``version`` is 1, ``type`` is 1 and the reserved
   flag bits are zero; otherwise drop it (and, if it could read ``seq``, ack with bit 2).
2. Accept only a newer ``seq``: ``0 < (seq − last) mod 65536 < 32768``; after its own
   timeout any ``seq`` is accepted (a restarted host starts again at 0).
3. Torque valid: hold τ_aug and **add it to the body moment the attitude controller
   commands, every control cycle, before power distribution** (motor mixing). Include it in
   the logged commanded moment (the host's ``control/moment`` says "augmentation included").
4. **Drop τ_aug to zero when no valid torque arrived for its timeout** (param
   ``amapp.timeoutMs``, default 100 ms), independently of the host's own timeout.
5. Servos valid: command each servo to its angle, clamped to the servo's travel; hold the
   last command (no timeout: an arm that falls limp is worse than one that holds still).
6. Ack requested: answer with an ack carrying the same ``seq``.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from aerial_manipulator.checks import finite_array
from aerial_manipulator.errors import InputError

VERSION = 1
TYPE_COMMAND = 0x01
TYPE_ACK = 0x02
FLAG_TORQUE_VALID = 0x01
FLAG_SERVOS_VALID = 0x02
FLAG_ACK_REQUESTED = 0x04
ACK_TORQUE_APPLIED = 0x01
ACK_SERVOS_COMMANDED = 0x02
ACK_REFUSED = 0x04
ACK_TORQUE_TIMED_OUT = 0x08
SERVO_RAD_PER_COUNT = 1e-4
TORQUE_LIMIT_NM = 65504.0          # largest finite binary16
_COMMAND = struct.Struct('<BBHBeeehh')
_ACK = struct.Struct('<BBHB')
COMMAND_SIZE = _COMMAND.size
ACK_SIZE = _ACK.size


@dataclass(frozen=True)
class AugmentationCommand:
    """One command packet's content (see the module docstring for the layout).

    ``torque_nm`` (3,) N·m body frame; ``servo_rad`` (2,) body-relative rad; the ``*_valid``
    flags say which of the two the vehicle should act on.
    """

    seq: int
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    servo_rad: tuple[float, float] = (0.0, 0.0)
    torque_valid: bool = True
    servos_valid: bool = True
    ack_requested: bool = False


@dataclass(frozen=True)
class AugmentationAck:
    """An ack: the ``seq`` acknowledged and the app's status bits."""

    seq: int
    status: int


def encode_command(cmd: AugmentationCommand) -> bytes:
    """The 15-byte packet of ``cmd``; raises InputError for values the layout cannot carry."""
    torque = finite_array('torque_nm', cmd.torque_nm, (3,))
    servo = finite_array('servo_rad', cmd.servo_rad, (2,))
    if not 0 <= int(cmd.seq) <= 0xFFFF or int(cmd.seq) != cmd.seq:
        raise InputError(f'seq must be an integer in [0, 65535], got {cmd.seq!r}')
    if np.any(np.abs(torque) > TORQUE_LIMIT_NM):
        raise InputError(f'torque_nm exceeds ±{TORQUE_LIMIT_NM} N·m: {torque.tolist()}')
    counts = np.round(servo / SERVO_RAD_PER_COUNT)
    if np.any(np.abs(counts) > 32767):
        raise InputError(f'servo_rad exceeds ±{32767 * SERVO_RAD_PER_COUNT} rad: '
                         f'{servo.tolist()}')
    flags = ((FLAG_TORQUE_VALID if cmd.torque_valid else 0)
             | (FLAG_SERVOS_VALID if cmd.servos_valid else 0)
             | (FLAG_ACK_REQUESTED if cmd.ack_requested else 0))
    return _COMMAND.pack(VERSION, TYPE_COMMAND, int(cmd.seq), flags, *torque.tolist(),
                         *(int(c) for c in counts))


def _check_header(data: bytes, size: int, kind: int) -> None:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InputError(f'packet must be bytes, got {type(data).__name__}')
    if len(data) != size:
        raise InputError(f'packet must be {size} bytes, got {len(data)}')
    if data[0] != VERSION:
        raise InputError(f'packet version must be {VERSION}, got {data[0]}')
    if data[1] != kind:
        raise InputError(f'packet type must be {kind:#04x}, got {data[1]:#04x}')


def decode_command(data: bytes) -> AugmentationCommand:
    """Parse a command packet; raises InputError naming what is wrong with it."""
    _check_header(data, COMMAND_SIZE, TYPE_COMMAND)
    _, _, seq, flags, tx, ty, tz, s1, s2 = _COMMAND.unpack(bytes(data))
    if flags & ~(FLAG_TORQUE_VALID | FLAG_SERVOS_VALID | FLAG_ACK_REQUESTED):
        raise InputError(f'packet flags has reserved bits set: {flags:#04x}')
    if not all(math.isfinite(v) for v in (tx, ty, tz)):
        raise InputError(f'packet torque is not finite: {(tx, ty, tz)}')
    return AugmentationCommand(seq, (tx, ty, tz), (s1 * SERVO_RAD_PER_COUNT,
                                                   s2 * SERVO_RAD_PER_COUNT),
                               bool(flags & FLAG_TORQUE_VALID), bool(flags & FLAG_SERVOS_VALID),
                               bool(flags & FLAG_ACK_REQUESTED))


def encode_ack(ack: AugmentationAck) -> bytes:
    """The 5-byte ack packet."""
    if not 0 <= int(ack.seq) <= 0xFFFF or not 0 <= int(ack.status) <= 0x0F:
        raise InputError(f'ack seq/status out of range: {ack!r}')
    return _ACK.pack(VERSION, TYPE_ACK, int(ack.seq), int(ack.status))


def decode_ack(data: bytes) -> AugmentationAck:
    """Parse an ack packet; raises InputError naming what is wrong with it."""
    _check_header(data, ACK_SIZE, TYPE_ACK)
    _, _, seq, status = _ACK.unpack(bytes(data))
    return AugmentationAck(seq, status)


def seq_is_newer(seq: int, last: int) -> bool:
    """Rule 2 of the module docstring: ``seq`` is newer than ``last`` modulo 2^16."""
    return 0 < (int(seq) - int(last)) % 65536 < 32768

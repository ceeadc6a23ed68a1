"""The vehicle app's side of the augmentation packet, as the simulated firmware runs it.

:class:`AugmentationReceiver` applies rules 1–6 of
:mod:`aerial_manipulator.crazyflie.appchannel_packet`: it accepts valid, newer packets,
holds the torque until its timeout, holds the servo command, and builds the ack. A real
vehicle app does the same in C; the virtual Crazyflie's simulator backend uses this one.
Times in s (vehicle clock).

:func:`servo_pulse_us` is the app's angle → pulse (``firmware/src/law/am_servo.c``), whose
result the app logs as ``amapp.s1Us`` / ``amapp.s2Us``.
"""
from __future__ import annotations

import math

import numpy as np

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.errors import InputError


def servo_pulse_us(vehicle, index: int, angle_rad: float) -> int:
    """The pulse (µs) the app drives servo ``index`` (0: joint1, 1: joint2) with for a
    body-relative ``angle_rad``: the angle clamped to ``manipulator.jointN_limits_rad``
    (a non-finite one is 0), ``centre_us + gain_us_per_rad · angle`` rounded half away from
    zero, clamped to [``min_us``, ``max_us``] (``servo_pwm`` of the vehicle config) — in
    float32 with C's ``roundf``, as the app computes it."""
    f32 = np.float32
    pwm = vehicle.servo_pwm
    lo, hi = (vehicle.manipulator.joint1_limits_rad, vehicle.manipulator.joint2_limits_rad)[index]
    a = f32(angle_rad) if np.isfinite(angle_rad) else f32(0.0)
    a = min(max(a, f32(lo)), f32(hi))
    x = f32(pwm.centre_us[index]) + f32(pwm.gain_us_per_rad[index]) * a
    us = math.copysign(math.floor(abs(float(x)) + 0.5), float(x))
    return int(min(max(us, pwm.min_us), pwm.max_us))


def servo_angle_rad(vehicle, index: int, pulse_us: float) -> float:
    """The body-relative angle, rad, a pulse stands for: the inverse of ``centre + gain ·
    angle`` (to within one pulse step, 1 / gain_us_per_rad rad)."""
    pwm = vehicle.servo_pwm
    return (float(pulse_us) - pwm.centre_us[index]) / pwm.gain_us_per_rad[index]


class AugmentationReceiver:
    """Receiver state: last torque (N·m, body), its arrival time, last servo command (rad)."""

    def __init__(self, *, timeout_s: float = 0.1) -> None:
        self.timeout_s = positive_scalar('timeout_s', timeout_s)
        self.reset()

    def reset(self) -> None:
        self._torque = np.zeros(3)
        self._torque_t = -np.inf
        self._last_seq: int | None = None
        self._last_t = -np.inf
        self.servo_rad: np.ndarray | None = None
        self.accepted = 0
        self.refused = 0
        self.last_seq_applied: int | None = None

    def _timed_out(self, t_s: float) -> bool:
        return t_s - self._torque_t > self.timeout_s

    def torque(self, t_s: float) -> np.ndarray:
        """The augmentation torque to add at time ``t_s``: zero once it is older than timeout."""
        return np.zeros(3) if self._timed_out(t_s) else self._torque.copy()

    def receive(self, data: bytes, t_s: float) -> bytes | None:
        """Handle one app-channel packet at ``t_s``; return the ack to send, or None."""
        try:
            cmd = ap.decode_command(data)
        except InputError:
            self.refused += 1
            if len(data) >= 4 and data[0] == ap.VERSION and data[1] == ap.TYPE_COMMAND:
                seq = int.from_bytes(bytes(data[2:4]), 'little')
                return ap.encode_ack(ap.AugmentationAck(seq, ap.ACK_REFUSED))
            return None
        stale_link = t_s - self._last_t > self.timeout_s
        if self._last_seq is not None and not stale_link and \
                not ap.seq_is_newer(cmd.seq, self._last_seq):
            self.refused += 1                      # duplicate or out of order
            return None
        status = ap.ACK_TORQUE_TIMED_OUT if self._timed_out(t_s) else 0
        self._last_seq, self._last_t = cmd.seq, t_s
        self.accepted += 1
        self.last_seq_applied = cmd.seq
        if cmd.torque_valid:
            self._torque = np.asarray(cmd.torque_nm, dtype=float)
            self._torque_t = t_s
            status |= ap.ACK_TORQUE_APPLIED
        if cmd.servos_valid:
            self.servo_rad = np.asarray(cmd.servo_rad, dtype=float)
            status |= ap.ACK_SERVOS_COMMANDED
        if cmd.ack_requested:
            return ap.encode_ack(ap.AugmentationAck(cmd.seq, status))
        return None

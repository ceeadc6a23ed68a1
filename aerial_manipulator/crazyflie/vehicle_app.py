"""The vehicle app's side of the augmentation packet, as the simulated firmware runs it.

:class:`AugmentationReceiver` applies rules 1–6 of
:mod:`aerial_manipulator.crazyflie.appchannel_packet`: it accepts valid, newer packets,
holds the torque until its timeout, holds the servo command, and builds the ack. A real
vehicle app does the same in C; the virtual Crazyflie's simulator backend uses this one.
Times in s (vehicle clock).
"""
from __future__ import annotations

import numpy as np

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.crazyflie import appchannel_packet as ap
from aerial_manipulator.errors import InputError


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

"""The vehicle app's C receiver (``firmware/src/law/am_rx.c``) behind the interface of
:class:`~aerial_manipulator.crazyflie.vehicle_app.AugmentationReceiver`.

The virtual Crazyflie's simulator backend uses this one when the simulator flies the C
(``firmware_impl: c``), so app-channel packets go through the same bytes-in / ack-out code as
on the vehicle. Times in s (vehicle clock) are rounded to whole µs for the C.
"""
from __future__ import annotations

import numpy as np

from aerial_manipulator.checks import positive_scalar
from aerial_manipulator.firmware_app import claw


class CAugmentationReceiver:
    """``receive(data, t_s)``, ``torque(t_s)``, ``servo_rad``, ``accepted``, ``refused``,
    ``last_seq_applied``, ``timeout_s`` — as the Python receiver, computed by the C."""

    def __init__(self, lib, *, timeout_s: float = 0.1) -> None:
        self._c = claw.CReceiver(lib, 100)
        self.timeout_s = timeout_s

    @property
    def timeout_s(self) -> float:
        return self._c.rx.timeout_us * 1e-6

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self._c.rx.timeout_us = int(round(positive_scalar('timeout_s', value) * 1e6))

    def reset(self) -> None:
        timeout_us = self._c.rx.timeout_us
        self._c.lib.am_rx_init(claw.C.byref(self._c.rx), 1)
        self._c.rx.timeout_us = timeout_us

    def receive(self, data: bytes, t_s: float) -> bytes | None:
        return self._c.receive(data, _us(t_s))

    def torque(self, t_s: float) -> np.ndarray:
        return np.array(self._c.torque(_us(t_s)), dtype=float)

    @property
    def servo_rad(self) -> np.ndarray | None:
        s = self._c.servo_rad
        return None if s is None else np.array(s, dtype=float)

    @property
    def accepted(self) -> int:
        return self._c.rx.accepted

    @property
    def refused(self) -> int:
        return self._c.rx.refused

    @property
    def last_seq_applied(self) -> int | None:
        return self._c.rx.last_seq if self._c.rx.has_seq else None


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))

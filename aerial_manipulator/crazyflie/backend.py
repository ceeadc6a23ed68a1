"""What the virtual Crazyflie needs from the vehicle behind it: the backend interface.

:class:`~aerial_manipulator.crazyflie.virtual.VirtualCrazyflie` speaks CRTP; everything it
answers about the vehicle (log variables, parameters, the effect of setpoints, poses, app
packets and arming) comes from an object with the methods of :class:`VehicleBackend`.
:mod:`aerial_manipulator.crazyflie.sim_backend` binds it to the simulator. Calls come from
the virtual Crazyflie's one thread, in time order; ``advance`` is called before every
group of reads.

Units follow the Crazyflie firmware's log/param conventions on the wire (they are what a
real vehicle sends); the backend converts to and from SI at its edge.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np


@dataclass(frozen=True)
class LogVariable:
    """A log TOC variable ``group.name`` stored as C type ``ctype`` ('float', 'uint16_t', ...)."""

    group: str
    name: str
    ctype: str


@dataclass(frozen=True)
class ParamVariable:
    """A param TOC variable ``group.name`` of C type ``ctype``; ``read_only`` refuses writes."""

    group: str
    name: str
    ctype: str
    read_only: bool = False


@dataclass(frozen=True)
class Setpoint:
    """A commander setpoint as decoded from CRTP.

    ``kind`` is 'stop' (motors off), 'position' (``values`` = x, y, z m world, yaw rad),
    'velocity' (vx, vy, vz m/s world, yaw rate rad/s), 'hover' (vx, vy m/s body, yaw rate
    rad/s, z m) or 'rpyt' (roll rad, pitch rad nose-down positive, yaw rate rad/s, thrust
    0–65535 of the legacy commander; all zero = the thrust-lock release).
    """

    kind: str
    values: tuple[float, ...] = ()


class VehicleBackend(Protocol):
    """The vehicle behind a virtual Crazyflie. Times in s since the backend started."""

    log_variables: Sequence[LogVariable]
    param_variables: Sequence[ParamVariable]

    def time_s(self) -> float:
        """Vehicle (simulation) time, s."""

    def advance(self, t_s: float) -> None:
        """Run the vehicle up to time ``t_s`` (no-op if already there)."""

    def read_log(self, index: int) -> float:
        """Current value of ``log_variables[index]`` in its wire units."""

    def get_param(self, index: int) -> float:
        """Current value of ``param_variables[index]``."""

    def set_param(self, index: int, value: float) -> None:
        """Write ``param_variables[index]`` (never called for read-only ones)."""

    def setpoint(self, sp: Setpoint) -> None:
        """A commander setpoint arrived (its arrival time is ``time_s()``)."""

    def external_pose(self, position_m: np.ndarray, quaternion_xyzw: np.ndarray | None) -> None:
        """A mocap pose arrived: position (3,) m world, quaternion (x, y, z, w) or None."""

    def app_packet(self, data: bytes) -> bytes | None:
        """An app-channel packet arrived; return the app's answer packet or None."""

    def request_arming(self, arm: bool) -> bool:
        """Arm or disarm through the supervisor; True if the request was accepted."""

    def emergency_stop(self) -> None:
        """Stop the motors now and lock until restarted."""

    def supervisor_bits(self) -> int:
        """The supervisor state bitfield (see protocol.SupervisorBit)."""

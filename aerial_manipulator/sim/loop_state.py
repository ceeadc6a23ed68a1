"""The Python faces of the compiled vehicle loop's state (:mod:`.compiled`).

* :class:`LoopPlant` — the :class:`~aerial_manipulator.sim.physics.Plant` whose rotor, servo
  and divergence state are views into the loop's context (``am_sim_t``), so the plant's own
  readouts (``servo_state``, ``rotor_speed``, ``diverged``) and commands work unchanged;
* :class:`LoopFirmware` — the firmware model's attributes and methods that callers use
  (supervisor ``state``, ``moment``, ``telemetry(t)``, ``arm``, ``receive_*``), read from and
  written to the context;
* :class:`Rows` — a call's IMU samples / poses / logs as the bytes of their doubles, whose
  rows become :class:`~.sensors.ImuSample` / :class:`~.sensors.MocapPose` /
  :class:`~.firmware.Telemetry` only when read (:func:`imu_sample`, :func:`pose`,
  :func:`telemetry`).
"""
from __future__ import annotations

import ctypes as C
import math
import struct
from collections.abc import Sequence

import numpy as np

from aerial_manipulator.sim import loop_native as native
from aerial_manipulator.sim.firmware import STATES, Telemetry
from aerial_manipulator.sim.physics import Plant
from aerial_manipulator.sim.sensors import ImuSample, MocapPose

KINDS = {'position': 0, 'attitude': 1, 'arm': 2, 'ff': 3, 'l1': 4}   # am_sim_loop.h AM_UP_*


class Rows(Sequence):
    """Rows of doubles (``bytes``) shown as objects built on access; ``kind`` is one of
    :data:`IMU_ROWS`, :data:`POSE_ROWS`, :data:`LOG_ROWS` (row layout, object maker)."""

    __slots__ = ('_data', '_fmt', '_make')

    def __init__(self, data: bytes, kind: tuple) -> None:
        self._data = data
        self._fmt, self._make = kind

    def __len__(self) -> int:
        return len(self._data) // self._fmt.size

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f'row {i} of {n}')
        return self._make(self._fmt.unpack_from(self._data, (i % n) * self._fmt.size))

    def __iter__(self):
        return map(self._make, self._fmt.iter_unpack(self._data))

    def __repr__(self) -> str:
        return repr(list(self))


def imu_sample(r) -> ImuSample:
    """An IMU row (stamp s, gyro rad/s, accel m/s², body) as the Python sensors give it."""
    return ImuSample(r[0], (r[1], r[2], r[3]), (r[4], r[5], r[6]))


def pose(r) -> MocapPose:
    """A pose row (stamp s, position m world, quaternion x, y, z, w)."""
    return MocapPose(r[0], (r[1], r[2], r[3]), (r[4], r[5], r[6], r[7]))


def telemetry(r) -> Telemetry:
    """A log row (the layout of ``am_sim_telemetry``) as :class:`Firmware.telemetry` gives it."""
    v = [tuple(r[i:i + 3]) for i in range(8, 26, 3)]
    return Telemetry(r[0], tuple(r[1:4]), tuple(r[4:8]), *v, r[26], tuple(r[27:30]),
                     tuple(r[30:33]), tuple(r[33:36]), tuple(r[36:39]), STATES[int(r[39])])


IMU_ROWS = (struct.Struct(f'={native.IMU}d'), imu_sample)
POSE_ROWS = (struct.Struct(f'={native.POSE}d'), pose)
LOG_ROWS = (struct.Struct(f'={native.TEL}d'), telemetry)


def view(ctx, name: str) -> np.ndarray:
    return np.ctypeslib.as_array(getattr(ctx, name))


class _ViewAttr:
    """A plant attribute kept in the loop's context: reads give a live numpy view, writes
    copy the values in (so :class:`Plant`'s own code works on the loop's state)."""

    def __set_name__(self, owner, name: str) -> None:
        self.field = name.lstrip('_')          # the am_sim_t field of the same name

    def __get__(self, obj, owner=None):
        return self if obj is None else obj._views[self.field]

    def __set__(self, obj, value) -> None:
        obj._views[self.field][:] = value


class LoopPlant(Plant):
    """:class:`Plant` whose rotor, servo and divergence state live in the loop's context."""

    rotor_speed = _ViewAttr()
    _rotor_cmd = _ViewAttr()
    _servo_angle = _ViewAttr()
    _servo_rate = _ViewAttr()
    _servo_cmd = _ViewAttr()

    def __init__(self, ctx, vcfg, scfg, *, payload_kg: float = 0.0) -> None:
        self._ctx = ctx
        self._views = {n: view(ctx, n) for n in ('rotor_speed', 'rotor_cmd', 'servo_angle',
                                                  'servo_rate', 'servo_cmd')}
        super().__init__(vcfg, scfg, payload_kg=payload_kg)

    @property
    def motors_on(self) -> bool:
        return bool(self._ctx.motors_on)

    @motors_on.setter
    def motors_on(self, on: bool) -> None:
        self._ctx.motors_on = int(bool(on))

    @property
    def _diverged(self) -> bool:
        return bool(self._ctx.diverged)

    @_diverged.setter
    def _diverged(self, value: bool) -> None:
        self._ctx.diverged = int(bool(value))

    @property
    def diverged_at_s(self):
        return self._ctx.diverged_at if self._ctx.diverged else None

    @diverged_at_s.setter
    def diverged_at_s(self, value) -> None:
        self._ctx.diverged_at = math.nan if value is None else float(value)


class LoopFirmware:
    """The onboard firmware of the compiled loop, with the attributes and methods of
    :class:`~aerial_manipulator.sim.firmware.Firmware` that callers read (its state lives in
    the loop's context; times are sim time, s)."""

    def __init__(self, lib, ctx, vcfg, scfg) -> None:
        self._lib, self._ctx = lib, ctx
        self._addr = C.addressof(ctx)
        self.vcfg, self.fw = vcfg, scfg.firmware
        self.controller = self.fw.controller
        self._row = (C.c_double * native.TEL)()
        self._v = {n: view(ctx, n) for n in ('attitude_ref', 'moment', 'augmentation',
                                              'feedforward', 'gyro', 'accel', 'arm_command',
                                              'u_sq', 'kal_p', 'kal_v')}

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """Supervisor state, one of :data:`~aerial_manipulator.sim.firmware.STATES`."""
        return STATES[self._ctx.state]

    def motors_on(self) -> bool:
        """True in the states that spin the motors."""
        return self._ctx.state in (2, 3)

    def _t(self, name: str) -> tuple:
        return tuple(self._v[name].tolist())

    attitude_ref = property(lambda self: self._t('attitude_ref'), doc='rad')
    moment = property(lambda self: self._t('moment'), doc='N·m, body, augmentation included')
    augmentation = property(lambda self: self._t('augmentation'), doc='N·m, body')
    feedforward = property(lambda self: self._t('feedforward'), doc="N·m, body ('ff' part)")
    gyro = property(lambda self: self._t('gyro'), doc='rad/s, body, as measured')
    accel = property(lambda self: self._t('accel'), doc='m/s², body, as measured')
    arm_command = property(lambda self: self._t('arm_command'), doc='rad, body-relative')
    thrust_n = property(lambda self: self._ctx.thrust_n, doc='N')
    u_sq = property(lambda self: self._v['u_sq'].tolist(), doc='rad²/s², M1..M4')
    ignored_arm_commands = property(lambda self: self._ctx.ignored_arm_commands)

    def integrators(self) -> tuple[tuple, tuple]:
        """(x_I1 rad, x_I2 rad·s) per axis of the C law's attitude cascade, eq. 3.1."""
        law = self._ctx.law
        return tuple(law.x_i1), tuple(law.x_i2)

    def telemetry(self, time_s: float) -> Telemetry:
        """The current log sample."""
        self._lib.am_sim_telemetry(self._addr, time_s, self._row)
        return telemetry(tuple(self._row))

    def servo_command(self, time_s: float):
        """Servo commands in force (the last received, held for ``arm_command_timeout_s``)."""
        if time_s - self._ctx.arm_command_time > self.fw.arm_command_timeout_s:
            return (0.0, 0.0)
        return self.arm_command

    # --------------------------------------------------------------- commands
    def reset(self, *, position=(0.0, 0.0, 0.0), quaternion=(0.0, 0.0, 0.0, 1.0),
              arm_command=(0.0, 0.0)) -> None:
        """Power-on: disarmed, estimators at the given pose, controllers zeroed."""
        self._lib.am_sim_fw_reset(C.byref(self._ctx), native.D3(*position),
                                  (C.c_double * 4)(*quaternion), (C.c_double * 2)(*arm_command))

    def arm(self, on: bool) -> None:
        """Arm (→ ``idle``) or disarm; ignored for a vehicle whose motors run (Firmware.arm)."""
        if on and self.motors_on():
            return
        self._ctx.state = 1 if on else 0

    def emergency_stop(self) -> None:
        """Motors off, latched until ``arm(True)``."""
        self._ctx.state = STATES.index('stopped')

    def _deliver(self, kind: str, time_s: float, a, b: float = 0.0) -> None:
        a = tuple(map(float, a)) + (0.0,) * (3 - len(a))
        self._lib.am_sim_deliver(C.byref(self._ctx), KINDS[kind], float(time_s),
                                 native.D3(*a), float(b))

    def receive_position_setpoint(self, time_s: float, position, yaw_rad: float) -> None:
        self._deliver('position', time_s, position, yaw_rad)

    def receive_attitude_setpoint(self, time_s: float, attitude_rad, z_m: float) -> None:
        self._deliver('attitude', time_s, attitude_rad, z_m)

    def receive_arm_command(self, time_s: float, angles) -> None:
        self._deliver('arm', time_s, angles)

    def receive_augmentation(self, time_s: float, torque_nm, source: str) -> None:
        self._deliver(source, time_s, torque_nm)

"""ctypes binding of the vehicle app's C law (``firmware/src/law``), built for the host.

:func:`load` builds (:mod:`.native`) and loads the library once per vehicle YAML; the
structures below mirror ``am_control.h``, ``am_rx.h`` and ``am_servo.h`` field for field, and
:func:`load` refuses a library whose struct sizes differ (``am_abi_sizes``). Everything is
float32 as on the vehicle; units and frames are those of ``am_control.h`` (SI, world z up,
body x forward / z up, ZYX Euler with pitch > 0 nose down, quaternion (x, y, z, w)).

* :class:`CController` — one 500 Hz control cycle (``am_control_cycle``) and its pieces.
* :class:`CReceiver` — the app-channel receiver (``am_rx``), times in µs of the vehicle clock.
* :func:`servo_pulse_us` — angle → servo pulse (``am_servo``).
"""
from __future__ import annotations

import ctypes as C
import functools
from pathlib import Path

from aerial_manipulator.errors import ConfigError, InputError
from aerial_manipulator.firmware_app.native import build_library

F3, F4, F9 = C.c_float * 3, C.c_float * 4, C.c_float * 9
CONTROLLERS = {'pi': 0, 'geometric': 1}
MODES = {'position': 0, 'attitude': 1, 'level': 2}


class AmParams(C.Structure):
    _fields_ = ([('dt', C.c_float), ('pos_every', C.c_uint32)]
                + [(n, F3) for n in ('k_p1', 'k_i1', 'k_p2', 'k_i2', 'k_d', 'rate_ilimit',
                                     'att_ilimit', 'pos_kp', 'pos_ki', 'pos_kd', 'pos_ilimit')]
                + [(n, C.c_float) for n in ('pos_band_m', 'tan_tilt', 'mass_kg', 'gravity',
                                            'max_thrust_n')]
                + [(n, F3) for n in ('geo_kx', 'geo_kv', 'geo_kr', 'geo_kw')]
                + [('inertia', F9), ('level_descent_m_s', C.c_float),
                   ('mix_inv', F4 * 4), ('mix_fwd', F4 * 4)]
                + [(n, C.c_float) for n in ('u_min', 'u_max', 'thrust_min', 'thrust_max')])


class AmControl(C.Structure):
    _fields_ = [('x_i1', F3), ('x_i2', F3), ('rate_cmd', F3), ('pos_integral', F3),
                ('held_thrust', C.c_float), ('held_ref', F3)]


class AmState(C.Structure):
    _fields_ = [('pos', F3), ('vel', F3), ('quat', F4), ('euler', F3), ('gyro', F3)]


class AmSetpoint(C.Structure):
    _fields_ = [('mode', C.c_int32), ('a', F3), ('b', C.c_float)]


class AmOutput(C.Structure):
    _fields_ = [('thrust_n', C.c_float), ('moment', F3), ('attitude_ref', F3),
                ('u_sq', F4), ('achieved', F4)]


class AmRx(C.Structure):
    _fields_ = [('timeout_us', C.c_uint32), ('torque', F3), ('torque_us', C.c_uint64),
                ('torque_seq', C.c_uint16), ('has_torque', C.c_uint8),
                ('has_seq', C.c_uint8), ('has_servo', C.c_uint8), ('last_seq', C.c_uint16),
                ('last_us', C.c_uint64), ('servo_rad', C.c_float * 2),
                ('accepted', C.c_uint32), ('refused', C.c_uint32)]


class AmServoParams(C.Structure):
    _fields_ = [('centre_us', C.c_float * 2), ('gain_us_per_rad', C.c_float * 2),
                ('min_rad', C.c_float * 2), ('max_rad', C.c_float * 2),
                ('min_us', C.c_float), ('max_us', C.c_float)]


_STRUCTS = (AmParams, AmControl, AmState, AmSetpoint, AmOutput, AmRx, AmServoParams)
_P = C.POINTER


def _declare(lib) -> None:
    sig = {
        'am_abi_sizes': (None, [C.c_uint32 * 7]),
        'am_params_default': (None, [_P(AmParams)]),
        'am_control_reset': (None, [_P(AmControl)]),
        'am_control_cycle': (None, [_P(AmControl), _P(AmParams), C.c_int32, _P(AmSetpoint),
                                    _P(AmState), F3, C.c_uint32, _P(AmOutput)]),
        'am_pi_update': (None, [_P(AmControl), _P(AmParams), F3, F3, F3, C.c_float, F3]),
        'am_position_update': (C.c_float, [_P(AmControl), _P(AmParams), F3, F3, F3,
                                           C.c_float, C.c_float, C.c_float, F3]),
        'am_geometric_update': (C.c_float, [_P(AmParams), F3, C.c_float, _P(AmState), F3,
                                            F3]),
        'am_mix': (None, [_P(AmParams), C.c_float, F3, F4, F4]),
        'am_euler_from_quat': (None, [F4, F3]),
        'am_rx_init': (None, [_P(AmRx), C.c_uint32]),
        'am_rx_receive': (C.c_size_t, [_P(AmRx), C.c_char_p, C.c_size_t, C.c_uint64,
                                       C.c_uint8 * 5]),
        'am_rx_torque': (C.c_int, [_P(AmRx), C.c_uint64, F3]),
        'am_rx_hold_torque': (None, [_P(AmRx), F3, C.c_uint64]),
        'am_half_to_float': (C.c_float, [C.c_uint16]),
        'am_seq_is_newer': (C.c_int, [C.c_uint16, C.c_uint16]),
        'am_servo_params_default': (None, [_P(AmServoParams)]),
        'am_servo_pulse_us': (C.c_uint16, [_P(AmServoParams), C.c_int, C.c_float]),
    }
    declare(lib, sig)


def declare(lib, signatures: dict) -> None:
    """Set ``restype`` / ``argtypes`` of each ``name: (restype, [argtypes])`` of ``lib``."""
    for name, (res, args) in signatures.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args


@functools.lru_cache(maxsize=8)
def _load_path(path: str):
    lib = C.CDLL(path)
    _declare(lib)
    sizes = (C.c_uint32 * 7)()
    lib.am_abi_sizes(sizes)
    for struct, size in zip(_STRUCTS, sizes):
        if C.sizeof(struct) != size:
            raise ConfigError(f'{path}: {struct.__name__} is {size} bytes in C, '
                              f'{C.sizeof(struct)} in the binding')
    return lib


def load(vehicle=None):
    """The loaded library for ``vehicle`` (a VehicleConfig, a YAML path, or None for
    config/vehicle.yaml), built if needed."""
    return _load_path(str(build_library(vehicle)))


def vec(values, n: int = 3):
    """A ctypes float array of ``n`` values."""
    return (C.c_float * n)(*map(float, values))


class CController:
    """The C law's state and constants; ``controller`` 'pi' or 'geometric'."""

    def __init__(self, lib, controller: str = 'pi', *, level_descent_m_s: float | None = None):
        if controller not in CONTROLLERS:
            raise InputError(f"controller must be one of {list(CONTROLLERS)}, got {controller!r}")
        self.lib, self.controller = lib, CONTROLLERS[controller]
        self.params = AmParams()
        lib.am_params_default(C.byref(self.params))
        if level_descent_m_s is not None:
            self.params.level_descent_m_s = float(level_descent_m_s)
        self.state = AmControl()
        self.out = AmOutput()
        self._sp, self._s = AmSetpoint(), AmState()
        self.reset()

    def reset(self) -> None:
        """Zero the integrators and the held position-loop output."""
        self.lib.am_control_reset(C.byref(self.state))

    def cycle(self, kind: str, a, b: float, *, pos, vel, quat, euler, gyro, aug,
              cycle: int) -> AmOutput:
        """One 500 Hz cycle (``am_control_cycle``); returns the (reused) output struct."""
        sp, s = self._sp, self._s
        sp.mode, sp.a[:], sp.b = MODES[kind], a, b
        s.pos[:], s.vel[:], s.quat[:], s.euler[:], s.gyro[:] = pos, vel, quat, euler, gyro
        self.lib.am_control_cycle(C.byref(self.state), C.byref(self.params), self.controller,
                                  C.byref(sp), C.byref(s), vec(aug), int(cycle) & 0xFFFFFFFF,
                                  C.byref(self.out))
        return self.out

    @property
    def rate_integral(self) -> tuple:
        return tuple(self.state.x_i1)

    @property
    def attitude_integral(self) -> tuple:
        return tuple(self.state.x_i2)


class CReceiver:
    """The C receiver (``am_rx``); times in s are turned into whole µs."""

    def __init__(self, lib, timeout_ms: int = 100):
        self.lib, self.rx = lib, AmRx()
        lib.am_rx_init(C.byref(self.rx), int(timeout_ms))
        self._ack = (C.c_uint8 * 5)()

    @property
    def timeout_ms(self) -> float:
        return self.rx.timeout_us / 1000.0

    @timeout_ms.setter
    def timeout_ms(self, value: float) -> None:
        self.rx.timeout_us = max(1, int(round(value))) * 1000

    def receive(self, data: bytes, t_us: int) -> bytes | None:
        """Handle one packet at ``t_us``; the ack to send, or None."""
        data = bytes(data)
        n = self.lib.am_rx_receive(C.byref(self.rx), data, len(data), int(t_us), self._ack)
        return bytes(self._ack[:n]) if n else None

    def hold(self, torque_nm, t_us: int) -> None:
        """Hold ``torque_nm`` (3,) N·m from ``t_us`` on (rule 3 without a packet)."""
        self.lib.am_rx_hold_torque(C.byref(self.rx), vec(torque_nm), int(t_us))

    def torque(self, t_us: int) -> tuple:
        """The torque in force at ``t_us`` (zero after the timeout), N·m."""
        out = F3()
        self.lib.am_rx_torque(C.byref(self.rx), int(t_us), out)
        return tuple(out)

    @property
    def servo_rad(self) -> tuple | None:
        return tuple(self.rx.servo_rad) if self.rx.has_servo else None


def servo_pulse_us(lib, index: int, angle_rad: float) -> int:
    """The pulse (µs) of servo ``index`` for ``angle_rad`` with the default servo params."""
    p = AmServoParams()
    lib.am_servo_params_default(C.byref(p))
    return int(lib.am_servo_pulse_us(C.byref(p), int(index), float(angle_rad)))


def library_path(vehicle=None) -> Path:
    """Where :func:`load` finds the library (building it if needed)."""
    return build_library(vehicle)

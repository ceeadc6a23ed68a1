"""Build and bind the compiled vehicle loop (``firmware/host/am_sim_loop.c``).

The library is the law of ``firmware/src/law`` (the cf2 build's sources, ``AM_LAW_SOURCES``)
plus the loop, compiled with the host's ``gcc`` against the MuJoCo of the installed ``mujoco``
wheel (its ``include/`` and ``libmujoco.so.*``, so the loop's ``mj_step`` is the very library
the Python bindings call), cached by content like :mod:`aerial_manipulator.firmware_app.native`
(the key covers the sources, the generated header, the flags and the MuJoCo library's path).

:class:`SimCtx` mirrors ``am_sim_t`` field for field; :func:`load` refuses a library whose
layout differs (``am_sim_abi``).
"""
from __future__ import annotations

import ctypes as C
import functools
import importlib.machinery
import importlib.util
import sysconfig
from pathlib import Path

import mujoco

from aerial_manipulator.errors import ConfigError
from aerial_manipulator.firmware_app import claw
from aerial_manipulator.firmware_app.native import FIRMWARE_DIR, build_library

WINDOWS, UPLINK, QUEUE, TEL, POSE, IMU = 16, 1024, 64, 40, 8, 7
D, I32, I64 = C.c_double, C.c_int32, C.c_int64
D3 = D * 3
_P = C.POINTER


def _d(*names: str, n: int = 0) -> list:
    return [(name, D * n if n else D) for name in names]


class SimCtx(C.Structure):
    """``am_sim_t`` (see ``am_sim_loop.h`` for units and meaning)."""

    _fields_ = (
        _d('dt', 'imu_period', 'lag', 'k_f', 'w_min', 'w_max', 'servo_lead',
           'servo_kv', 'servo_kp', 'servo_tc', 'servo_ta')
        + _d('servo_lo', 'servo_hi', n=2) + _d('imu_sg', 'imu_sa') + _d('imu_bg', 'imu_ba', n=3)
        + _d('mocap_period', 'mocap_sp', 'mocap_sr', 'mocap_latency')
        + _d('drop_lo', 'drop_hi', n=WINDOWS)
        + _d('radio_latency', 'mahony_kp', 'mahony_ki', 'mocap_gain',
             'kf_h2', 'kf_q4', 'kf_q3', 'kf_q2', 'kf_rp',
             'setpoint_timeout', 'motors_off_timeout', 'arm_timeout', 'gravity')
        + [(n, I32) for n in ('imu_every', 'ctrl_every', 'log_every', 'controller',
                              'n_windows', 'pad0')]
        + _d('rotor_speed', 'rotor_cmd', n=4) + _d('servo_angle', 'servo_rate', 'servo_cmd', n=2)
        + _d('diverged_at') + [('motors_on', I32), ('diverged', I32)]
        + _d('q', n=4) + _d('mahony_i', 'kal_p', 'kal_v', n=3) + [('kal_P', D * 3 * 3)]
        + _d('gyro', 'accel', 'setpoint_a', n=3) + _d('setpoint_b', 'setpoint_time')
        + _d('arm_command', n=2) + _d('arm_command_time', 'mocap_time')
        + _d('attitude_ref', 'moment', 'augmentation', 'feedforward', n=3) + _d('thrust_n')
        + _d('u_sq', n=4)
        + [(n, I32) for n in ('state', 'setpoint_kind', 'tick', 'ignored_arm_commands')]
        + [('law_params', claw.AmParams), ('law', claw.AmControl), ('rx', claw.AmRx * 2)]
        + [('imu_noise', _P(D)), ('mocap_noise', _P(D))]
        + [(n, I64) for n in ('imu_noise_rows', 'imu_noise_pos', 'mocap_noise_rows',
                              'mocap_noise_pos')]
        + _d('mocap_next') + [('mocap_k', I64), ('step_count', I64)]
        + _d('up_due', n=UPLINK) + [('up_a', D * 3 * UPLINK)] + _d('up_b', n=UPLINK)
        + [('up_kind', I32 * UPLINK)]
        + [(n, I64) for n in ('up_head', 'up_count', 'mo_head', 'mo_count', 'dn_head',
                              'dn_count')]
        + _d('mo_due', n=QUEUE) + [('mo_row', D * POSE * QUEUE)]
        + _d('dn_due', n=QUEUE) + [('dn_row', D * TEL * QUEUE)]
        + [('imu_out', _P(D)), ('mocap_out', _P(D)), ('log_out', _P(D)),
           ('out_cap', I64), ('counts', I64 * 4), ('m', C.c_void_p), ('d', C.c_void_p)])


def _mujoco_paths() -> tuple[Path, Path]:
    root = Path(mujoco.__file__).resolve().parent
    libs = sorted(root.glob('libmujoco.so*'))
    if not (root / 'include' / 'mujoco' / 'mujoco.h').is_file() or not libs:
        raise ConfigError(f'the mujoco wheel at {root} has no include/mujoco/mujoco.h or '
                          'libmujoco.so*: the compiled simulator loop cannot be built')
    return root / 'include', libs[-1]


def python_include() -> Path | None:
    """This interpreter's C headers (``Python.h``), or None when they are not installed."""
    inc = Path(sysconfig.get_paths()['include'])
    return inc if (inc / 'Python.h').is_file() else None


def library_path(vehicle) -> Path:
    """The loop library for ``vehicle`` (a VehicleConfig), built if needed; with the CPython
    entry points of ``am_sim_py.c`` when this interpreter's headers are installed."""
    include, lib = _mujoco_paths()
    sources = ['host/am_sim_loop.c', 'host/am_sim_onboard.c']
    flags = [f'-isystem{include}', f'-I{FIRMWARE_DIR / "host"}']
    py = python_include()
    if py is not None:
        sources.append('host/am_sim_py.c')
        flags.append(f'-isystem{py}')
    flags += [str(lib), f'-Wl,-rpath,{lib.parent}']
    return build_library(vehicle, name='amsim', extra_sources=tuple(sources),
                         extra_flags=tuple(flags),
                         extra_inputs=(FIRMWARE_DIR / 'host' / 'am_sim_loop.h',))


def _declare(lib) -> None:
    ctx, d3 = _P(SimCtx), D * 3
    sig = {
        'am_sim_abi': (None, [C.c_uint64 * 7]),
        'am_sim_fw_reset': (None, [ctx, d3, D * 4, D * 2]),
        'am_sim_deliver': (None, [ctx, I32, D, d3, D]),
        'am_sim_put_now': (I32, [C.c_void_p, I32, D, D, D, D, D]),
        'am_sim_telemetry': (None, [C.c_void_p, D, _P(D)]),
        'am_sim_run': (I64, [C.c_void_p, I64]),
        'am_params_default': (None, [_P(claw.AmParams)]),
        'am_rx_init': (None, [_P(claw.AmRx), C.c_uint32]),
    }
    claw.declare(lib, sig)


@functools.lru_cache(maxsize=8)
def _load_path(path: str):
    lib = C.CDLL(path)
    _declare(lib)
    got = (C.c_uint64 * 7)()
    lib.am_sim_abi(got)
    lib.data_time_offset = got[6]
    want = (C.sizeof(SimCtx), SimCtx.law_params.offset, SimCtx.rx.offset, SimCtx.up_due.offset,
            SimCtx.counts.offset, SimCtx.d.offset)
    if tuple(got)[:6] != want:
        raise ConfigError(f'{path}: am_sim_t layout (size, offsets) {tuple(got)[:6]} in C, '
                          f'{want} in the binding')
    return lib


def load(vehicle):
    """The loaded loop library for ``vehicle``, built if needed."""
    return _load_path(str(library_path(vehicle)))


@functools.lru_cache(maxsize=8)
def _module(path: str):
    spec = importlib.util.spec_from_file_location(
        '_amsim', path, loader=importlib.machinery.ExtensionFileLoader('_amsim', path))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def hot_calls(vehicle, *, fast: bool | None = None) -> tuple:
    """``(run, put)`` for the loop of ``vehicle``: ``run(addr, n)`` → (steps done, then the
    IMU / pose / log rows of the call, each the bytes of its doubles or None when there are
    none) and ``put(addr, kind, a0, a1, a2, b, stamp)`` → 0, -1 when the uplink is full, -2
    (nothing sent) when a number is not finite; sent at the data's time; TypeError for a
    non-number. The CPython entry points when built (``fast`` None: when this
    interpreter's headers are installed), else (or with ``fast=False``) ctypes."""
    path = str(library_path(vehicle))
    lib = _load_path(path)
    if fast is None:
        fast = python_include() is not None
    if fast:
        mod = _module(path)
        return mod.run, mod.put
    size = C.sizeof(D)

    def run(addr: int, n: int) -> tuple:
        done = lib.am_sim_run(addr, n)
        ctx = SimCtx.from_address(addr)
        out = [done]
        for buf, k, width in zip((ctx.imu_out, ctx.mocap_out, ctx.log_out), ctx.counts[:3],
                                 (IMU, POSE, TEL)):
            out.append(C.string_at(buf, k * width * size) if k else None)
        return tuple(out)

    def put(addr: int, kind: int, a0, a1, a2, b, stamp) -> int:
        try:
            return lib.am_sim_put_now(addr, kind, a0, a1, a2, b, stamp)
        except C.ArgumentError as exc:     # as PyFloat_AsDouble in the CPython entry point
            raise TypeError(str(exc)) from exc
    return run, put

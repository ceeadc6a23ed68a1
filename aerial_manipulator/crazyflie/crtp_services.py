"""The vehicle's CRTP services: one handler per port, each returning its answer datagrams.

``Services.handle(header, payload)`` decodes one packet and returns the datagrams to send
back (possibly none); it raises :class:`Malformed` for a packet too short or too long for
its command and :class:`Unknown` for a port, channel or command this vehicle does not serve.
Wire formats: :mod:`aerial_manipulator.crazyflie.protocol`. Angles go to the backend in rad
(the wire has degrees where cflib sends degrees).
"""
from __future__ import annotations

import errno
import math
import struct

import numpy as np

from aerial_manipulator.crazyflie import protocol as p
from aerial_manipulator.crazyflie.backend import Setpoint, VehicleBackend
from aerial_manipulator.crazyflie.log_blocks import LogBlocks


class Malformed(Exception):
    """A packet whose size does not fit its command."""


class Unknown(Exception):
    """A packet for a port, channel or command that is not served."""


def _unpack(fmt: str, data: bytes, offset: int = 0) -> tuple:
    if len(data) - offset != struct.calcsize(fmt):
        raise Malformed(f'{len(data) - offset} bytes where {fmt!r} needs {struct.calcsize(fmt)}')
    return struct.unpack_from(fmt, data, offset)


def _toc_entries(variables, table, read_only_flag=0) -> list[p.TocEntry]:
    out = []
    for v in variables:
        code = p.type_code(table, v.ctype)
        if getattr(v, 'read_only', False):
            code |= read_only_flag
        out.append(p.TocEntry(v.group, v.name, code))
    return out


class Services:
    """The CRTP services of one vehicle backend."""

    def __init__(self, backend: VehicleBackend) -> None:
        self._backend = backend
        self.log_toc = _toc_entries(backend.log_variables, p.LOG_TYPES)
        self.param_toc = _toc_entries(backend.param_variables, p.PARAM_TYPES, p.PARAM_READ_ONLY)
        for e in self.log_toc + self.param_toc:
            p.toc_item_payload(0, e)                # refuse names too long for one packet
        self._log_crc = p.toc_crc(p.Port.LOG, self.log_toc)
        self._param_crc = p.toc_crc(p.Port.PARAM, self.param_toc)
        self.log = LogBlocks(len(self.log_toc))
        self.counts: dict[str, int] = {}
        self._handlers = {
            p.Port.LINK: self._link, p.Port.PLATFORM: self._platform, p.Port.MEM: self._mem,
            p.Port.LOG: self._log_port, p.Port.PARAM: self._param,
            p.Port.GENERIC_SETPOINT: self._generic_setpoint, p.Port.COMMANDER: self._rpyt,
            p.Port.LOCALIZATION: self._localization, p.Port.SUPERVISOR: self._supervisor,
        }

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def handle(self, header: int, payload: bytes) -> list[bytes]:
        """Answer one packet; see the module docstring for the exceptions."""
        if header == p.NULL_HEADER and not payload:
            return [bytes((p.NULL_HEADER,))]
        port, channel = p.split_header(header)
        handler = self._handlers.get(port)
        if handler is None:
            raise Unknown(f'port {port}')
        return [p.packet(port, ch, data) for ch, data in handler(channel, payload)]

    # --- log ---------------------------------------------------------------------------
    def _read_log(self, index: int) -> float:
        stored = self.log_toc[index].code
        value = float(self._backend.read_log(index))
        fmt = p.LOG_TYPES[stored][1]
        return struct.unpack(fmt, p.encode_value(fmt, value))[0]

    def due_log_payloads(self) -> list[bytes]:
        """Data payloads of the log blocks due now (vehicle time)."""
        return self.log.due_packets(self._backend.time_s(), self._read_log)

    def _toc(self, payload: bytes, entries: list[p.TocEntry], crc: int, extra: bytes):
        if not payload:
            raise Malformed('empty TOC request')
        if payload[0] == p.TocCommand.GET_INFO_V2:
            _unpack('<B', payload)
            return [(0, struct.pack('<BHI', p.TocCommand.GET_INFO_V2, len(entries), crc) + extra)]
        if payload[0] == p.TocCommand.GET_ITEM_V2:
            (_, ident) = _unpack('<BH', payload)
            if ident >= len(entries):
                return [(0, bytes((p.TocCommand.GET_ITEM_V2,)))]
            return [(0, p.toc_item_payload(ident, entries[ident]))]
        raise Unknown(f'TOC command {payload[0]} (only V2 is served)')

    def _log_port(self, channel: int, payload: bytes):
        if channel == p.LogChannel.TOC:
            extra = bytes((p.MAX_LOG_BLOCKS, p.MAX_LOG_OPS))
            return self._toc(payload, self.log_toc, self._log_crc, extra)
        if channel != p.LogChannel.SETTINGS:
            raise Unknown(f'log channel {channel}')
        if not payload:
            raise Malformed('empty log command')
        cmd, rest = payload[0], payload[1:]
        status, ident = self._log_command(cmd, rest)
        return [(channel, bytes((cmd, ident, status)))]

    def _log_command(self, cmd: int, rest: bytes) -> tuple[int, int]:
        c = p.LogCommand
        if cmd == c.RESET:
            self.log.reset()
            return 0, 0
        if not rest:
            raise Malformed(f'log command {cmd} without a block id')
        ident, now = rest[0], self._backend.time_s()
        if cmd == c.CREATE_BLOCK_V2:
            return self.log.create(ident, rest[1:]), ident
        if cmd == c.APPEND_BLOCK_V2:
            return self.log.append(ident, rest[1:]), ident
        if cmd == c.START_BLOCK:
            (_, period) = _unpack('<BB', rest)
            return self.log.start(ident, period * 0.010, now), ident
        if cmd == c.START_BLOCK_V2:
            (_, period_ms) = _unpack('<BH', rest)
            return self.log.start(ident, period_ms * 0.001, now), ident
        if cmd == c.STOP_BLOCK:
            return self.log.stop(ident), ident
        if cmd == c.DELETE_BLOCK:
            return self.log.delete(ident), ident
        if cmd in (c.CREATE_BLOCK, c.APPEND_BLOCK):
            return errno.ENOEXEC, ident               # V1 (8-bit ids) is not served
        raise Unknown(f'log command {cmd}')

    # --- param -------------------------------------------------------------------------
    def _param_value(self, index: int) -> bytes:
        fmt = p.PARAM_TYPES[self.param_toc[index].code & 0x0F][1]
        return p.encode_value(fmt, self._backend.get_param(index))

    def _param(self, channel: int, payload: bytes):
        if channel == p.ParamChannel.TOC:
            return self._toc(payload, self.param_toc, self._param_crc, b'')
        if channel == p.ParamChannel.READ:
            (ident,) = _unpack('<H', payload)
            if ident >= len(self.param_toc):
                return [(channel, struct.pack('<HB', ident, errno.ENOENT))]
            return [(channel, struct.pack('<HB', ident, 0) + self._param_value(ident))]
        if channel == p.ParamChannel.WRITE:
            return [(channel, self._param_write(payload))]
        if channel == p.ParamChannel.MISC:
            return [(channel, self._param_set_by_name(payload))]
        raise Unknown(f'param channel {channel}')

    def _param_write(self, payload: bytes) -> bytes:
        if len(payload) < 3:
            raise Malformed('param write shorter than id + value')
        (ident,) = struct.unpack_from('<H', payload)
        if ident >= len(self.param_toc):
            return struct.pack('<HB', ident, errno.ENOENT)
        entry = self.param_toc[ident]
        (value,) = _unpack(p.PARAM_TYPES[entry.code & 0x0F][1], payload, 2)
        if not entry.code & p.PARAM_READ_ONLY and math.isfinite(value):
            self._backend.set_param(ident, value)
            self._count('param_write')
        return struct.pack('<H', ident) + self._param_value(ident)

    def _param_set_by_name(self, payload: bytes) -> bytes:
        if not payload or payload[0] != p.ParamMisc.SET_BY_NAME:
            raise Unknown(f'param misc command {payload[:1].hex()}')
        parts = payload[1:].split(b'\0', 2)
        if len(parts) != 3 or not parts[2]:
            raise Malformed('set-by-name without group, name and type')
        name = f'{parts[0].decode("ascii", "replace")}.{parts[1].decode("ascii", "replace")}'
        head = payload[:1 + len(parts[0]) + len(parts[1]) + 2]
        index = next((i for i, e in enumerate(self.param_toc) if e.complete_name == name), None)
        if index is None:
            return head + bytes((errno.ENOENT,))
        entry = self.param_toc[index]
        if parts[2][0] != entry.code & 0x0F:
            return head + bytes((errno.EINVAL,))
        if entry.code & p.PARAM_READ_ONLY:
            return head + bytes((errno.EACCES,))
        (value,) = _unpack(p.PARAM_TYPES[entry.code & 0x0F][1], parts[2], 1)
        self._backend.set_param(index, value)
        self._count('param_write')
        return head + bytes((0,))

    # --- link, platform, memory --------------------------------------------------------
    def _link(self, channel: int, payload: bytes):
        if channel == p.LinkChannel.ECHO:
            return [(channel, payload)]
        if channel == p.LinkChannel.SOURCE:
            return [(channel, p.LINK_SOURCE_MAGIC.ljust(p.MAX_PAYLOAD, b'\0'))]
        if channel == p.LinkChannel.SINK:
            return []
        raise Unknown(f'link channel {channel}')

    def _platform(self, channel: int, payload: bytes):
        if channel == p.PlatformChannel.APP:
            self._count('app')
            answer = self._backend.app_packet(bytes(payload))
            return [] if answer is None else [(channel, answer)]
        if not payload:
            raise Malformed('empty platform command')
        if channel == p.PlatformChannel.VERSION:
            if payload[0] == p.VersionCommand.GET_PROTOCOL:
                return [(channel, struct.pack('<Bi', 0, p.PROTOCOL_VERSION))]
            if payload[0] == p.VersionCommand.GET_FIRMWARE:
                return [(channel, b'\x01aerial_manipulator-virtual')]
            if payload[0] == p.VersionCommand.GET_DEVICE_TYPE:
                return [(channel, b'\x02Virtual Crazyflie')]
        if channel == p.PlatformChannel.COMMAND:
            if payload[0] == p.PlatformCommand.REQUEST_ARMING:
                (_, arm) = _unpack('<BB', payload)
                ok = self._backend.request_arming(bool(arm))
                armed = bool(self._backend.supervisor_bits() >> p.SupervisorBit.IS_ARMED & 1)
                return [(channel, bytes((payload[0], ok, armed)))]
            if payload[0] in (p.PlatformCommand.SET_CONT_WAVE,
                              p.PlatformCommand.USER_NOTIFICATION):
                return []
        raise Unknown(f'platform channel {channel} command {payload[0]}')

    def _mem(self, channel: int, payload: bytes):
        if channel == 0 and payload[:1] == bytes((p.MemCommand.GET_NUMBER,)):
            return [(0, bytes((p.MemCommand.GET_NUMBER, 0)))]     # no memories
        if channel == 0 and payload[:1] == bytes((p.MemCommand.GET_VERSION,)):
            return [(0, bytes((p.MemCommand.GET_VERSION, 1)))]
        raise Unknown(f'memory channel {channel} command {payload[:1].hex()}')

    # --- setpoints, pose, supervisor ---------------------------------------------------
    def _setpoint(self, sp: Setpoint) -> list:
        self._count(f'setpoint_{sp.kind}')
        self._backend.setpoint(sp)
        return []

    def _generic_setpoint(self, channel: int, payload: bytes):
        if channel == 1:                                          # meta: notify stop
            if payload[:1] == b'\x00':
                _unpack('<BI', payload)
                return []
            raise Unknown(f'generic commander meta {payload[:1].hex()}')
        if channel != 0 or not payload:
            raise Unknown(f'generic commander channel {channel}') if payload else \
                Malformed('empty setpoint')
        kind, t = payload[0], p.GenericSetpointType
        if kind == t.STOP:
            _unpack('<B', payload)
            return self._setpoint(Setpoint('stop'))
        if kind in (t.POSITION, t.VELOCITY_WORLD, t.HOVER):
            a, b, c, d = _unpack('<ffff', payload, 1)
            if kind == t.POSITION:
                return self._setpoint(Setpoint('position', (a, b, c, math.radians(d))))
            if kind == t.VELOCITY_WORLD:
                return self._setpoint(Setpoint('velocity', (a, b, c, math.radians(d))))
            return self._setpoint(Setpoint('hover', (a, b, math.radians(c), d)))
        raise Unknown(f'generic setpoint type {kind}')

    def _rpyt(self, channel: int, payload: bytes):
        if channel != 0:
            raise Unknown(f'commander channel {channel}')
        roll, pitch, yaw_rate, thrust = _unpack('<fffH', payload)
        # cflib negates pitch on the wire (legacy nose-up-positive); undo it: nose down > 0.
        values = (math.radians(roll), -math.radians(pitch), math.radians(yaw_rate), thrust)
        return self._setpoint(Setpoint('rpyt', tuple(float(v) for v in values)))

    def _localization(self, channel: int, payload: bytes):
        if channel == p.LocalizationChannel.EXT_POSITION:
            pos = np.array(_unpack('<fff', payload))
            self._count('extpos')
            self._backend.external_pose(pos, None)
            return []
        if channel != p.LocalizationChannel.GENERIC or not payload:
            raise Unknown(f'localization channel {channel}')
        kind = payload[0]
        if kind == p.LocalizationType.EXT_POSE:
            values = np.array(_unpack('<7f', payload, 1))
            self._count('extpose')
            self._backend.external_pose(values[:3], values[3:])
            return []
        if kind == p.LocalizationType.EMERGENCY_STOP:
            self._backend.emergency_stop()
            return []
        if kind == p.LocalizationType.EMERGENCY_STOP_WATCHDOG:
            return []
        raise Unknown(f'localization type {kind}')

    def _supervisor(self, channel: int, payload: bytes):
        if not payload:
            raise Malformed('empty supervisor command')
        cmd, c, resp = payload[0], p.SupervisorCommand, p.SupervisorCommand.RESPONSE
        if channel == p.SupervisorChannel.INFO and cmd == c.GET_STATE_BITFIELD:
            return [(channel, struct.pack('<BH', resp | cmd, self._backend.supervisor_bits()))]
        if channel != p.SupervisorChannel.COMMAND:
            raise Unknown(f'supervisor info command {cmd}')
        if cmd == c.ARM:
            (_, arm) = _unpack('<BB', payload)
            self._count('arm' if arm else 'disarm')
            ok = self._backend.request_arming(bool(arm))
            armed = bool(self._backend.supervisor_bits() >> p.SupervisorBit.IS_ARMED & 1)
            return [(channel, bytes((resp | cmd, ok, armed)))]
        if cmd == c.EMERGENCY_STOP:
            self._count('emergency_stop')
            self._backend.emergency_stop()
            return []
        if cmd == c.EMERGENCY_STOP_WATCHDOG:
            return []
        if cmd == c.RECOVER:
            crashed = bool(self._backend.supervisor_bits() >> p.SupervisorBit.IS_CRASHED & 1)
            return [(channel, bytes((resp | cmd, not crashed, not crashed)))]
        raise Unknown(f'supervisor command {cmd}')

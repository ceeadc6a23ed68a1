"""CRTP wire format: ports, channels, commands, value types and TOC entries.

CRTP (the Crazy RealTime Protocol) carries one packet per radio/USB frame or, on cflib's
``udp://`` driver, per UDP datagram: a header byte then 0–30 payload bytes. The header is
``port << 4 | 0b1100 | channel`` (bits 2–3 are set for the legacy bootloader); the header
``0xFF`` with no payload is the null packet that keeps a link alive and answers a scan.

Everything here follows what cflib 0.1.34 sends and expects and what the Crazyflie
firmware's handlers (``crtpservice.c``, ``platformservice.c``, ``log.c``, ``param_logic.c``,
``crtp_commander_generic.c``, ``crtp_localization_service.c``, ``crtp_supervisor.c``)
answer, at CRTP protocol version 12 (log and param "V2" commands with 16-bit ids, the
supervisor port). All multi-byte fields are little-endian. Written from the protocol, not
copied from either side.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from aerial_manipulator.errors import InputError

#: CRTP protocol version the virtual Crazyflie reports (firmware 2025+: supervisor port).
PROTOCOL_VERSION = 12
#: Largest CRTP payload, bytes.
MAX_PAYLOAD = 30
#: Largest log-block data: the payload minus block id (1) and timestamp (3).
MAX_LOG_DATA = 26
#: Firmware limits on log blocks and variables ("ops") over all blocks.
MAX_LOG_BLOCKS = 16
MAX_LOG_OPS = 128
NULL_HEADER = 0xFF


class Port:
    """CRTP port numbers (4 bits)."""

    CONSOLE = 0x0
    PARAM = 0x2
    COMMANDER = 0x3            # legacy roll/pitch/yaw-rate/thrust setpoints
    MEM = 0x4
    LOG = 0x5
    LOCALIZATION = 0x6
    GENERIC_SETPOINT = 0x7
    SETPOINT_HL = 0x8
    SUPERVISOR = 0x9
    PLATFORM = 0xD
    LINK = 0xF


class LinkChannel:
    ECHO = 0
    SOURCE = 1                 # answers with the magic string below
    SINK = 2


LINK_SOURCE_MAGIC = b'Bitcraze Crazyflie'


class PlatformChannel:
    COMMAND = 0
    VERSION = 1
    APP = 2                    # the app channel: ≤ 30 opaque bytes either way


class PlatformCommand:
    SET_CONT_WAVE = 0
    REQUEST_ARMING = 1         # legacy arming (protocol < 12)
    REQUEST_CRASH_RECOVERY = 2
    USER_NOTIFICATION = 3


class VersionCommand:
    GET_PROTOCOL = 0
    GET_FIRMWARE = 1
    GET_DEVICE_TYPE = 2


class TocCommand:
    """Channel 0 of the log and param ports (V2 only: 16-bit ids)."""

    GET_ITEM_V2 = 2
    GET_INFO_V2 = 3


class LogChannel:
    TOC = 0
    SETTINGS = 1
    DATA = 2


class LogCommand:
    CREATE_BLOCK = 0           # V1 (8-bit ids): refused with ENOEXEC, cflib uses V2
    APPEND_BLOCK = 1
    DELETE_BLOCK = 2
    START_BLOCK = 3            # period byte in units of 10 ms
    STOP_BLOCK = 4
    RESET = 5
    CREATE_BLOCK_V2 = 6
    APPEND_BLOCK_V2 = 7
    START_BLOCK_V2 = 8         # period as uint16 ms


class ParamChannel:
    TOC = 0
    READ = 1
    WRITE = 2
    MISC = 3


class ParamMisc:
    SET_BY_NAME = 0
    VALUE_UPDATED = 1


class MemCommand:
    GET_VERSION = 0
    GET_NUMBER = 1
    GET_DETAILS = 2


class GenericSetpointType:
    """Channel 0 of the generic commander port: first payload byte."""

    STOP = 0
    FULL_STATE = 6
    POSITION = 7               # x, y, z m and yaw deg, float32 each
    VELOCITY_WORLD = 8
    HOVER = 10


class LocalizationChannel:
    EXT_POSITION = 0           # x, y, z float32
    GENERIC = 1


class LocalizationType:
    EMERGENCY_STOP = 3
    EMERGENCY_STOP_WATCHDOG = 4
    EXT_POSE = 8               # x, y, z, qx, qy, qz, qw float32
    EXT_POSE_PACKED = 9


class SupervisorChannel:
    INFO = 0
    COMMAND = 1


class SupervisorCommand:
    ARM = 0x01
    RECOVER = 0x02
    EMERGENCY_STOP = 0x03
    EMERGENCY_STOP_WATCHDOG = 0x04
    GET_STATE_BITFIELD = 0x0C
    RESPONSE = 0x80            # or-ed into the command byte of every answer


class SupervisorBit:
    CAN_BE_ARMED = 0
    IS_ARMED = 1
    CAN_FLY = 3
    IS_FLYING = 4
    IS_TUMBLED = 5
    IS_LOCKED = 6
    IS_CRASHED = 7


#: Log value types: code -> (C name, struct format).
LOG_TYPES: dict[int, tuple[str, str]] = {
    0x01: ('uint8_t', '<B'), 0x02: ('uint16_t', '<H'), 0x03: ('uint32_t', '<I'),
    0x04: ('int8_t', '<b'), 0x05: ('int16_t', '<h'), 0x06: ('int32_t', '<i'),
    0x07: ('float', '<f'), 0x08: ('FP16', '<e'),
}
#: Param value types: code -> (C name, struct format). 0x40 in a TOC entry = read-only.
PARAM_TYPES: dict[int, tuple[str, str]] = {
    0x08: ('uint8_t', '<B'), 0x09: ('uint16_t', '<H'), 0x0A: ('uint32_t', '<I'),
    0x0B: ('uint64_t', '<Q'), 0x00: ('int8_t', '<b'), 0x01: ('int16_t', '<h'),
    0x02: ('int32_t', '<i'), 0x03: ('int64_t', '<q'), 0x05: ('FP16', '<e'),
    0x06: ('float', '<f'), 0x07: ('double', '<d'),
}
PARAM_READ_ONLY = 0x40


def type_code(table: dict[int, tuple[str, str]], ctype: str) -> int:
    """The code of the C type name ``ctype`` in ``table`` (LOG_TYPES or PARAM_TYPES)."""
    for code, (name, _) in table.items():
        if name == ctype:
            return code
    raise InputError(f'ctype {ctype!r} is not one of {[n for n, _ in table.values()]}')


def encode_value(fmt: str, value: float) -> bytes:
    """Pack ``value`` with struct format ``fmt``, saturating integers to the type's range.

    Integers are rounded to nearest; floats pass through (float16 overflow becomes ±inf, as a
    C cast would). This is the firmware's stored-type → fetch-type conversion in a log block.
    """
    if fmt[1] in 'efd':
        if fmt[1] == 'e' and abs(value) > 65504.0:
            value = float('inf') if value > 0 else float('-inf')
        return struct.pack(fmt, value)
    bits = struct.calcsize(fmt) * 8
    lo, hi = (0, 2 ** bits - 1) if fmt[1].isupper() else (-2 ** (bits - 1), 2 ** (bits - 1) - 1)
    return struct.pack(fmt, int(min(max(round(value), lo), hi)))


def header(port: int, channel: int) -> int:
    """The CRTP header byte for ``port`` (0–15) and ``channel`` (0–3)."""
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(byte: int) -> tuple[int, int]:
    """(port, channel) of a header byte."""
    return (byte >> 4) & 0x0F, byte & 0x03


def packet(port: int, channel: int, payload: bytes = b'') -> bytes:
    """One datagram of cflib's UDP wire format: header byte + payload (≤ 30 bytes)."""
    if len(payload) > MAX_PAYLOAD:
        raise InputError(f'payload is {len(payload)} bytes, CRTP allows {MAX_PAYLOAD}')
    return bytes((header(port, channel),)) + bytes(payload)


@dataclass(frozen=True)
class TocEntry:
    """One log or param TOC element: ``group.name`` of type ``code`` (with flags)."""

    group: str
    name: str
    code: int

    @property
    def complete_name(self) -> str:
        return f'{self.group}.{self.name}'


def toc_item_payload(ident: int, entry: TocEntry) -> bytes:
    """The GET_ITEM_V2 answer: command, id (u16), type byte, ``group\\0name\\0``."""
    body = struct.pack('<BHB', TocCommand.GET_ITEM_V2, ident, entry.code)
    body += entry.group.encode('ascii') + b'\0' + entry.name.encode('ascii') + b'\0'
    if len(body) > MAX_PAYLOAD:
        raise InputError(f'TOC entry {entry.complete_name!r} is too long for one packet')
    return body


def toc_crc(port: int, entries: list[TocEntry]) -> int:
    """CRC32 identifying a TOC's content; cflib's cache files are named by it.

    The port is hashed in, so a log and a param TOC never share a cache file.
    """
    crc = zlib.crc32(bytes((port,)))
    for e in entries:
        crc = zlib.crc32(bytes((e.code,)) + e.complete_name.encode('ascii') + b'\0', crc)
    return crc & 0xFFFFFFFF

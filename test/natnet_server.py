"""A simulated OptiTrack system for tests: a NatNet 4.1 server over UDP, streaming known poses.

It plays the part Motive plays on a real arena's mocap PC, so libmotioncapture's own
``optitrack`` client (the one ``mocap_source`` runs) can be pointed at it, and the server can
be stopped and started again like a real system that goes away and comes back.

Wire format (NatNet SDK 4.1, ``NatNetTypes.h`` and the ``PacketClient`` sample; every field
little-endian, structures packed):

* Every packet: ``uint16 iMessage, uint16 nDataBytes`` then the payload.
* Command port (UDP): ``NAT_CONNECT`` (0) → ``NAT_SERVERINFO`` (1), whose payload is
  ``sSender_Server``: ``char szName[256]``, ``uint8 Version[4]``, ``uint8 NatNetVersion[4]``,
  ``uint64 HighResClockFrequency``, ``uint16 DataPort``, ``bool IsMulticast``,
  ``uint8 MulticastGroupAddress[4]``. ``NAT_REQUEST_MODELDEF`` (4) → ``NAT_MODELDEF`` (5):
  ``int32 nDatasets`` then per dataset ``int32 type, int32 sizeInBytes`` and the
  description; a rigid body (type 1) is ``name\\0, int32 ID, int32 parentID, float
  offset[3], int32 nMarkers, float pos[3 n], int32 activeLabel[n], name\\0 × n``.
  ``NAT_KEEPALIVE`` (10) is taken silently; anything else → ``NAT_UNRECOGNIZED_REQUEST``.
* Data (unicast: to the connected client's address at ``DataPort``), ``NAT_FRAMEOFDATA``
  (7): ``int32 frame``; then marker sets, legacy unlabelled markers, rigid bodies, skeletons,
  assets, labelled markers, force plates, devices — each ``int32 count, int32 sizeInBytes``
  and its items; a rigid body is ``int32 ID, float x y z, float qx qy qz qw, float
  meanError, int16 params`` (bit 0: tracked this frame); a labelled marker ``int32 ID,
  float x y z, float size, int16 params, float residual``. Suffix: ``uint32 timecode,
  timecodeSub, double timestamp (s), uint64 midExposure, dataReceived, transmit (ticks of
  HighResClockFrequency), uint32 precisionSecs, precisionFracSecs, int16 params, int32
  eod``.

Poses are in the system's axes (m; quaternion stored x, y, z, w), float32 on the wire.
"""
from __future__ import annotations

import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST_MODELDEF, NAT_MODELDEF = 0, 1, 4, 5
NAT_FRAMEOFDATA, NAT_KEEPALIVE, NAT_UNRECOGNIZED_REQUEST = 7, 10, 100
NATNET_VERSION = (4, 1, 0, 0)
CLOCK_HZ = 10_000_000                      # Motive's high-resolution clock, ticks per second
MARKERS = ((0.03, 0.0, 0.0), (0.0, 0.04, 0.0), (-0.03, -0.02, 0.01))   # body frame, m


@dataclass
class Body:
    """One rigid body: ``pose(frame) -> ((x, y, z) m, (qx, qy, qz, qw))``, or None when it is
    occluded in that frame (streamed with the tracked bit clear)."""
    name: str
    id: int
    pose: object


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _packet(message: int, payload: bytes) -> bytes:
    return struct.pack('<HH', message, len(payload)) + payload


def _counted(items: list[bytes]) -> bytes:
    body = b''.join(items)
    return struct.pack('<ii', len(items), len(body)) + body


def _cstr(text: str) -> bytes:
    return text.encode() + b'\0'


@dataclass
class NatNetServer:
    """A NatNet 4.1 unicast server on 127.0.0.1 at ``rate_hz``; ``start``/``stop`` repeatably
    on the same command port (0 at first: a free one). ``sent`` holds every streamed frame as
    ``(frame_number, {name: (position, quat_xyzw)})`` with the float32 values on the wire."""
    bodies: list[Body]
    rate_hz: float = 100.0
    port: int = 0
    data_port: int = field(default_factory=_free_udp_port)
    sent: list = field(default_factory=list)
    requests: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._frame = 0

    def start(self) -> 'NatNetServer':
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd.bind(('127.0.0.1', self.port))
        self.port = self._cmd.getsockname()[1]
        self._clients: set[str] = set()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='NatNetServer', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """The system goes away: no more frames, the command port closed, clients forgotten."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._cmd.close()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._cmd], [], [], max(0.0, next_t - time.monotonic()))
            if ready:
                data, addr = self._cmd.recvfrom(65535)
                self._answer(data, addr)
            if time.monotonic() >= next_t:
                next_t += period
                self._stream()

    def _answer(self, data: bytes, addr) -> None:
        if len(data) < 4:
            return
        message, = struct.unpack_from('<H', data)
        self.requests.append(message)
        if message == NAT_CONNECT:
            self._clients.add(addr[0])
            reply = _packet(NAT_SERVERINFO, self.server_info())
        elif message == NAT_REQUEST_MODELDEF:
            reply = _packet(NAT_MODELDEF, self.model_def())
        elif message == NAT_KEEPALIVE:
            return
        else:
            reply = _packet(NAT_UNRECOGNIZED_REQUEST, b'')
        self._cmd.sendto(reply, addr)

    def server_info(self) -> bytes:
        name = b'Motive'.ljust(256, b'\0')
        return (name + bytes((3, 1, 0, 0)) + bytes(NATNET_VERSION)
                + struct.pack('<QH?4B', CLOCK_HZ, self.data_port, False, 0, 0, 0, 0))

    def model_def(self) -> bytes:
        datasets = []
        for b in self.bodies:
            desc = (_cstr(b.name) + struct.pack('<ii3f', b.id, -1, 0.0, 0.0, 0.0)
                    + struct.pack('<i', len(MARKERS))
                    + b''.join(struct.pack('<3f', *m) for m in MARKERS)
                    + struct.pack(f'<{len(MARKERS)}i', *([0] * len(MARKERS)))
                    + b''.join(_cstr(f'Marker{k + 1}') for k in range(len(MARKERS))))
            datasets.append(struct.pack('<ii', 1, len(desc)) + desc)
        return struct.pack('<i', len(datasets)) + b''.join(datasets)

    def frame(self, number: int) -> tuple[bytes, dict]:
        """The NAT_FRAMEOFDATA payload of frame ``number`` and the poses it carries."""
        marker_sets, rigid, labelled, poses = [], [], [], {}
        for b in self.bodies:
            pose = b.pose(number)
            tracked = pose is not None
            p, q = pose if tracked else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            p32 = struct.unpack('<3f', struct.pack('<3f', *p))
            q32 = struct.unpack('<4f', struct.pack('<4f', *q))
            if tracked:
                poses[b.name] = (p32, q32)
            world = [tuple(pi + mi for pi, mi in zip(p32, m)) for m in MARKERS]
            marker_sets.append(_cstr(b.name) + struct.pack('<i', len(world))
                               + b''.join(struct.pack('<3f', *m) for m in world))
            rigid.append(struct.pack('<i3f4ffh', b.id, *p32, *q32, 0.0002, int(tracked)))
            labelled += [struct.pack('<i3ffhf', (b.id << 16) | (k + 1), *m, 0.014, 0x08, 0.0001)
                         for k, m in enumerate(world)]
        ticks = time.monotonic_ns() // (10**9 // CLOCK_HZ)
        suffix = struct.pack('<IIdQQQIIhi', 0, 0, number / self.rate_hz, ticks - 40_000,
                             ticks - 20_000, ticks, 0, 0, 0, 0)
        payload = (struct.pack('<i', number) + _counted(marker_sets) + _counted([])
                   + _counted(rigid) + _counted([]) + _counted([]) + _counted(labelled)
                   + _counted([]) + _counted([]) + suffix)
        return payload, poses

    def _stream(self) -> None:
        self._frame += 1
        if not self._clients:
            return
        payload, poses = self.frame(self._frame)
        packet = _packet(NAT_FRAMEOFDATA, payload)
        for host in self._clients:
            self._cmd.sendto(packet, (host, self.data_port))
        self.sent.append((self._frame, poses))

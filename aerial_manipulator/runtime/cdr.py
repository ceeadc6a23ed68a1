"""The graph's hot message types straight from and to their CDR bytes.

Why: at 500 Hz each control tick moves ~14 messages through the graph (``bench_graph
--profile``: 14.3 taken per tick in one process), and rclpy turns every
one into Python message objects (``Header``, ``Time``, ``Vector3``… — each a Python
``__init__`` with checked setters) on the way in and back into bytes on the way out: ~18 µs
to deserialise a ``WrenchStamped`` and ~15 µs to build and serialise one, against ~0.4 µs
and ~1 µs for the ``struct`` code here (measured with ``timeit`` on this machine). The nodes
therefore subscribe these topics ``raw=True`` and publish CDR (:class:`Encoded`, below:
bytes at the edge of the process; rclpy's ``publish`` takes bytes); the wire format is the
same, so any publisher or subscriber, typed or raw, interoperates.

The layout (OMG XCDR1, what rmw_fastrtps writes for these plain types): a 4-byte
encapsulation header (``00 01`` little-endian, ``00 00`` big-endian; two option bytes), then
the fields in declaration order, each aligned to its own size *relative to the end of the
encapsulation header*:

* ``std_msgs/Header``: ``int32 sec``, ``uint32 nanosec``, ``string frame_id`` as a uint32
  length that counts the terminating NUL, the bytes, the NUL;
* then only ``float64`` fields (fixed arrays such as a covariance carry no length), so one
  pad to 8 after the frame id and a contiguous run of doubles.

Each :class:`StampedDoubles` is "a Header followed by N float64"; which double is which
follows the message definition (the ``*_FIELDS`` constants). The tests compare every encoder
byte for byte with ``rclpy.serialization.serialize_message`` and every decoder with
``deserialize_message``, over random values and frame ids.

In one process the bytes need not be made at all: a codec's ``message`` returns an
:class:`Encoded`, the fields with their codec, which a ``GraphPublisher``
(:mod:`.intra`) hands to the subscriptions of its own process as it is — their codec's
``decode`` returns the fields it was made from — and to DDS as ``bytes(encoded)``, encoded
once, when a subscriber outside the process is matched. The fields are normalised as
``decode`` would return them (an ``int`` stamp, a ``str`` frame id, tuples of floats, a list
of names), so a subscriber cannot tell which way its message came (the tests hold
``decode`` of an :class:`Encoded` equal to ``decode`` of its bytes).

Bad bytes (truncated, a length running past the end, a missing NUL, an unknown
encapsulation, trailing bytes that are not padding) raise :class:`CdrError`, which
:mod:`.convert` reports as a rejected message (reason ``malformed``); what the values mean
is checked there too. This module knows bytes (and fields about to be bytes) only.
"""
from __future__ import annotations

import struct

NS_PER_S = 1_000_000_000
_LE, _BE = b'\x00\x01', b'\x00\x00'
_HEAD = {_LE: struct.Struct('<iII'), _BE: struct.Struct('>iII')}
_STAMP = {_LE: struct.Struct('<iI'), _BE: struct.Struct('>iI')}


class CdrError(ValueError):
    """The bytes are not the CDR of the expected message (or fields that have none)."""


#: int32 seconds: the stamps a Header can carry, ns.
_STAMP_RANGE = range(-2**31 * NS_PER_S, 2**31 * NS_PER_S)


class Encoded:
    """A message as its codec's fields, to be CDR bytes when it leaves the process (module
    doc). ``bytes(m)`` encodes it (once); ``m.fields`` is what the codec's ``decode`` of those
    bytes returns. Publish it on a graph node's publisher (``GraphPublisher`` takes it), or
    ``bytes(m)`` on any other."""

    __slots__ = ('codec', 'fields', '_data')

    def __init__(self, codec, fields: tuple) -> None:
        self.codec = codec
        self.fields = fields
        self._data: bytes | None = None

    def __bytes__(self) -> bytes:
        if self._data is None:
            self._data = self.codec.encode(*self.fields)
        return self._data

    def __len__(self) -> int:
        return len(bytes(self))

    def __repr__(self) -> str:
        return f'Encoded({self.codec.name}, stamp {self.fields[0]} ns)'


#: Strings already known to encode as UTF-8 (frame ids, joint names: a handful, so bounded).
_UTF8_OK: set[str] = set()
_UTF8_OK_MAX = 1024


def _text(name: str, what: str, text) -> str:
    """``text`` if it is a str that encodes as UTF-8 (as the encoder needs), else CdrError:
    found when the message is made, in the publishing callback, not when (or if) it is
    encoded at the edge of the process."""
    if text in _UTF8_OK and isinstance(text, str):
        return text
    if not isinstance(text, str):
        raise CdrError(f'{name}: {what} must be a str, got {type(text).__name__}')
    try:
        text.encode('utf-8')
    except UnicodeEncodeError:
        raise CdrError(f'{name}: {what} {text!r} is not encodable as UTF-8') from None
    if len(_UTF8_OK) < _UTF8_OK_MAX:
        _UTF8_OK.add(text)
    return text


def _header_fields(name: str, stamp_ns, frame_id) -> tuple[int, str]:
    stamp = int(stamp_ns)
    if stamp not in _STAMP_RANGE:
        raise CdrError(f'{name}: stamp {stamp} ns does not fit a Header (int32 seconds)')
    return stamp, _text(name, 'frame_id', frame_id)


def _encapsulation(name: str, data: bytes) -> bytes:
    """The encapsulation bytes of a message at least a header long (else CdrError)."""
    if len(data) < 16:
        raise CdrError(f'{name}: {len(data)} bytes, too short')
    enc = bytes(data[0:2])
    if enc not in _HEAD:
        raise CdrError(f'{name}: unknown encapsulation {enc.hex()}')
    return enc


class StampedDoubles:
    """A message made of a ``std_msgs/Header`` and ``n`` float64 fields (module doc)."""

    def __init__(self, name: str, n: int) -> None:
        self.name = name
        self.n = int(n)
        self._le = struct.Struct(f'<{self.n}d')
        self._be = struct.Struct(f'>{self.n}d')
        self._tails: dict[str, bytes] = {}     # frame id → length + bytes + NUL + pad
        # the last message's layout, reused for one whose size, encapsulation and bytes 12
        # up to the end of its frame id (length, characters, NUL) are the same: every check of
        # decode depends on those bytes alone. (size, encapsulation, end of the frame id,
        # bytes 12..end, frame id, body struct, stamp struct, body offset)
        self._last: tuple | None = None

    def message(self, stamp_ns: int, frame_id: str, values) -> Encoded:
        """(stamp ns, frame_id, n doubles) → an :class:`Encoded` of this type."""
        stamp, frame_id = _header_fields(self.name, stamp_ns, frame_id)
        values = tuple(map(float, values))
        if len(values) != self.n:
            raise CdrError(f'{self.name}: {len(values)} values, expected {self.n}')
        return Encoded(self, (stamp, frame_id, values))

    def decode(self, data: bytes) -> tuple[int, str, tuple[float, ...]]:
        """CDR bytes (or an :class:`Encoded`) → (stamp ns, frame_id, the n doubles)."""
        if data.__class__ is Encoded:
            if data.codec is self:
                return data.fields
            data = bytes(data)
        size = len(data)
        last = self._last
        if (last is not None and size == last[0] and data[0:2] == last[1]
                and data[12:last[2]] == last[3]):
            # the last message's layout (see __init__)
            sec, nanosec = last[6].unpack_from(data, 4)
            return sec * NS_PER_S + nanosec, last[4], last[5].unpack_from(data, last[7])
        enc = _encapsulation(self.name, data)
        sec, nanosec, length = _HEAD[enc].unpack_from(data, 4)
        end = 16 + length
        if length < 1 or end > size or data[end - 1] != 0:
            raise CdrError(f'{self.name}: frame_id length {length} does not fit {size} '
                           'bytes')
        try:
            frame_id = bytes(data[16:end - 1]).decode('utf-8')
        except UnicodeDecodeError:
            raise CdrError(f'{self.name}: frame_id is not UTF-8') from None
        offset = end + (-(end - 4)) % 8
        body = self._le if enc == _LE else self._be
        if offset + body.size > size or size - (offset + body.size) > 3:
            raise CdrError(f'{self.name}: {size} bytes, expected {offset + body.size}')
        self._last = (size, enc, end, bytes(data[12:end]), frame_id, body, _STAMP[enc], offset)
        return sec * NS_PER_S + nanosec, frame_id, body.unpack_from(data, offset)

    def encode(self, stamp_ns: int, frame_id: str, values) -> bytes:
        """(stamp ns ≥ 0, frame_id, n doubles) → little-endian CDR bytes."""
        tail = self._tails.get(frame_id)
        if tail is None:
            raw = frame_id.encode('utf-8') + b'\x00'
            end = 16 + len(raw)
            tail = struct.pack('<I', len(raw)) + raw + b'\x00' * ((-(end - 4)) % 8)
            self._tails[frame_id] = tail
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        return b''.join((_LE, b'\x00\x00', struct.pack('<iI', sec, nanosec), tail,
                         self._le.pack(*values)))


#: geometry_msgs/WrenchStamped: force x y z, torque x y z.
WRENCH_STAMPED = StampedDoubles('WrenchStamped', 6)
#: geometry_msgs/Vector3Stamped: vector x y z.
VECTOR3_STAMPED = StampedDoubles('Vector3Stamped', 3)
#: geometry_msgs/AccelStamped: linear x y z, angular x y z.
ACCEL_STAMPED = StampedDoubles('AccelStamped', 6)
#: geometry_msgs/PoseStamped: position x y z, orientation x y z w.
POSE_STAMPED = StampedDoubles('PoseStamped', 7)
#: sensor_msgs/Imu: orientation x y z w, orientation_covariance[9], angular_velocity x y z,
#: its covariance[9], linear_acceleration x y z, its covariance[9].
IMU = StampedDoubles('Imu', 37)
IMU_ORIENTATION, IMU_ORIENTATION_COV = slice(0, 4), slice(4, 13)
IMU_GYRO, IMU_ACCEL = slice(13, 16), slice(25, 28)


#: Bytes allowed after a JointState's last field: rmw_fastrtps' serialised JointState ends
#: 0-12 bytes past it (unwritten bytes of its buffer, sized for the padding its sequences
#: could have had), measured against ``serialize_message`` over 3000 random messages.
JOINT_STATE_SLACK = 16


class JointStateCdr:
    """``sensor_msgs/JointState``: a Header, ``string[] name``, then three ``float64[]``
    (position, velocity, effort) — sequences, unlike the fixed layouts above: each is a
    uint32 count (aligned to 4) and its elements, a string as in the header, a double aligned
    to 8 (no padding when the sequence is empty, as Fast CDR writes it)."""

    name = 'JointState'

    def message(self, stamp_ns: int, frame_id: str, names, position, velocity=(),
                effort=()) -> Encoded:
        """The fields → an :class:`Encoded` JointState."""
        stamp, frame_id = _header_fields(self.name, stamp_ns, frame_id)
        names = [_text(self.name, 'a joint name', n) for n in names]
        return Encoded(self, (stamp, frame_id, names, tuple(map(float, position)),
                              tuple(map(float, velocity)), tuple(map(float, effort))))

    def decode(self, data: bytes):
        """CDR bytes (or an :class:`Encoded`) → (stamp ns, frame_id, names, position,
        velocity, effort)."""
        if data.__class__ is Encoded:
            if data.codec is self:   # the names a fresh list, as from bytes (callers may edit)
                stamp, frame_id, names, position, velocity, effort = data.fields
                return stamp, frame_id, list(names), position, velocity, effort
            data = bytes(data)
        size = len(data)
        o = '<' if _encapsulation(self.name, data) == _LE else '>'
        u32, f64 = struct.Struct(o + 'I'), o + '{}d'
        sec, nanosec = struct.unpack_from(o + 'iI', data, 4)
        pos = 12

        def need(n: int) -> None:
            if pos + n > size:
                raise CdrError(f'{self.name}: {size} bytes, truncated at {pos}')

        def align(to: int) -> None:   # relative to the end of the encapsulation
            nonlocal pos
            pos += (-(pos - 4)) % to

        def uint32() -> int:          # a string's length, a sequence's size
            nonlocal pos
            align(4)
            need(4)
            (n,) = u32.unpack_from(data, pos)
            pos += 4
            return n

        def count() -> int:
            n = uint32()
            if n > size:
                raise CdrError(f'{self.name}: a sequence of {n} in {size} bytes')
            return n

        def string() -> str:
            nonlocal pos
            length = uint32()
            need(length)
            if length < 1 or data[pos + length - 1] != 0:
                raise CdrError(f'{self.name}: a string of length {length} has no NUL')
            try:
                text = bytes(data[pos:pos + length - 1]).decode('utf-8')
            except UnicodeDecodeError:
                raise CdrError(f'{self.name}: a string is not UTF-8') from None
            pos += length
            return text

        def doubles() -> tuple[float, ...]:
            nonlocal pos
            n = count()
            if n == 0:
                return ()
            align(8)
            need(8 * n)
            values = struct.unpack_from(f64.format(n), data, pos)
            pos += 8 * n
            return values

        frame_id = string()
        names = [string() for _ in range(count())]
        position, velocity, effort = doubles(), doubles(), doubles()
        if size - pos > JOINT_STATE_SLACK:
            raise CdrError(f'{self.name}: {size - pos} bytes after the message')
        return sec * NS_PER_S + nanosec, frame_id, names, position, velocity, effort

    def encode(self, stamp_ns: int, frame_id: str, names, position, velocity=(),
               effort=()) -> bytes:
        """The fields → little-endian CDR bytes."""
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        out = [_LE, b'\x00\x00', struct.pack('<iI', sec, nanosec)]
        pos = 12

        def put(b: bytes) -> None:
            nonlocal pos
            out.append(b)
            pos += len(b)

        def pad(to: int) -> None:
            n = (-(pos - 4)) % to
            if n:
                put(b'\x00' * n)

        def count(n: int) -> None:
            pad(4)
            put(struct.pack('<I', n))

        def string(text: str) -> None:
            raw = text.encode('utf-8') + b'\x00'
            count(len(raw))
            put(raw)

        def doubles(values) -> None:
            values = tuple(float(v) for v in values)
            count(len(values))
            if values:
                pad(8)
                put(struct.pack(f'<{len(values)}d', *values))

        string(frame_id)
        count(len(names))
        for n in names:
            string(n)
        doubles(position)
        doubles(velocity)
        doubles(effort)
        return b''.join(out)


#: sensor_msgs/JointState.
JOINT_STATE = JointStateCdr()

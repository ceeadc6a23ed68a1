"""Read rosbag2 bags (any rosbag2 version rosbags reads, mcap or sqlite3) for play and tools.

Everything that can go wrong with a bag on disk — missing or unparsable ``metadata.yaml``, a
truncated or corrupt storage file, an unknown message type — comes out as one
:class:`~aerial_manipulator.bag.errors.BagError` whose one-line message names the bag.

For analysis, :func:`read_topics` deserialises with rosbags' ROS 2 Jazzy typestore (message
objects with the ROS field names, numpy arrays for fixed-size arrays) and :func:`to_array`
turns a list of them into one array per field path.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from aerial_manipulator.bag.errors import BagError
from aerial_manipulator.bag.storage import typestore


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@contextmanager
def open_bag(path: str | os.PathLike) -> Iterator[Reader]:
    """Open the bag at ``path`` (its directory) with rosbags; close it afterwards.

    Any failure to open it, or to read it inside the ``with`` block, is a :class:`BagError`
    naming the bag. The broad catch is deliberate: rosbags' parsers raise many kinds of
    exception (ReaderError, OverflowError, struct and OS errors) on corrupt input, and the
    user needs one clear line, not a traceback.
    """
    where = str(path)
    try:
        reader = Reader(Path(path))
        reader.open()
    except Exception as exc:  # noqa: BLE001 - see docstring
        raise BagError(f'cannot open bag {where!r}: {_one_line(exc)}') from None
    try:
        yield reader
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - see docstring
        raise BagError(f'bag {where!r} is corrupt or truncated: {_one_line(exc)}') from None
    finally:
        try:
            reader.close()
        except Exception:  # noqa: BLE001 - closing a broken bag must not mask the error
            pass


def deserialize(data: bytes | memoryview, msgtype: str) -> tuple[object, int]:
    """CDR bytes → (rosbags message, used length in bytes), ignoring trailing bytes.

    rosbags' ``deserialize_cdr`` refuses more than 3 bytes after the message, but rclpy's
    ``serialize_message`` (rmw_fastrtps) returns buffers with up to 8 bytes of slack beyond
    the message, and ROS' own deserialisers ignore them, so a bag holding such data is
    valid; this reads it the way ROS does.
    """
    store = typestore()
    if len(data) < 4 or bytes(data[:2]) not in {b'\x00\x00', b'\x00\x01'}:
        raise BagError(f'{msgtype}: invalid or unsupported CDR encapsulation')
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    message, pos = func(memoryview(data)[4:], 0, msgdef.cls, store)
    return message, 4 + pos


def cdr_trim(data: bytes, msgtype: str) -> bytes:
    """``data`` without the slack after the message (deterministic bytes for a bag)."""
    return bytes(data[:deserialize(data, msgtype)[1]])


def full_name(topic: str, namespace: str = '') -> str:
    """``topic`` as the bag holds it: a relative name goes under ``namespace`` (``/cf1/imu``)."""
    if topic.startswith('/'):
        return topic
    ns = namespace.strip('/')
    return f'/{ns}/{topic}' if ns else f'/{topic}'


def read_topics(path: str | os.PathLike, topics: Sequence[str] | None = None, *,
                namespace: str = '') -> dict[str, list[tuple[int, object]]]:
    """Read and deserialise ``topics`` of a bag.

    Parameters
    ----------
    path
        The bag directory.
    topics
        Topic names (relative ones are resolved under ``namespace``); ``None`` reads all.
        A requested topic the bag lacks maps to an empty list.

    Returns
    -------
    dict
        ``{name as requested: [(t_ns, message), ...]}`` in bag-time order; ``t_ns`` is the
        bag's (receive) timestamp in ns, ``message`` a rosbags message object.
    """
    out: dict[str, list[tuple[int, object]]] = {}
    with open_bag(path) as reader:
        if topics is None:
            key = {c.topic: c.topic for c in reader.connections}
        else:
            key = {full_name(t, namespace): t for t in topics}
            out = {t: [] for t in topics}
        conns = [c for c in reader.connections if c.topic in key]
        if not conns:   # rosbags reads every connection when given none
            return out
        for conn, t_ns, data in reader.messages(connections=conns):
            msg = deserialize(data, conn.msgtype)[0]
            out.setdefault(key[conn.topic], []).append((t_ns, msg))
    return out


def field_getter(path: str) -> Callable[[object], object]:
    """A function reading the dotted attribute ``path`` (``'twist.twist.linear.x'``)."""
    parts = path.split('.')

    def get(msg: object) -> object:
        for p in parts:
            msg = getattr(msg, p)
        return msg
    return get


def to_array(samples: Sequence[tuple[int, object]], *paths: str) -> tuple[np.ndarray, ...]:
    """``(t_s, field_1, field_2, ...)`` as arrays from ``read_topics`` samples.

    ``t_s`` is the header stamp in s when the messages have a header, else the bag time; each
    field is stacked along axis 0 (a ``geometry_msgs/Vector3`` path such as
    ``'vector'`` gives an (N, 3) array of x, y, z; a quaternion gives (N, 4), (x, y, z, w)).
    """
    t = np.array([_stamp_s(msg, t_ns) for t_ns, msg in samples], dtype=float)
    arrays = []
    for path in paths:
        get = field_getter(path)
        arrays.append(np.array([_numeric(get(msg)) for _, msg in samples], dtype=float))
    return (t, *arrays)


def stamps_ns(samples: Sequence[tuple[int, object]]) -> np.ndarray:
    """Header stamps (bag time where a message has no stamp) as int64 ns, exact."""
    return np.array([_stamp_ns(msg, t_ns) for t_ns, msg in samples], dtype=np.int64)


def _stamp_ns(msg: object, t_ns: int) -> int:
    header = getattr(msg, 'header', None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    return t_ns


def _stamp_s(msg: object, t_ns: int) -> float:
    return 1e-9 * _stamp_ns(msg, t_ns)


def _numeric(value: object):
    """Vector3 / Point → (x, y, z); Quaternion → (x, y, z, w); other values unchanged."""
    if all(hasattr(value, c) for c in 'xyz'):
        if hasattr(value, 'w'):
            return [value.x, value.y, value.z, value.w]
        return [value.x, value.y, value.z]
    return value

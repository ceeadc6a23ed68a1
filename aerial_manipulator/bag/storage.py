"""Write rosbag2 bags (metadata version 9, as Jazzy's ``ros2 bag record``) with rosbags' storage.

:class:`BagWriter` drives rosbags' own mcap / sqlite3 storage plugins, so the files on disk are
byte for byte what ``rosbags.rosbag2.Writer`` produces, and adds what that Writer lacks:
splitting one bag into several files by size or duration, with files named like rosbag2's
(``DIR/DIR_0.mcap``, ``DIR/DIR_1.mcap``, ... listed in ``relative_file_paths``), and a
``metadata.yaml`` carrying per-file and per-topic counts.

Message definitions and RIHS01 type hashes come from rosbags' ROS 2 Jazzy typestore, which
holds every standard message this package uses.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from io import StringIO
from pathlib import Path

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Qos,
)
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from aerial_manipulator.bag.errors import BagError

METADATA_VERSION = 9
STORAGE_IDS = ('mcap', 'sqlite3')
_PLUGINS = {'mcap': (McapWriter, '.mcap'), 'sqlite3': (Sqlite3Writer, '.db3')}
#: Per-message bytes a storage adds to the payload (mcap record + index), for size splits.
_OVERHEAD_BYTES = 40


@lru_cache(maxsize=1)
def typestore():
    """The rosbags typestore for ROS 2 Jazzy (message definitions, hashes, CDR codec)."""
    return get_typestore(Stores.ROS2_JAZZY)


def check_output_path(path: str | os.PathLike) -> Path:
    """Return ``path`` if a new bag can be created there, else raise :class:`BagError`.

    Refused: an existing path (file or directory), a parent that is missing or not a
    directory, or a parent this process cannot write into.
    """
    out = Path(path).expanduser().absolute()
    if out.exists() or out.is_symlink():
        raise BagError(f'output path {str(out)!r} already exists; give a new directory')
    parent = out.parent
    if not parent.is_dir():
        raise BagError(f'cannot create {str(out)!r}: {str(parent)!r} is not a directory')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagError(f'cannot create {str(out)!r}: {str(parent)!r} is not writable')
    return out


@dataclass
class _File:
    """One storage file of the bag and its statistics."""

    name: str
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0
    bytes: int = 0

    def info(self) -> dict:
        start = self.start_ns if self.count else 0
        return {'path': self.name, 'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': max(0, self.end_ns - start)},
                'message_count': self.count}


@dataclass
class _Split:
    """Split policy (0 = no limit), as rosbag2's writer: a new file once the current one
    holds at least ``max_bytes``, or once a message is more than ``max_duration_ns`` after
    the file's first one."""

    max_bytes: int = 0
    max_duration_ns: int = 0

    def due(self, f: _File, t_ns: int) -> bool:
        if f.count == 0:
            return False
        return ((self.max_bytes > 0 and f.bytes >= self.max_bytes)
                or (self.max_duration_ns > 0 and t_ns - f.start_ns > self.max_duration_ns))


@dataclass
class _Topic:
    connection: Connection
    qos_text: str
    offered: list[Qos] = field(default_factory=list)


class BagWriter:
    """A rosbag2 bag being written: ``open()``, ``add_topic()``, ``write()``, ``close()``.

    Parameters
    ----------
    path
        The bag directory, which must not exist yet.
    storage
        ``'mcap'`` (default) or ``'sqlite3'``.
    max_bytes, max_duration_s
        Split into a new file when the current one holds this many bytes / spans this many
        seconds of message time (0 = never). As rosbag2, a file holds at least one message.
    """

    def __init__(self, path: str | os.PathLike, *, storage: str = 'mcap',
                 max_bytes: int = 0, max_duration_s: float = 0.0) -> None:
        if storage not in STORAGE_IDS:
            raise BagError(f'storage {storage!r} unknown; choose one of {", ".join(STORAGE_IDS)}')
        if max_bytes < 0 or max_duration_s < 0:
            raise BagError(f'split limits must be >= 0, got max_bytes={max_bytes}, '
                           f'max_duration_s={max_duration_s}')
        self.path = Path(path)
        self.storage_id = storage
        self._split = _Split(int(max_bytes), int(round(max_duration_s * 1e9)))
        self._splitting = bool(max_bytes or max_duration_s)
        self._counts: list[int] = []
        self._topics: dict[str, _Topic] = {}
        self._files: list[_File] = []
        self._storage = None
        self._types: set[str] = set()

    # -- life cycle -------------------------------------------------------------------------
    def open(self) -> None:
        """Create the bag directory and its first storage file."""
        check_output_path(self.path)
        try:
            self.path.mkdir(mode=0o755)
            self._open_file()
        except OSError as exc:
            raise BagError(f'cannot create {str(self.path)!r}: {exc.strerror}') from None

    def close(self) -> dict:
        """Finish the current file and write ``metadata.yaml``; return the metadata dict."""
        if self._storage is None:
            raise BagError(f'bag {str(self.path)!r} is not open')
        self._close_file()
        meta = self.metadata()
        text = StringIO()
        _yaml().dump(meta, text)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text.getvalue(), 'utf8')
        tmp.replace(self.path / 'metadata.yaml')
        return meta

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        if self._storage is not None:
            self.close()

    # -- writing ----------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, *,
                  offered_qos: Sequence[Qos] = ()) -> Connection:
        """Register ``topic`` of ROS type ``msgtype`` (``'pkg/msg/Name'``); return its handle.

        Raises :class:`BagError` if the topic is already in the bag or the type is not a
        ROS 2 Jazzy message rosbags knows.
        """
        if topic in self._topics:
            raise BagError(f'topic {topic!r} is already in bag {str(self.path)!r}')
        store = typestore()
        if msgtype not in store.fielddefs:
            raise BagError(f'topic {topic!r}: message type {msgtype!r} is not in the '
                           'ROS 2 Jazzy typestore')
        msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        connection = Connection(
            id=len(self._topics) + 1, topic=topic, msgtype=msgtype,
            msgdef=MessageDefinition(MessageDefinitionFormat.MSG, msgdef),
            digest=store.hash_rihs01(msgtype), msgcount=0,
            ext=ConnectionExtRosbag2(serialization_format='cdr',
                                     offered_qos_profiles=list(offered_qos)),
            owner=self)
        entry = _Topic(connection, _qos_text(offered_qos), offered=list(offered_qos))
        self._topics[topic] = entry
        self._counts.append(0)
        if self._storage is not None:
            self._register(entry)
        return connection

    def write(self, connection: Connection, t_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message stamped ``t_ns`` (ns) to ``connection``.

        The hot path of the recorder: statistics are kept inline (no helper calls), and the
        split check costs one comparison when no split is configured.
        """
        f = self._files[-1]
        if self._splitting and self._split.due(f, t_ns):
            self._close_file()
            self._open_file()
            f = self._files[-1]
        self._storage.write(connection, t_ns, data)
        f.count += 1
        f.bytes += len(data) + _OVERHEAD_BYTES
        if t_ns < f.start_ns:
            f.start_ns = t_ns
        if t_ns > f.end_ns:
            f.end_ns = t_ns
        self._counts[connection.id - 1] += 1

    # -- bookkeeping ------------------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {name: self._counts[t.connection.id - 1] for name, t in self._topics.items()}

    @property
    def files(self) -> list[str]:
        """Storage file names (relative to the bag directory), in order."""
        return [f.name for f in self._files]

    def metadata(self) -> dict:
        """The ``metadata.yaml`` content, rosbag2 version 9 layout."""
        used = [f for f in self._files if f.count] or self._files[:1]
        start = min((f.start_ns for f in used if f.count), default=0)
        end = max((f.end_ns for f in used if f.count), default=0)
        info = {
            'version': METADATA_VERSION,
            'storage_identifier': self.storage_id,
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f.count for f in self._files),
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': name, 'type': t.connection.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9(t.offered),
                    'type_description_hash': t.connection.digest},
                 'message_count': self._counts[t.connection.id - 1]}
                for name, t in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.name for f in self._files],
            'files': [f.info() for f in self._files],
            'custom_data': None,
            'ros_distro': 'jazzy',
        }
        return {'rosbag2_bagfile_information': info}

    def _open_file(self) -> None:
        plugin, _ = _PLUGINS[self.storage_id]
        self._storage = plugin(self.path, CompressionMode.NONE)
        self._types = set()
        self._files.append(_File(self._file_name(len(self._files))))
        for entry in self._topics.values():
            self._register(entry)

    def _register(self, entry: _Topic) -> None:
        if entry.connection.msgtype not in self._types:
            self._storage.add_msgtype(entry.connection)
            self._types.add(entry.connection.msgtype)
        self._storage.add_connection(entry.connection, entry.qos_text)

    def _close_file(self) -> None:
        """Close the storage file and give it its rosbag2 name, ``DIR_<index><ext>``."""
        storage, self._storage = self._storage, None
        text = StringIO()
        _yaml().dump(self.metadata()['rosbag2_bagfile_information'], text)
        storage.close(METADATA_VERSION, text.getvalue().strip())
        Path(storage.path).replace(self.path / self._files[-1].name)

    def _file_name(self, index: int) -> str:
        return f'{self.path.name}_{index}{_PLUGINS[self.storage_id][1]}'


def _yaml() -> YAML:
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    yaml.width = 4096  # keep each hash and QoS value on one line, as rosbag2 does
    return yaml


def _qos_text(offered: Sequence[Qos]) -> str:
    """Offered QoS as the storage files keep them (a YAML string, version-9 keys)."""
    if not offered:
        return ''
    stream = StringIO()
    _yaml().dump(dump_qos_v9(list(offered)), stream)
    return stream.getvalue().strip()

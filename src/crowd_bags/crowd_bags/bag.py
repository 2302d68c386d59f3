"""rosbag2 (MCAP) bags without ROS: writing, reading and crash recovery.

A bag is a rosbag2 directory ``<dir>/metadata.yaml`` + ``<dir>/<dir>.mcap`` (version 9, the
format Jazzy's rosbag2 writes). Messages are stored as the CDR bytes rclpy hands a raw
subscription; the crowd_msgs definitions are embedded, so any reader decodes them without
the workspace.

Crash safety: ``BagWriter`` closes the open MCAP chunk, flushes the file and rewrites
``metadata.yaml`` at least every ``flush_period_s`` (1 s), so a process killed with SIGKILL
loses at most about its last second. Such a file has no summary section; ``recovery.recover_bag``
rebuilds a complete, indexed bag with true counts from what reached the disk.

Log times (see ``LogTimeSource``): a message whose type starts with a stamp (a
``std_msgs/Header`` or ``rosgraph_msgs/Clock``), or with a sequence of such messages (a
``MarkerArray``: its first element's stamp), is logged at that stamp, which is simulation
time in a lock-step run; other messages (``cmd_vel``) at the latest stamp seen on any
recorded topic, or at the fallback clock (the recorder's clock) before the first stamp.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import Any, Final, NamedTuple, cast

import yaml
from mcap.exceptions import McapError
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Nodetype, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import CrowdBagsError

ROSBAG2_VERSION: Final = 9
FLUSH_PERIOD_S = 1.0
RECORD_DEPTH = 100
MSG_PACKAGE = 'crowd_msgs'
# Types whose CDR payload starts with a builtin_interfaces/Time (directly or as Header.stamp).
STAMP_LEADING_TYPES = frozenset({'std_msgs/msg/Header', 'builtin_interfaces/msg/Time'})
LATCHED_TYPES = frozenset({'crowd_msgs/msg/PersonalityGrid'})
SENSOR_PACKAGES = frozenset({'sensor_msgs'})
_CDR_HEADER_SIZE = 4


class BagError(CrowdBagsError):
    """A bag that cannot be written, read or recovered; the message names the path."""


class TopicQos(Enum):
    """How a recorded topic is subscribed (and replayed)."""

    RELIABLE = 'reliable'
    SENSOR = 'sensor'  # best effort, as sensor data is published
    LATCHED = 'latched'  # reliable, transient local


class StampKind(Enum):
    """Where a message type carries its stamp."""

    NONE = 'none'
    LEADING = 'leading'  # the payload starts with a Time (Header.stamp, Clock.clock)
    FIRST_ELEMENT = 'first_element'  # a leading sequence whose elements start with one


class TopicSpec(NamedTuple):
    """One recorded topic: its name, its ROS type (``pkg/msg/Type``) and its QoS class."""

    name: str
    msgtype: str
    qos: TopicQos = TopicQos.RELIABLE


def default_qos(msgtype: str) -> TopicQos:
    """Return the QoS class of a topic type: sensor data best effort, latched types latched."""
    if msgtype in LATCHED_TYPES:
        return TopicQos.LATCHED
    if msgtype.split('/', 1)[0] in SENSOR_PACKAGES:
        return TopicQos.SENSOR
    return TopicQos.RELIABLE


def parse_topic_spec(text: str) -> TopicSpec:
    """Parse ``name:pkg/msg/Type`` (or ``name:pkg/Type``) into a ``TopicSpec``."""
    name, sep, msgtype = text.strip().partition(':')
    parts = msgtype.split('/')
    if not sep or not name or len(parts) not in (2, 3) or not all(parts):
        msg = f"topic spec {text!r} is not 'name:pkg/msg/Type'"
        raise BagError(msg)
    if len(parts) == 2:
        parts.insert(1, 'msg')
    msgtype = '/'.join(parts)
    return TopicSpec(name, msgtype, default_qos(msgtype))


def rosbags_qos(kind: TopicQos) -> Qos:
    """Return the QoS profile recorded in the bag for a topic of class ``kind``."""
    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        1 if kind is TopicQos.LATCHED else RECORD_DEPTH,
        QosReliability.BEST_EFFORT if kind is TopicQos.SENSOR else QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if kind is TopicQos.LATCHED else QosDurability.VOLATILE,
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


def msg_dirs() -> list[Path]:
    """Directories holding the crowd_msgs .msg files: the ament index first, then the repo."""
    dirs = [
        Path(prefix) / 'share' / MSG_PACKAGE / 'msg'
        for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
        if prefix
    ]
    # bag.py lives in src/crowd_bags/crowd_bags/ (symlinked there by colcon).
    dirs.append(Path(__file__).resolve().parents[2] / MSG_PACKAGE / 'msg')
    return [d for d in dirs if d.is_dir()]


def make_typestore() -> Typestore:
    """Return the Jazzy typestore with the crowd_msgs types registered."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    dirs = msg_dirs()
    if not dirs:
        msg = f'no {MSG_PACKAGE}/msg directory in AMENT_PREFIX_PATH or the source tree'
        raise BagError(msg)
    typs = {}
    for path in sorted(dirs[0].glob('*.msg')):
        typs.update(get_types_from_msg(path.read_text(), f'{MSG_PACKAGE}/msg/{path.stem}'))
    typestore.register(typs)
    return typestore


def _first_field(typestore: Typestore, msgtype: str) -> tuple[Nodetype, object] | None:
    _, fields = typestore.fielddefs[msgtype]
    return fields[0][1] if fields else None


def _starts_with_stamp(typestore: Typestore, msgtype: str) -> bool:
    first = _first_field(typestore, msgtype)
    return first is not None and first[0] == Nodetype.NAME and first[1] in STAMP_LEADING_TYPES


def stamp_kind(typestore: Typestore, msgtype: str) -> StampKind:
    """Where a message of ``msgtype`` carries the stamp it is logged at."""
    if _starts_with_stamp(typestore, msgtype):
        return StampKind.LEADING
    first = _first_field(typestore, msgtype)
    if first is not None and first[0] == Nodetype.SEQUENCE:
        # A sequence field's definition: ((element node type, element type name), bound).
        (element_node, element_type), _ = cast(tuple[tuple[Nodetype, str], int], first[1])
        if element_node == Nodetype.NAME and _starts_with_stamp(typestore, element_type):
            return StampKind.FIRST_ELEMENT
    return StampKind.NONE


def message_stamp_ns(data: bytes | memoryview, kind: StampKind) -> int | None:
    """Return the stamp (ns) a CDR payload carries, or None (no stamp, empty sequence)."""
    if kind is StampKind.NONE:
        return None
    endian = '<' if data[1] == 1 else '>'
    offset = _CDR_HEADER_SIZE
    if kind is StampKind.FIRST_ELEMENT:
        (length,) = struct.unpack_from(f'{endian}I', data, offset)
        if length == 0:
            return None
        offset += 4  # the first element's stamp follows the sequence length
    sec, nanosec = struct.unpack_from(f'{endian}iI', data, offset)
    return sec * 1_000_000_000 + nanosec if sec >= 0 else None


class LogTimeSource:
    """Chooses each message's log time (see the module docstring)."""

    def __init__(
        self, typestore: Typestore, topics: Sequence[TopicSpec], fallback_ns: Callable[[], int]
    ) -> None:
        self._kinds = {t.name: stamp_kind(typestore, t.msgtype) for t in topics}
        self._fallback_ns = fallback_ns
        self._latest_ns: int | None = None

    def log_time_ns(self, topic: str, data: bytes | memoryview) -> int:
        """Return the log time of ``data`` received on ``topic``."""
        stamp = message_stamp_ns(data, self._kinds[topic])
        if stamp is not None:
            self._latest_ns = stamp if self._latest_ns is None else max(self._latest_ns, stamp)
            return stamp
        return self._fallback_ns() if self._latest_ns is None else self._latest_ns


def _metadata_text(
    mcap_name: str, topics: Sequence[TopicSpec], digests: Mapping[str, str],
    counts: Mapping[str, int], start_ns: int, end_ns: int,
) -> str:
    """Return a metadata.yaml (rosbag2 version 9) for the bag as it stands."""
    total = sum(counts.values())
    start_ns = start_ns if total else 0
    duration = {'nanoseconds': max(0, end_ns - start_ns) if total else 0}
    starting = {'nanoseconds_since_epoch': start_ns}
    info = {
        'version': ROSBAG2_VERSION,
        'storage_identifier': 'mcap',
        'relative_file_paths': [mcap_name],
        'duration': duration,
        'starting_time': starting,
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9([rosbags_qos(t.qos)]),
                    'type_description_hash': digests[t.name],
                },
                'message_count': counts[t.name],
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': mcap_name, 'starting_time': starting, 'duration': duration,
                   'message_count': total}],
        'custom_data': None,
        'ros_distro': 'rosbags',
    }
    return str(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))


def _replace_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, so a kill never leaves half a file."""
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text, 'utf8')
    tmp.replace(path)


class BagWriter:
    """Writes raw CDR messages of fixed topics into a new rosbag2 MCAP directory.

    Use as a context manager; ``close`` (or leaving the block, also on an exception) writes
    the summary and the final metadata.yaml.
    """

    def __init__(
        self,
        path: Path | str,
        topics: Sequence[TopicSpec],
        *,
        typestore: Typestore | None = None,
        flush_period_s: float = FLUSH_PERIOD_S,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            msg = f'bag path {self.path} exists already'
            raise BagError(msg)
        if flush_period_s <= 0.0:
            msg = f'flush_period_s must be positive, got {flush_period_s}'
            raise BagError(msg)
        names = [t.name for t in topics]
        if len(set(names)) != len(names):
            msg = f'bag topics must be unique, got {names}'
            raise BagError(msg)
        self.topics = tuple(topics)
        self.typestore = typestore if typestore is not None else make_typestore()
        for topic in self.topics:
            if topic.msgtype not in self.typestore.fielddefs:
                msg = f'topic {topic.name!r}: unknown message type {topic.msgtype!r}'
                raise BagError(msg)
        self.flush_period_s = flush_period_s
        self._writer: Writer | None = None
        self._storage: McapWriter | None = None
        self._connections: dict[str, object] = {}
        self._digests: dict[str, str] = {}
        self._counts = dict.fromkeys(names, 0)
        self._unflushed = 0
        self._last_flush_s = 0.0
        self._start_ns = 2**63 - 1
        self._end_ns = 0

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def open(self) -> None:
        """Create the bag directory, the MCAP file with every topic, and metadata.yaml."""
        writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        try:
            writer.open()
        except (WriterError, OSError) as err:
            msg = f'cannot create bag {self.path}: {err}'
            raise BagError(msg) from err
        if not isinstance(writer.storage, McapWriter):
            msg = 'rosbags MCAP storage changed: pin rosbags to 0.11'
            raise BagError(msg)
        self._writer, self._storage = writer, writer.storage
        for topic in self.topics:
            conn = writer.add_connection(
                topic.name, topic.msgtype, typestore=self.typestore,
                offered_qos_profiles=[rosbags_qos(topic.qos)],
            )
            self._connections[topic.name] = conn
            self._digests[topic.name] = conn.digest
        self._flush_file()

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        """Append one CDR message of ``topic`` logged at ``log_time_ns``."""
        if self._writer is None:
            msg = f'bag {self.path} is not open'
            raise BagError(msg)
        conn = self._connections.get(topic)
        if conn is None:
            msg = f'topic {topic!r} is not one of the bag topics {list(self._connections)}'
            raise BagError(msg)
        self._writer.write(conn, log_time_ns, data)  # type: ignore[arg-type]
        self._counts[topic] += 1
        self._unflushed += 1
        self._start_ns = min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        if time.monotonic() - self._last_flush_s >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Put every message written so far on disk as a complete chunk."""
        if self._storage is None:
            return
        if self._unflushed:
            self._storage.close_chunk()
            self._unflushed = 0
        self._flush_file()

    def _flush_file(self) -> None:
        assert self._storage is not None
        self._storage.bio.flush()
        _replace_text(self.path / 'metadata.yaml', _metadata_text(
            self._storage.path.name, self.topics, self._digests, self._counts,
            self._start_ns, self._end_ns,
        ))
        self._last_flush_s = time.monotonic()

    def close(self) -> None:
        """Write the MCAP summary and the final metadata.yaml; safe to call twice."""
        writer, self._writer, self._storage = self._writer, None, None
        if writer is not None:
            writer.close()


def mcap_file(path: Path) -> Path:
    """The one .mcap file of the rosbag2 directory ``path`` (BagError: missing, or not one)."""
    if not path.is_dir():
        msg = f'bag {path} does not exist (expected a rosbag2 directory)'
        raise BagError(msg)
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        msg = f'bag {path} must hold exactly one .mcap file, found {len(files)}'
        raise BagError(msg)
    return files[0]


def _open_reader(path: Path) -> AnyReader:
    mcap_file(path)
    try:
        reader = AnyReader([path])
        reader.open()
    except (AnyReaderError, ReaderError, TypesysError, McapError, OSError, KeyError,
            ValueError, struct.error) as err:
        msg = f'cannot read bag {path}: {err} (a killed recording needs crowd_bags.recovery)'
        raise BagError(msg) from err
    return reader


def read_messages(
    path: Path | str, topics: Sequence[str] | None = None
) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, message)`` in log-time order, decoded from the bag's own
    definitions (no workspace types needed, so the messages are typed by their topic, not
    statically); ``topics`` restricts the topics read."""
    reader = _open_reader(Path(path))
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if not conns:  # rosbags reads every connection when given none
            return
        for conn, log_time_ns, data in reader.messages(connections=conns):
            yield conn.topic, log_time_ns, reader.deserialize(data, conn.msgtype)
    finally:
        reader.close()


def message_counts(path: Path | str) -> dict[str, int]:
    """Return the number of messages per topic of a closed (or recovered) bag."""
    reader = _open_reader(Path(path))
    try:
        counts: dict[str, int] = {}
        for conn in reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
        return counts
    finally:
        reader.close()

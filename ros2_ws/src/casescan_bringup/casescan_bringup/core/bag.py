"""rosbag2 (MCAP storage) writing with regular flushes, and recovery of a bag cut by a kill.

Writing goes through ``rosbags`` (its MCAP storage writer). rosbags keeps the pending chunk in
memory and writes it once it exceeds 1 MiB, and only writes the MCAP summary, the footer and
``metadata.yaml`` on close. :class:`BagWriter` therefore closes the pending chunk and flushes
the file at a fixed cadence: after a SIGKILL the file on disk holds the header and every
flushed chunk, and :func:`recover_bag` rebuilds a complete bag (summary, footer,
``metadata.yaml``) from it. Everything up to the last flushed chunk is kept.

Bags are self-describing: every connection carries its full message definition (casescan_msgs
included), so any rosbag2 reader decodes them without the message packages.

Free space: :class:`BagWriter` refuses a message (:class:`~casescan_bringup.errors.DiskFull`)
when writing it would leave less than ``min_free_bytes`` plus what closing the bag needs
(:meth:`BagWriter.close_reserve`: the pending chunk, the MCAP summary, ``metadata.yaml``) free
on the bag's file system, so the bag can always be closed and read.
"""
from __future__ import annotations

import os
import shutil
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..errors import BagError, DiskFull

#: rosbag2 metadata version written: 8 is the version of ROS 2 Jazzy's rosbag2.
BAG_VERSION = 8
#: ``ros_distro`` of the metadata (rosbags writes its own name there; rosbag2 the distro).
ROS_DISTRO = 'jazzy'
#: Free space is read from the file system (``statvfs``) at least every this many bytes written
#: and every :data:`SPACE_CHECK_PERIOD` s; in between it is estimated from the bytes written.
SPACE_CHECK_BYTES = 2**20
#: Exit code of the recorder after it closed its bag because the disk was full
#: (:class:`~casescan_bringup.errors.DiskFull`); the session runner reports a full disk.
EXIT_DISK_FULL = 3
SPACE_CHECK_PERIOD = 0.1
MCAP_MAGIC = b'\x89MCAP0\r\n'
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6


@dataclass(frozen=True)
class TopicSpec:
    """A recorded topic: name, type and the QoS to subscribe (and to offer on playback).

    :param name: topic name, relative (resolved in the recorder's namespace) or absolute.
    :param msgtype: ROS type name ``pkg/msg/Type``.
    :param durability: ``'volatile'`` or ``'transient_local'`` (latched topics).
    :param reliability: ``'reliable'`` or ``'best_effort'``.
    :param depth: history depth (keep last).
    """

    name: str
    msgtype: str
    durability: str = 'volatile'
    reliability: str = 'reliable'
    depth: int = 100

    def rosbags_qos(self) -> Qos:
        """Return the QoS in rosbags' form, for ``offered_qos_profiles`` of the metadata."""
        return Qos(
            history=QosHistory.KEEP_LAST, depth=int(self.depth),
            reliability=(QosReliability.RELIABLE if self.reliability == 'reliable'
                         else QosReliability.BEST_EFFORT),
            durability=(QosDurability.TRANSIENT_LOCAL if self.durability == 'transient_local'
                        else QosDurability.VOLATILE),
            deadline=QosTime(0, 0), lifespan=QosTime(0, 0),
            liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=QosTime(0, 0),
            avoid_ros_namespace_conventions=False)


#: The topics of a scan session (names relative to the session namespace, /clock absolute).
SESSION_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec('scan_plan', 'casescan_msgs/msg/ScanPlan', 'transient_local', depth=1),
    TopicSpec('scan_path', 'geometry_msgs/msg/PoseArray', 'transient_local', depth=1),
    TopicSpec('scan_path_markers', 'visualization_msgs/msg/MarkerArray', 'transient_local',
              depth=1),
    TopicSpec('points', 'sensor_msgs/msg/PointCloud2', depth=500),
    TopicSpec('scanner_pose', 'geometry_msgs/msg/PoseStamped', depth=500),
    TopicSpec('joint_states', 'sensor_msgs/msg/JointState', depth=500),
    TopicSpec('sim/status', 'casescan_msgs/msg/ScanProgress', depth=100),
    TopicSpec('io/state', 'casescan_msgs/msg/IoState', depth=100),
    TopicSpec('io/events', 'casescan_msgs/msg/IoEvent', 'transient_local', depth=100),
    TopicSpec('io/scanner/trigger', 'std_msgs/msg/Bool', 'transient_local', depth=10),
    TopicSpec('/clock', 'rosgraph_msgs/msg/Clock', depth=100),
    # the scene: the cell's frame tree and the URDF (RViz, Foxglove)
    TopicSpec('/tf', 'tf2_msgs/msg/TFMessage', depth=500),
    TopicSpec('/tf_static', 'tf2_msgs/msg/TFMessage', 'transient_local', depth=10),
    TopicSpec('robot_description', 'std_msgs/msg/String', 'transient_local', depth=1),
)


def make_typestore(msg_dirs: Iterable[tuple[str, Path]] = ()) -> Typestore:
    """Typestore of ROS 2 Jazzy plus the message packages in ``msg_dirs``.

    :param msg_dirs: pairs (package name, directory holding its ``*.msg`` files), e.g.
        ``('casescan_msgs', <share>/casescan_msgs/msg)``.
    :returns: a rosbags typestore that can serialize and describe every registered type.
    :raises BagError: when a directory is missing or holds no ``.msg`` file.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for package, directory in msg_dirs:
        files = sorted(Path(directory).glob('*.msg'))
        if not files:
            raise BagError(f'no .msg files in {directory} (message package {package!r})')
        for path in files:
            types.update(get_types_from_msg(path.read_text(), f'{package}/msg/{path.stem}'))
    store.register(types)
    return store


class BagWriter:
    """rosbag2 writer with MCAP storage that keeps the file readable up to its last flush.

    :param path: bag directory to create (must not exist).
    :param topics: topics to record; their connections are created at :meth:`open`.
    :param typestore: typestore knowing every ``msgtype`` of ``topics``.
    :param flush_period: close the pending chunk and flush the file at least this often, s.
    :param fsync: also ``fsync`` on every flush (survives a power loss, costs latency).
    :param min_free_bytes: bytes that must stay free on the bag's file system besides what
        closing the bag needs (:meth:`close_reserve`); a message that would eat into them is
        refused with :class:`~casescan_bringup.errors.DiskFull` (the bag stays closable).
    :raises BagError: when a topic type is unknown to the typestore, ``flush_period <= 0`` or
        ``min_free_bytes < 0``.
    """

    def __init__(self, path: Path, topics: Sequence[TopicSpec], typestore: Typestore,
                 flush_period: float = 0.5, fsync: bool = False,
                 min_free_bytes: int = 0) -> None:
        """Validate the configuration; the bag is created by :meth:`open`."""
        if not flush_period > 0:
            raise BagError(f'flush_period must be > 0 s, got {flush_period}')
        if min_free_bytes < 0:
            raise BagError(f'min_free_bytes must be >= 0, got {min_free_bytes}')
        unknown = [t.msgtype for t in topics if t.msgtype not in typestore.fielddefs]
        if unknown:
            raise BagError(f'message types not in the typestore: {sorted(set(unknown))}')
        names = [t.name for t in topics]
        if len(set(names)) != len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise BagError(f'topics listed twice: {twice}')
        self.path = Path(path)
        self.topics = list(topics)
        self.typestore = typestore
        self.flush_period = float(flush_period)
        self.fsync = bool(fsync)
        self.min_free_bytes = int(min_free_bytes)
        self.counts: dict[str, int] = {t.name: 0 for t in topics}
        self.bytes_written = 0
        self.flushes = 0
        self._writer: Optional[Writer] = None
        self._connections: dict = {}
        self._last_flush = time.monotonic()
        self._dirty = False
        #: Free bytes at the last ``statvfs``, when it was read, bytes written since.
        self._free = 0
        self._free_at = -1e9
        self._since_free = 0

    def free_bytes(self) -> int:
        """Free bytes for an unprivileged writer on the file system of the bag (``statvfs``).

        Read on the bag directory once it exists, else on its nearest existing parent.
        """
        where = self.path
        while not where.exists() and where != where.parent:
            where = where.parent
        st = os.statvfs(where)
        return int(st.f_bavail) * int(st.f_frsize)

    def close_reserve(self, extra: int = 0) -> int:
        """Bytes that closing the bag writes, with ``extra`` more bytes in the pending chunk.

        The pending chunk (rosbags writes it once it exceeds 1 MiB, or :meth:`flush` does),
        its message indexes and chunk index, the summary (schemas, channels, one chunk index
        per chunk written, statistics), the metadata record and ``metadata.yaml``; rounded up
        generously (64 KiB more), so the estimate is never short.

        :param extra: bytes of a message about to be written.
        """
        storage = self._writer.storage if self._writer is not None else None
        pending = storage.chunk.bio.tell() if storage is not None else 0
        chunks = len(storage.chunks) if storage is not None else 0
        defs = sum(len(s.data) + 64 for s in storage.schemas) if storage is not None else 0
        channels = len(self.topics)
        per_chunk = 128 + 26 * channels          # chunk index + message index records
        metadata = 4096 + 1024 * channels        # rosbag2 metadata: record and metadata.yaml
        return (pending + int(extra) + 32 * (int(extra) // 2**20 + 1) + defs
                + 512 * channels + per_chunk * (chunks + 2) + 2 * metadata + 2**16)

    def check_space(self, extra: int = 0) -> None:
        """Refuse ``extra`` more bytes when they would leave too little free space.

        Free space is read with ``statvfs`` every :data:`SPACE_CHECK_BYTES` bytes and every
        :data:`SPACE_CHECK_PERIOD` s, and whenever the estimate comes within one
        :data:`SPACE_CHECK_BYTES` of the limit; in between it is the last reading minus the
        bytes written since.

        :param extra: bytes about to be written.
        :raises DiskFull: when fewer than ``min_free_bytes + close_reserve(extra)`` bytes would
            stay free.
        """
        needed = self.min_free_bytes + self.close_reserve(extra)
        now = time.monotonic()
        estimate = self._free - self._since_free - int(extra)
        if (self._since_free >= SPACE_CHECK_BYTES or now - self._free_at >= SPACE_CHECK_PERIOD
                or estimate < needed + SPACE_CHECK_BYTES):
            self._free = self.free_bytes()
            self._free_at = now
            self._since_free = 0
            estimate = self._free - int(extra)
        if estimate < needed:
            raise DiskFull(self._free - self._since_free, needed, str(self.path))

    def open(self) -> None:
        """Create the bag directory and the connections, and flush them to disk.

        :raises DiskFull: when the file system has less than ``min_free_bytes`` plus what
            closing an empty bag needs free.
        :raises BagError: when the directory exists or the storage cannot be created.
        """
        self.check_space()
        try:
            writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            writer.open()
        except Exception as exc:  # rosbags raises WriterError or OSError
            raise BagError(f'cannot create bag {self.path}: {exc}') from exc
        storage = writer.storage
        if not (hasattr(storage, 'close_chunk') and hasattr(storage, 'bio')
                and hasattr(storage, 'chunk')):
            writer.abort()
            raise BagError('this rosbags version has no incremental MCAP chunk flushing '
                           '(expected McapWriter.close_chunk/bio/chunk; rosbags 0.11 has them)')
        self._writer = writer
        for topic in self.topics:
            self._connections[topic.name] = writer.add_connection(
                topic.name, topic.msgtype, typestore=self.typestore,
                serialization_format='cdr', offered_qos_profiles=[topic.rosbags_qos()])
        self._dirty = True
        self.flush()

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing."""
        return self._writer is not None

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message; flush when the flush period has passed.

        :param topic: a topic given at construction.
        :param timestamp_ns: receive time, ns since the epoch.
        :param data: the serialized message.
        :raises DiskFull: when the message would leave too little free space (it is not
            written; the bag can still be closed).
        :raises BagError: when the bag is not open or the topic is unknown.
        """
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        try:
            connection = self._connections[topic]
        except KeyError:
            raise BagError(f'topic {topic!r} is not recorded in {self.path}') from None
        self.check_space(len(data))
        self._writer.write(connection, int(timestamp_ns), data)
        self.counts[topic] += 1
        self.bytes_written += len(data)
        self._since_free += len(data) + 31
        self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the pending MCAP chunk (if any) and flush the file to the operating system."""
        self._last_flush = time.monotonic()
        if self._writer is None or not self._dirty:
            return
        storage = self._writer.storage
        chunk = storage.chunk
        if chunk.bio.tell():
            if not chunk.msgs:
                # A chunk of schema/channel records only: give it a valid (empty) time range.
                chunk.message_start_time = chunk.message_end_time = 0
            storage.close_chunk()
        storage.bio.flush()
        if self.fsync:
            os.fsync(storage.bio.fileno())
        self.flushes += 1
        self._dirty = False

    def maybe_flush(self) -> None:
        """Flush if the flush period has passed (call it when idle)."""
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def set_custom_data(self, key: str, value: str) -> None:
        """Store a key/value pair in ``custom_data`` of ``metadata.yaml`` (written on close)."""
        if self._writer is not None:
            self._writer.set_custom_data(key, value)

    def close(self) -> None:
        """Write the MCAP summary, the footer and ``metadata.yaml``; the bag is complete."""
        writer, self._writer = self._writer, None
        if writer is not None:
            close_writer(writer)


def close_writer(writer: Writer) -> None:
    """Close a rosbags writer with ``ros_distro`` :data:`ROS_DISTRO` in the metadata.

    rosbags writes ``ros_distro: rosbags`` into ``metadata.yaml`` and into the metadata
    record inside the MCAP file; rosbag2 writes the distro it was built for. Both copies are
    written with :data:`ROS_DISTRO`.

    :param writer: an open rosbags ``Writer``.
    """
    storage = writer.storage
    wrong, right = 'ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}'
    if storage is not None:
        close_storage = storage.close

        def close_with_distro(version: int, metadata: str) -> None:
            close_storage(version, metadata.replace(wrong, right))
        storage.close = close_with_distro
    metapath = writer.metapath
    writer.close()
    text = metapath.read_text('utf8')
    if wrong in text:
        tmp = metapath.with_suffix('.yaml.tmp')
        tmp.write_text(text.replace(wrong, right), 'utf8')
        tmp.replace(metapath)


# --------------------------------------------------------------------------------------------
# Recovery of a bag whose writer was killed


@dataclass
class McapContent:
    """What a (possibly truncated) MCAP file holds, read record by record.

    :ivar schemas: schema id -> (name, encoding, data).
    :ivar channels: channel id -> (schema id, topic, message encoding, metadata dict).
    :ivar messages: (channel id, log time ns, data) in file order.
    :ivar complete: whether the file ends with a valid footer and magic.
    :ivar good_bytes: bytes up to the end of the last complete record.
    :ivar size: file size, bytes.
    """

    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    good_bytes: int = 0
    size: int = 0


def _read_str(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _decompress(data: bytes, compression: str) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        from backports import zstd
        return zstd.decompress(data)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f'unsupported MCAP chunk compression {compression!r}')


def _parse_records(buf: memoryview, content: McapContent, top_level: bool) -> int:
    """Parse the records in ``buf``; return the offset after the last complete record."""
    pos = 0
    end = len(buf)
    while pos + 9 <= end:
        op = buf[pos]
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        body_start = pos + 9
        if body_start + length > end:
            break  # truncated record: stop here
        body = buf[body_start:body_start + length]
        try:
            if op == _OP_SCHEMA:
                (sid,) = struct.unpack_from('<H', body, 0)
                name, p = _read_str(body, 2)
                encoding, p = _read_str(body, p)
                (n,) = struct.unpack_from('<I', body, p)
                content.schemas[sid] = (name, encoding, bytes(body[p + 4:p + 4 + n]).decode())
            elif op == _OP_CHANNEL:
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, p = _read_str(body, 4)
                encoding, p = _read_str(body, p)
                (n,) = struct.unpack_from('<I', body, p)
                meta: dict[str, str] = {}
                q, stop = p + 4, p + 4 + n
                while q < stop:
                    key, q = _read_str(body, q)
                    value, q = _read_str(body, q)
                    meta[key] = value
                content.channels[cid] = (sid, topic, encoding, meta)
            elif op == _OP_MESSAGE:
                (cid,) = struct.unpack_from('<H', body, 0)
                (log_time,) = struct.unpack_from('<Q', body, 6)
                content.messages.append((cid, log_time, bytes(body[22:])))
            elif op == _OP_CHUNK and top_level:
                compression, p = _read_str(body, 28)
                (csize,) = struct.unpack_from('<Q', body, p)
                records = _decompress(bytes(body[p + 8:p + 8 + csize]), compression)
                _parse_records(memoryview(records), content, top_level=False)
            elif op == _OP_FOOTER and top_level:
                content.complete = bytes(buf[body_start + length:body_start + length + 8]) \
                    == MCAP_MAGIC
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            if not top_level:
                raise BagError(f'corrupt record {op:#x} inside a chunk: {exc}') from exc
            break
        pos = body_start + length
        if op == _OP_FOOTER:
            break
    return pos


def read_mcap_records(path: Path) -> McapContent:
    """Read every complete record of an MCAP file, also one cut short by a kill.

    :param path: the ``.mcap`` file.
    :returns: its schemas, channels and messages (those of complete chunks only).
    :raises BagError: when the file is not MCAP (bad magic) or a chunk is corrupt.
    """
    data = Path(path).read_bytes()
    content = McapContent(size=len(data))
    if data[:8] != MCAP_MAGIC:
        raise BagError(f'{path} is not an MCAP file (bad magic)')
    view = memoryview(data)
    content.good_bytes = 8 + _parse_records(view[8:], content, top_level=True)
    return content


@dataclass
class RecoveryResult:
    """Outcome of :func:`recover_bag`.

    :ivar files: the storage files that were read.
    :ivar message_counts: recovered messages per topic.
    :ivar lost_bytes: bytes at the end of truncated files that did not form complete records.
    :ivar truncated: whether any file lacked its summary/footer.
    """

    files: list[str]
    message_counts: dict[str, int]
    lost_bytes: int
    truncated: bool


def _digest(store_cache: dict, msgtype: str, msgdef: str) -> str:
    if msgtype not in store_cache:
        store = get_typestore(Stores.EMPTY)
        types: dict = {}
        sep = '=' * 80 + '\n'
        parts = msgdef.split(sep)
        types.update(get_types_from_msg(parts[0], msgtype))
        for part in parts[1:]:
            header, text = part.split('\n', 1)
            types.update(get_types_from_msg(text, header.removeprefix('MSG: ').strip()))
        store.register(types)
        store_cache[msgtype] = store.hash_rihs01(msgtype)
    return store_cache[msgtype]


def recover_bag(bag_dir: Path) -> RecoveryResult:
    """Rebuild a complete rosbag2 (MCAP) from the storage files of an unclosed bag.

    The truncated files are moved to ``<bag_dir>/truncated/`` and replaced by one complete
    MCAP file with the same messages (everything in complete records), and ``metadata.yaml``
    is written, so that rosbags, ``ros2 bag info`` and ``ros2 bag play`` read the bag.

    :param bag_dir: bag directory holding one or more ``*.mcap`` files.
    :returns: what was recovered.
    :raises BagError: when there is no MCAP file or none has a readable header.
    """
    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob('*.mcap'))
    if not files:
        raise BagError(f'{bag_dir} holds no .mcap file: nothing to recover')
    contents = [read_mcap_records(f) for f in files]
    work = bag_dir.parent / f'.{bag_dir.name}.recover-{os.getpid()}'
    if work.exists():
        shutil.rmtree(work)
    work.mkdir()
    target = work / bag_dir.name
    counts: dict[str, int] = {}
    cache: dict = {}
    try:
        writer = Writer(target, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        connections: dict[tuple[str, str, str], object] = {}
        for content in contents:
            local: dict[int, object] = {}
            for cid, (sid, topic, encoding, meta) in content.channels.items():
                name, _, msgdef = content.schemas.get(sid, ('', '', ''))
                if not name:
                    continue
                key = (topic, name, encoding)
                if key not in connections:
                    qos = parse_qos(meta['offered_qos_profiles']) \
                        if meta.get('offered_qos_profiles') else []
                    connections[key] = writer.add_connection(
                        topic, name, msgdef=msgdef, rihs01=_digest(cache, name, msgdef),
                        serialization_format=encoding, offered_qos_profiles=qos)
                    counts.setdefault(topic, 0)
                local[cid] = connections[key]
            for cid, stamp, data in content.messages:
                conn = local.get(cid)
                if conn is None:
                    continue
                writer.write(conn, stamp, data)
                counts[conn.topic] += 1
        close_writer(writer)
        keep = bag_dir / 'truncated'
        keep.mkdir(exist_ok=True)
        for f in files:
            f.replace(keep / (f.name + '.truncated'))
        old_meta = bag_dir / 'metadata.yaml'
        if old_meta.exists():
            old_meta.replace(keep / 'metadata.yaml.old')
        for produced in target.iterdir():
            produced.replace(bag_dir / produced.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return RecoveryResult(
        files=[f.name for f in files], message_counts=counts,
        lost_bytes=sum(c.size - c.good_bytes for c in contents),
        truncated=any(not c.complete for c in contents))


def bag_needs_recovery(bag_dir: Path) -> bool:
    """Whether ``bag_dir`` is an unclosed bag: storage files but no ``metadata.yaml``.

    :raises BagError: when ``bag_dir`` is not a directory.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir} is not a bag directory')
    return not (bag_dir / 'metadata.yaml').exists() and any(bag_dir.glob('*.mcap'))


def ensure_readable(bag_dir: Path) -> Optional[RecoveryResult]:
    """Recover ``bag_dir`` if it was not closed; do nothing for a complete bag.

    :returns: the recovery result, or None when the bag was complete.
    :raises BagError: when the directory is not a bag.
    """
    bag_dir = Path(bag_dir)
    if bag_needs_recovery(bag_dir):
        return recover_bag(bag_dir)
    if not (bag_dir / 'metadata.yaml').exists():
        raise BagError(f'{bag_dir} is not a rosbag2 directory (no metadata.yaml, no .mcap file)')
    return None

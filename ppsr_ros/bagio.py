"""rosbag2 bags with MCAP storage: writing, reading, inspecting and recovering (no rclpy).

A bag is a directory with ``metadata.yaml`` (rosbag2 format version 9) and one or more ``.mcap``
files, chunk-compressed with zstd by MCAP itself, each channel carrying its ``ros2msg`` schema (the
full message definition with its dependencies, as rosbag2 writes it), its type hash and offered QoS.
They open in rosbags' ``AnyReader``, in ``mcap`` + ``mcap_ros2``, in ``ros2 bag`` and Foxglove.

Everything that holds a file is a context manager; an existing bag is never overwritten.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ppsr_ros.errors import BagError, one_line
from ppsr_ros.interfaces import typestore
from ppsr_ros.mcap_writer import WRITERS, LibraryWriter, McapWriter, make_writer

__all__ = [
    'BagInfo',
    'BagWriter',
    'TopicInfo',
    'bag_info',
    'check_bag',
    'load_yaml',
    'qos_dict',
    'read_messages',
    'recover_bag',
]

METADATA = 'metadata.yaml'
#: the MCAP metadata record that carries a bag's custom_data in every file
CUSTOM_RECORD = 'ppsr_ros.custom_data'
ROSBAG2_VERSION = 9


@dataclass
class TopicInfo:
    """One topic of a bag."""

    name: str
    type: str
    count: int = 0
    type_hash: str = ''
    qos: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class BagInfo:
    """What ``metadata.yaml`` says about a bag."""

    path: Path
    files: list[str]
    topics: dict[str, TopicInfo]
    start_ns: int
    end_ns: int
    message_count: int
    custom: dict[str, str] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9


def qos_dict(reliable: bool, depth: int, transient_local: bool = False) -> dict[str, Any]:
    """The rosbag2 v9 ``offered_qos_profiles`` entry for a QoS."""
    zero = {'sec': 0, 'nsec': 0}
    return {
        'history': 'keep_last', 'depth': depth,
        'reliability': 'reliable' if reliable else 'best_effort',
        'durability': 'transient_local' if transient_local else 'volatile',
        'deadline': dict(zero), 'lifespan': dict(zero), 'liveliness': 'automatic',
        'liveliness_lease_duration': dict(zero), 'avoid_ros_namespace_conventions': False,
    }


class BagWriter:
    """Write raw CDR messages into a new rosbag2/MCAP bag directory.

    Args:
        path: the bag directory to create; refused when it exists.
        max_file_bytes: start a new ``.mcap`` file past this size (0 = never).
        max_file_seconds: start a new ``.mcap`` file past this duration of data (0 = never).
        chunk_bytes: MCAP chunk size before compression.
        compression: ``'zstd'``, ``'lz4'`` or ``'none'``.
        file_stem: files are named ``<file_stem>_<i>.mcap``; the directory's name when omitted.
        custom: the bag's ``custom_data`` (e.g. world, layout, seed of the recording): written into
            ``metadata.yaml`` on close and, as an MCAP metadata record ``ppsr_ros.custom_data``, at the
            start of every file, so that :func:`recover_bag` can rebuild it after a crash.
        writer: ``'fast'`` (:class:`ppsr_ros.mcap_writer.McapWriter`) or ``'library'``
            (``mcap.writer.Writer``: the same bytes, a dearer per-message path); default: the environment's
            ``PPSR_MCAP_WRITER``, else ``'fast'`` (README: Bags, for the measurement behind the choice).

    Raises:
        BagError: when the path exists or cannot be created.
    """

    def __init__(self, path: str | os.PathLike[str], *, max_file_bytes: int = 0,
                 max_file_seconds: float = 0.0, chunk_bytes: int = 1 << 20,
                 compression: str = 'zstd', file_stem: str = '', custom: dict[str, str] | None = None,
                 writer: str = '') -> None:
        self.path = Path(path)
        self._writer_kind = writer or os.environ.get('PPSR_MCAP_WRITER', '') or 'fast'
        if self._writer_kind not in WRITERS:
            raise BagError(f'unknown MCAP writer {self._writer_kind!r} (PPSR_MCAP_WRITER); expected one of '
                           f'{", ".join(WRITERS)}')
        self.custom = {str(k): str(v) for k, v in (custom or {}).items()}
        self._stem = file_stem or self.path.name
        if self.path.exists():
            raise BagError(f'{self.path}: exists; refusing to overwrite a bag')
        kinds = {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}
        if compression not in kinds:
            raise BagError(f'unknown compression {compression!r}; expected one of {sorted(kinds)}')
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot create bag directory: {exc.strerror}') from exc
        self._compression = kinds[compression]
        self._chunk_bytes = chunk_bytes
        self._max_bytes = max_file_bytes
        self._max_ns = int(max_file_seconds * 1e9)
        self.topics: dict[str, TopicInfo] = {}
        self._channel_ids: dict[str, int] = {}
        self._files: list[dict[str, Any]] = []
        self._stream: Any = None
        self._writer: McapWriter | LibraryWriter | None = None
        self._file_start_ns: int | None = None
        self.closed = False
        self._open_file()

    # -- context manager ------------------------------------------------------------------------
    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- public API -----------------------------------------------------------------------------
    def add_topic(self, name: str, msgtype: str, *, qos: Sequence[dict[str, Any]] = ()) -> None:
        """Declare a topic before writing to it.

        Raises:
            BagError: when the message type is unknown to the typestore.
        """
        if name in self.topics:
            return
        store = typestore()
        if msgtype not in store.fielddefs:
            raise BagError(f'{name}: message type {msgtype} is not known; cannot embed its definition')
        self.topics[name] = TopicInfo(name, msgtype, 0, store.hash_rihs01(msgtype), list(qos))
        self._register(name)

    def write(self, topic: str, timestamp_ns: int, data: bytes, publish_ns: int = 0) -> None:
        """Append one serialised message (CDR bytes) received at ``timestamp_ns``.

        ``publish_ns`` is the publisher's send time when known (the MCAP publish time); the receive
        time stands in for it otherwise.
        """
        writer = self._writer
        assert writer is not None, 'bag is closed'
        if self._file_start_ns is None:
            self._file_start_ns = timestamp_ns
        elif (self._max_ns and timestamp_ns - self._file_start_ns >= self._max_ns) or (
                self._max_bytes and self._stream.tell() >= self._max_bytes):
            self._close_file()
            self._open_file()
            self._file_start_ns = timestamp_ns
            writer = self._writer
        info = self.topics[topic]
        info.count += 1
        writer.add_message(self._channel_ids[topic], timestamp_ns, data, publish_ns or timestamp_ns, info.count)

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the operating system (survives SIGKILL)."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``."""
        if self.closed:
            return
        self._close_file()
        self.closed = True
        write_metadata(self.path, self.topics, self._files, self.custom)

    # -- internals ------------------------------------------------------------------------------
    def _open_file(self) -> None:
        name = f'{self._stem}_{len(self._files)}.mcap'
        self._stream = open(self.path / name, 'wb')  # noqa: SIM115 (closed in _close_file)
        self._writer = make_writer(self._stream, chunk_bytes=self._chunk_bytes, compression=self._compression,
                                   kind=self._writer_kind)
        self._writer.start(profile='ros2', library='ppsr_ros')
        if self.custom:
            self._writer.add_metadata(CUSTOM_RECORD, self.custom)
        self._files.append({'path': name, 'start': 0, 'end': 0, 'message_count': 0})
        self._file_start_ns = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids = {}
        for topic in self.topics:
            self._register(topic)

    def _register(self, topic: str) -> None:
        assert self._writer is not None
        info = self.topics[topic]
        if info.type not in self._schema_ids:
            msgdef, _ = typestore().generate_msgdef(info.type, ros_version=2)
            self._schema_ids[info.type] = self._writer.register_schema(info.type, 'ros2msg', msgdef.encode())
        self._channel_ids[topic] = self._writer.register_channel(
            topic, 'cdr', self._schema_ids[info.type],
            {'offered_qos_profiles': yaml.safe_dump(info.qos, sort_keys=False), 'topic_type_hash': info.type_hash})

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._stream.close()
            start, end = self._writer.message_times
            self._files[-1].update(start=start, end=end, message_count=self._writer.message_count)
            self._writer = None


def write_metadata(path: Path, topics: dict[str, TopicInfo], files: list[dict[str, Any]],
                   custom: dict[str, str] | None = None) -> None:
    """Write ``metadata.yaml`` (rosbag2 v9) atomically."""
    start = min((f['start'] for f in files if f['message_count']), default=0)
    end = max((f['end'] for f in files if f['message_count']), default=0)
    info = {
        'version': ROSBAG2_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type, 'serialization_format': 'cdr',
                                'offered_qos_profiles': t.qos, 'type_description_hash': t.type_hash},
             'message_count': t.count}
            for t in topics.values()
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [
            {'path': f['path'], 'starting_time': {'nanoseconds_since_epoch': f['start']},
             'duration': {'nanoseconds': max(0, f['end'] - f['start'])}, 'message_count': f['message_count']}
            for f in files
        ],
        'custom_data': {'writer': 'ppsr_ros', **(custom or {})},
        'ros_distro': 'jazzy',
    }
    tmp = path / (METADATA + '.tmp')
    tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
    tmp.replace(path / METADATA)


# -- reading --------------------------------------------------------------------------------------
#: larger metadata files are refused (a real one is a few KB per topic)
YAML_LIMIT_BYTES = 1 << 20
_MAGIC = b'\x89MCAP0\r\n'
_FOOTER = struct.Struct('<BQQQI')  # opcode, length, summary_start, summary_offset_start, summary_crc


class _NoAliasLoader(yaml.SafeLoader):
    """YAML's safe loader without aliases: a few KB of nested aliases expand to gigabytes."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(None, None, 'aliases (*name) are not allowed here', mark)
        return super().compose_node(parent, index)


def load_yaml(path: Path, *, limit: int = YAML_LIMIT_BYTES) -> Any:
    """A YAML file read safely: no tags beyond plain data, no aliases, at most ``limit`` bytes.

    Raises:
        BagError: one line naming the file, line and problem.
    """
    try:
        if path.stat().st_size > limit:
            raise BagError(f'{path}: {path.stat().st_size} bytes, more than the {limit} a metadata file may have')
        text = path.read_bytes().decode('utf-8')
        return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 (a safe loader)
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {exc.strerror or exc}') from exc
    except UnicodeDecodeError as exc:
        raise BagError(f'{path}: not text (byte {exc.start} is not UTF-8)') from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        raise BagError(f'{path}: not valid YAML{where}: {getattr(exc, "problem", None) or exc}') from exc


def _field(doc: Any, key: str, kind: type | tuple[type, ...], where: str, *, minimum: int | None = None) -> Any:
    """``doc[key]`` checked to be of ``kind`` (and ``>= minimum``), or a one-line BagError."""
    if not isinstance(doc, dict):
        raise BagError(f'{where}: expected a mapping, found {type(doc).__name__}')
    if key not in doc:
        raise BagError(f'{where}: no {key!r}')
    value = doc[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is int):
        raise BagError(f'{where}: {key!r} is {value!r:.60}, expected {getattr(kind, "__name__", kind)}')
    if minimum is not None and value < minimum:
        raise BagError(f'{where}: {key!r} is {value}, expected >= {minimum}')
    return value


_TOPIC = re.compile(r'/[A-Za-z0-9_~{}/]*')
_TYPE = re.compile(r'[A-Za-z][A-Za-z0-9_]*/(msg/)?[A-Za-z][A-Za-z0-9_]*')


def _parse_metadata(meta: Path, doc: Any) -> tuple[dict[str, TopicInfo], list[str], int, int, int, dict[str, str]]:
    where = str(meta)
    info = _field(doc, 'rosbag2_bagfile_information', dict, where)
    where = f'{meta}: rosbag2_bagfile_information'
    version = _field(info, 'version', int, where)
    if not 1 <= version <= ROSBAG2_VERSION:
        raise BagError(f'{meta}: rosbag2 metadata version {version}; this reads versions 1..{ROSBAG2_VERSION}')
    storage = info.get('storage_identifier', 'mcap')
    if storage != 'mcap':
        raise BagError(f'{meta}: storage {storage!r}; only mcap bags are read (ros2 bag convert makes one)')
    topics = {}
    for i, entry in enumerate(_field(info, 'topics_with_message_count', list, where)):
        w = f'{meta}: topic {i}'
        md = _field(entry, 'topic_metadata', dict, w)
        name, msgtype = _field(md, 'name', str, w), _field(md, 'type', str, w)
        if not _TOPIC.fullmatch(name) or not _TYPE.fullmatch(msgtype):
            raise BagError(f'{w}: {name!r:.60} of type {msgtype!r:.60} is not a ROS topic name and message type')
        qos = md.get('offered_qos_profiles') or []
        if isinstance(qos, str):  # rosbag2 before version 9 kept the profiles as a YAML string
            try:
                qos = yaml.load(qos, Loader=_NoAliasLoader) or []  # noqa: S506 (a safe loader)
            except yaml.YAMLError:
                qos = []
        type_hash = md.get('type_description_hash', '')
        topics[name] = TopicInfo(name, msgtype, _field(entry, 'message_count', int, w, minimum=0),
                                 type_hash if isinstance(type_hash, str) else '',
                                 qos if isinstance(qos, list) else [])
    files = _field(info, 'relative_file_paths', list, where)
    for f in files:
        if not isinstance(f, str) or not f or Path(f).is_absolute() or '..' in Path(f).parts:
            raise BagError(f'{meta}: file {f!r:.60} is not a path inside the bag directory')
    start = _field(_field(info, 'starting_time', dict, where), 'nanoseconds_since_epoch', int,
                   f'{where}: starting_time', minimum=0)
    duration = _field(_field(info, 'duration', dict, where), 'nanoseconds', int, f'{where}: duration', minimum=0)
    count = _field(info, 'message_count', int, where, minimum=0)
    if count != sum(t.count for t in topics.values()):
        raise BagError(f'{meta}: message_count {count} is not the sum of the topics\' counts '
                       f'({sum(t.count for t in topics.values())})')
    if count and not files:
        raise BagError(f'{meta}: {count} messages but no files')
    custom = info.get('custom_data') or {}
    if not isinstance(custom, dict) or not all(
            isinstance(v, (str, int, float, bool)) and isinstance(k, (str, int)) for k, v in custom.items()):
        raise BagError(f'{meta}: custom_data is not a mapping of names to plain values')
    return topics, [str(f) for f in files], start, duration, count, {str(k): str(v) for k, v in custom.items()}


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Read a bag's ``metadata.yaml``, check every field used and that its files exist.

    The MCAP files themselves are checked by :func:`check_bag`.

    Raises:
        BagError: naming the file and what is wrong.
    """
    path = Path(path)
    meta = path / METADATA
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory')
    if not meta.is_file():
        hint = ' (a recorder killed before it closed the bag? try: ppsr recover)' if any(path.glob('*.mcap')) else ''
        raise BagError(f'{meta}: missing{hint}')
    topics, files, start, duration, count, custom = _parse_metadata(meta, load_yaml(meta))
    for f in files:
        if not (path / f).is_file():
            raise BagError(f'{path / f}: listed in {METADATA} but missing')
    return BagInfo(path, files, topics, start, start + duration, count, custom)


def _check_mcap(file: Path) -> None:
    """Fail with a clear message when an MCAP file is truncated or its summary damaged (cheap: no scan)."""
    try:
        size = file.stat().st_size
        with open(file, 'rb') as f:
            head = f.read(8)
            if head != _MAGIC[:len(head)]:
                raise BagError(f'{file}: not an MCAP file (bad magic at byte 0)')
            if size < 8 + _FOOTER.size + 8:
                raise BagError(f'{file}: truncated MCAP file ({size} bytes); try: ppsr recover')
            f.seek(size - 8)
            if f.read(8) != _MAGIC:
                raise BagError(f'{file}: truncated MCAP file (no footer at byte {size - 8}); try: ppsr recover')
            footer_at = size - 8 - _FOOTER.size
            f.seek(footer_at)
            opcode, length, summary_start, _, crc = _FOOTER.unpack(f.read(_FOOTER.size))
            if opcode != 0x02 or length != 20 or summary_start > footer_at:
                raise BagError(f'{file}: damaged MCAP footer at byte {footer_at}; try: ppsr recover')
            if summary_start == 0:
                raise BagError(f'{file}: MCAP file without a summary section; try: ppsr recover')
            if crc:
                f.seek(summary_start)
                covered = f.read(footer_at + _FOOTER.size - 4 - summary_start)
                if zlib.crc32(covered) != crc:
                    raise BagError(f'{file}: damaged MCAP summary (bytes {summary_start}..{footer_at}: checksum '
                                   'mismatch); try: ppsr recover')
            f.seek(0)
            if make_reader(f).get_summary() is None:
                raise BagError(f'{file}: MCAP file without a summary section; try: ppsr recover')
    except OSError as exc:
        raise BagError(f'{file}: cannot read: {exc.strerror or exc}') from exc
    except (McapError, struct.error, ValueError, zlib.error) as exc:
        raise BagError(f'{file}: corrupt MCAP file ({one_line(exc)})') from exc


def _scan_mcap(file: Path) -> dict[str, tuple[int, str]]:
    """Read every record of an MCAP file, checking the chunk checksums: (messages, type) per topic.

    Raises:
        BagError: naming the file and the byte where reading stopped.
    """
    counts: dict[int, int] = {}
    channels: dict[int, str] = {}
    schemas: dict[int, str] = {}
    types: dict[str, str] = {}
    with open(file, 'rb') as f:
        try:
            reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True,
                                  record_size_limit=max(file.stat().st_size, 1))
            for record in reader.records:
                if isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    types[record.topic] = schemas.get(record.schema_id, '')
                elif isinstance(record, Schema):
                    schemas[record.id] = record.name
        except Exception as exc:  # noqa: BLE001 -- mcap, zstd and lz4 raise assorted types on bad data
            raise BagError(f'{file}: damaged MCAP data near byte {f.tell()} ({type(exc).__name__}: '
                           f'{one_line(exc, 120)}); try: ppsr recover') from exc
    if set(counts) - set(channels):
        raise BagError(f'{file}: messages on channels {sorted(set(counts) - set(channels))} that are not declared')
    topics: dict[str, tuple[int, str]] = {topic: (0, msgtype) for topic, msgtype in types.items()}
    for cid, n in counts.items():
        count, msgtype = topics[channels[cid]]
        topics[channels[cid]] = (count + n, msgtype)
    return topics


def check_bag(path: str | os.PathLike[str]) -> BagInfo:
    """A bag checked through: its metadata, each file's footer and summary, every record and chunk checksum,
    and the messages and type of each topic against ``metadata.yaml``.

    Raises:
        BagError: naming the file and what is wrong (and where, for damaged data).
    """
    info = bag_info(path)
    found: dict[str, int] = {}
    for f in info.files:
        _check_mcap(info.path / f)
        for topic, (n, msgtype) in _scan_mcap(info.path / f).items():
            found[topic] = found.get(topic, 0) + n
            declared = info.topics.get(topic)
            if declared is not None and msgtype and declared.type != msgtype:
                raise BagError(f'{info.path / f}: {topic} is {declared.type} in {METADATA} but {msgtype} in the file')
    for name, t in info.topics.items():
        if found.get(name, 0) != t.count:
            raise BagError(f'{info.path}: {METADATA} says {t.count} messages on {name}, the files hold '
                           f'{found.get(name, 0)} (damaged; try: ppsr recover)')
    extra = sorted(set(found) - set(info.topics))
    if extra:
        raise BagError(f'{info.path}: the files hold topics {", ".join(extra)} that {METADATA} does not list')
    return info


def read_messages(path: str | os.PathLike[str], topics: Sequence[str] | None = None
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """Decode the messages of a bag with rosbags, in log-time order, after :func:`check_bag`.

    Yields:
        ``(topic, msgtype, log_time_ns, message)``; messages are rosbags dataclasses.

    Raises:
        BagError: on an unreadable, truncated or corrupt bag (naming the file), or a message whose type is
        not the one its topic declares.
    """
    from rosbags.highlevel import AnyReader

    info = check_bag(path)
    try:
        with AnyReader([info.path], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn in conns:
                declared = info.topics.get(conn.topic)
                if declared is not None and declared.type != conn.msgtype:
                    raise BagError(f'{info.path}: {conn.topic} is {declared.type} in {METADATA} but '
                                   f'{conn.msgtype} in the MCAP file')
            for conn, timestamp, raw in reader.messages(connections=conns):
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # rosbags raises assorted errors on bad CDR
                    raise BagError(f'{info.path}: undecodable {conn.msgtype} message on {conn.topic} '
                                   f'at {timestamp}: {one_line(exc, 120)}') from exc
                yield conn.topic, conn.msgtype, timestamp, msg
    except BagError:
        raise
    except Exception as exc:  # rosbags, mcap and the decompressors raise assorted types on bad data
        raise BagError(f'{_find_damaged(info)}: corrupt MCAP data ({type(exc).__name__}: {one_line(exc, 120)})'
                       ) from exc


def _find_damaged(info: BagInfo) -> Path:
    """The first file of the bag whose records do not all decode (slow; only after an error)."""
    for name in info.files:
        try:
            with open(info.path / name, 'rb') as f:
                for _ in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                    pass
        except Exception:  # noqa: BLE001 (any failure marks the file)
            return info.path / name
    return info.path


# -- recovery -------------------------------------------------------------------------------------
def recover_bag(path: str | os.PathLike[str]) -> BagInfo:
    """Make a bag whose recorder was killed readable again.

    Every ``.mcap`` file of the directory is read record by record up to the first damaged or missing
    record; a file without a valid summary is rewritten (to a temporary name, then moved over the
    original, which is kept as ``<name>.mcap.orig``). Then ``metadata.yaml`` is rebuilt from what
    the files hold: topics, types, QoS, counts and times from the records, ``custom_data`` (world,
    layout, seed, ... of a ``ppsr record``) from the ``ppsr_ros.custom_data`` metadata record every file
    starts with, and from the old ``metadata.yaml`` where one is still readable. A topic whose schema
    was lost is left out (its messages cannot be decoded).

    Raises:
        BagError: when the directory holds no readable MCAP data.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory')
    files = sorted(path.glob('*.mcap'), key=_file_index)
    if not files:
        raise BagError(f'{path}: no .mcap files to recover')
    topics: dict[str, TopicInfo] = {}
    file_entries: list[dict[str, Any]] = []
    custom = _old_custom_data(path)
    for file in files:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        messages: list[Message] = []
        metadata: list[Metadata] = []
        intact = True
        try:
            _check_mcap(file)
        except BagError:
            intact = False
        try:
            with open(file, 'rb') as f:
                for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        messages.append(record)
                    elif isinstance(record, Metadata):
                        metadata.append(record)
                        if record.name == CUSTOM_RECORD:
                            custom.update(record.metadata)
        except Exception:  # noqa: BLE001 -- any damage (MCAP, zstd/lz4, I/O) ends the readable part
            intact = False  # stop at the first damaged record; what came before is kept
        if not intact:
            _rewrite(file, schemas, channels, messages, metadata)
        entry = {'path': file.name, 'start': 0, 'end': 0, 'message_count': len(messages)}
        if messages:
            entry['start'] = min(m.log_time for m in messages)
            entry['end'] = max(m.log_time for m in messages)
        file_entries.append(entry)
        counts: dict[int, int] = {}
        for m in messages:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        for cid, ch in channels.items():
            schema = schemas.get(ch.schema_id)
            if schema is None or not _TYPE.fullmatch(schema.name) or not _TOPIC.fullmatch(ch.topic):
                continue  # undecodable without its schema
            qos_text = ch.metadata.get('offered_qos_profiles', '')
            try:
                qos = yaml.load(qos_text, Loader=_NoAliasLoader) or []  # noqa: S506 (a safe loader)
            except yaml.YAMLError:
                qos = []
            t = topics.setdefault(ch.topic, TopicInfo(ch.topic, schema.name if schema else '', 0,
                                                      ch.metadata.get('topic_type_hash', ''),
                                                      qos if isinstance(qos, list) else []))
            t.count += counts.get(cid, 0)
    if not any(e['message_count'] for e in file_entries) and not topics:
        raise BagError(f'{path}: no readable MCAP records in {", ".join(f.name for f in files)}')
    write_metadata(path, topics, file_entries, {k: v for k, v in custom.items() if k != 'writer'})
    return bag_info(path)


def _old_custom_data(path: Path) -> dict[str, str]:
    """The ``custom_data`` of a bag's existing ``metadata.yaml``, if it is still readable."""
    try:
        return {k: v for k, v in bag_info(path).custom.items() if k != 'writer'}
    except BagError:
        return {}


def _file_index(file: Path) -> tuple[int, str]:
    stem = file.stem
    tail = stem.rsplit('_', 1)[-1]
    return (int(tail) if tail.isdigit() else 1 << 30, stem)


def _rewrite(file: Path, schemas: dict[int, Schema], channels: dict[int, Channel],
             messages: list[Message], metadata: list[Metadata]) -> None:
    tmp = file.with_suffix('.mcap.tmp')
    with open(tmp, 'wb') as stream:
        writer = LibraryWriter(stream, compression='zstd')  # speed does not matter here: the library's
        writer.start(profile='ros2', library='ppsr_ros recover')
        for record in metadata:
            writer.add_metadata(record.name, record.metadata)
        schema_map = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        channel_map = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_map.get(c.schema_id, 0), c.metadata)
            for cid, c in channels.items()
        }
        for m in messages:
            if m.channel_id in channel_map:
                writer.add_message(channel_map[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        writer.finish()
    backup = file.with_suffix('.mcap.orig')
    shutil.copy2(file, backup)
    tmp.replace(file)

"""rosbag2 bags with MCAP storage: writing, reading, inspecting and recovering (no rclpy).

A bag is a directory with ``metadata.yaml`` (rosbag2 format version 9) and one or more ``.mcap``
files, chunk-compressed with zstd by MCAP itself, each channel carrying its ``ros2msg`` schema (the
full message definition with its dependencies, as rosbag2 writes it), its type hash and offered QoS.
They open in rosbags' ``AnyReader``, in ``mcap`` + ``mcap_ros2``, in ``ros2 bag`` and Foxglove.

Everything that holds a file is a context manager; an existing bag is never overwritten.
"""

from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from ppsr_ros.errors import BagError
from ppsr_ros.interfaces import typestore
from ppsr_ros.mcap_writer import McapWriter

__all__ = [
    'BagInfo',
    'BagWriter',
    'TopicInfo',
    'bag_info',
    'qos_dict',
    'read_messages',
    'recover_bag',
    'set_custom_data',
]

METADATA = 'metadata.yaml'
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

    Raises:
        BagError: when the path exists or cannot be created.
    """

    def __init__(self, path: str | os.PathLike[str], *, max_file_bytes: int = 0,
                 max_file_seconds: float = 0.0, chunk_bytes: int = 1 << 20,
                 compression: str = 'zstd', file_stem: str = '') -> None:
        self.path = Path(path)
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
        self._writer: McapWriter | None = None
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
        write_metadata(self.path, self.topics, self._files)

    # -- internals ------------------------------------------------------------------------------
    def _open_file(self) -> None:
        name = f'{self._stem}_{len(self._files)}.mcap'
        self._stream = open(self.path / name, 'wb')  # noqa: SIM115 (closed in _close_file)
        self._writer = McapWriter(self._stream, chunk_bytes=self._chunk_bytes, compression=self._compression)
        self._writer.start(profile='ros2', library='ppsr_ros')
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


def set_custom_data(path: str | os.PathLike[str], custom: dict[str, str]) -> None:
    """Add entries to a closed bag's ``custom_data`` (rewrites ``metadata.yaml`` atomically)."""
    path = Path(path)
    meta = yaml.safe_load((path / METADATA).read_text())
    info = meta['rosbag2_bagfile_information']
    info['custom_data'] = {**(info.get('custom_data') or {}), **{str(k): str(v) for k, v in custom.items()}}
    tmp = path / (METADATA + '.tmp')
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False))
    tmp.replace(path / METADATA)


# -- reading --------------------------------------------------------------------------------------
def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Read a bag's ``metadata.yaml`` and check that its files exist.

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
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        topics = {}
        for entry in info['topics_with_message_count']:
            md = entry['topic_metadata']
            qos = md.get('offered_qos_profiles') or []
            topics[md['name']] = TopicInfo(md['name'], md['type'], int(entry['message_count']),
                                           md.get('type_description_hash', ''),
                                           qos if isinstance(qos, list) else [])
        files = list(info['relative_file_paths'])
        start = int(info['starting_time']['nanoseconds_since_epoch'])
        duration = int(info['duration']['nanoseconds'])
        count = int(info['message_count'])
        custom = {str(k): str(v) for k, v in (info.get('custom_data') or {}).items()}
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{meta}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})') from exc
    for f in files:
        if not (path / f).is_file():
            raise BagError(f'{path / f}: listed in {METADATA} but missing')
    return BagInfo(path, files, topics, start, start + duration, count, custom)


def _check_mcap(file: Path) -> None:
    """Fail with a clear message when an MCAP file is truncated or corrupt."""
    try:
        with open(file, 'rb') as f:
            head = f.read(8)
            if head != b'\x89MCAP0\r\n':
                raise BagError(f'{file}: not an MCAP file (bad magic)')
            f.seek(-8, os.SEEK_END)
            if f.read(8) != b'\x89MCAP0\r\n':
                raise BagError(f'{file}: truncated MCAP file (no footer); try: ppsr recover')
            f.seek(0)
            summary = make_reader(f).get_summary()
            if summary is None:
                raise BagError(f'{file}: MCAP file without a summary section; try: ppsr recover')
    except OSError as exc:
        raise BagError(f'{file}: cannot read: {exc.strerror or exc}') from exc
    except (McapError, struct.error, ValueError) as exc:
        raise BagError(f'{file}: corrupt MCAP file ({exc})') from exc


def read_messages(path: str | os.PathLike[str], topics: Sequence[str] | None = None
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """Decode the messages of a bag with rosbags, in log-time order.

    Yields:
        ``(topic, msgtype, log_time_ns, message)``; messages are rosbags dataclasses.

    Raises:
        BagError: on an unreadable, truncated or corrupt bag (naming the file).
    """
    from rosbags.highlevel import AnyReader

    info = bag_info(path)
    for f in info.files:
        _check_mcap(info.path / f)
    try:
        with AnyReader([info.path], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, timestamp, raw in reader.messages(connections=conns):
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # rosbags raises assorted errors on bad CDR
                    raise BagError(f'{info.path}: undecodable {conn.msgtype} message on {conn.topic} '
                                   f'at {timestamp}: {exc}') from exc
                yield conn.topic, conn.msgtype, timestamp, msg
    except BagError:
        raise
    except Exception as exc:  # rosbags, mcap and the decompressors raise assorted types on bad data
        raise BagError(f'{_find_damaged(info)}: corrupt MCAP data ({type(exc).__name__}: {exc})') from exc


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
    the files hold.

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
    for file in files:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        messages: list[Message] = []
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
        except Exception:  # noqa: BLE001 -- any damage (MCAP, zstd/lz4, I/O) ends the readable part
            intact = False  # stop at the first damaged record; what came before is kept
        if not intact:
            _rewrite(file, schemas, channels, messages)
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
            qos_text = ch.metadata.get('offered_qos_profiles', '')
            try:
                qos = yaml.safe_load(qos_text) or []
            except yaml.YAMLError:
                qos = []
            t = topics.setdefault(ch.topic, TopicInfo(ch.topic, schema.name if schema else '', 0,
                                                      ch.metadata.get('topic_type_hash', ''),
                                                      qos if isinstance(qos, list) else []))
            t.count += counts.get(cid, 0)
    if not any(e['message_count'] for e in file_entries) and not topics:
        raise BagError(f'{path}: no readable MCAP records in {", ".join(f.name for f in files)}')
    write_metadata(path, topics, file_entries)
    return bag_info(path)


def _file_index(file: Path) -> tuple[int, str]:
    stem = file.stem
    tail = stem.rsplit('_', 1)[-1]
    return (int(tail) if tail.isdigit() else 1 << 30, stem)


def _rewrite(file: Path, schemas: dict[int, Schema], channels: dict[int, Channel],
             messages: list[Message]) -> None:
    tmp = file.with_suffix('.mcap.tmp')
    with open(tmp, 'wb') as stream:
        writer = McapWriter(stream, compression='zstd')
        writer.start(profile='ros2', library='ppsr_ros recover')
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

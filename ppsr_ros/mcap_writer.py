"""A chunked MCAP writer whose per-message path is a few byte appends (no rclpy).

``mcap.writer.Writer`` builds a record object and several small writes for every message, about
3.5 us each; in a Python recorder that is as much as taking the message from DDS. This writer packs
a message record into the open chunk with one ``struct`` call and records its index entry in an
``array``; everything that happens once per chunk or per file (chunk, message-index, chunk-index,
statistics and summary records) is written with ``mcap.records``, so the file layout is the one the
``mcap`` library writes: schemas and channels inside the chunks and repeated in the summary,
per-chunk message indexes, chunk indexes, statistics, summary offsets and CRCs of the chunks and
the summary. ``tests/test_bags.py`` checks that both writers' files read back the same.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

__all__ = ['COMPRESSIONS', 'WRITERS', 'LibraryWriter', 'McapWriter', 'make_writer']

MAGIC = b'\x89MCAP0\r\n'

#: opcode, record length, channel id, sequence, log time, publish time; then the data
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIXED = _MESSAGE.size - 9
#: opcode, record length, channel id, length of the (timestamp, offset) pairs in bytes
_MESSAGE_INDEX = struct.Struct('<BQHI')


def _compressor(name: str):  # noqa: ANN202 -- bytes -> bytes
    if name == 'zstd':
        import zstandard

        return zstandard.ZstdCompressor().compress
    if name == 'lz4':
        import lz4.frame

        return lz4.frame.compress
    return None


#: the chunk compressions this writer knows, by their MCAP names ('' = none)
COMPRESSIONS = ('zstd', 'lz4', '')


class McapWriter:
    """Write one MCAP file to ``stream``, chunked and indexed.

    Args:
        stream: a binary stream opened for writing; not closed here.
        chunk_bytes: a chunk is compressed and written once its records pass this size.
        compression: ``'zstd'``, ``'lz4'`` or ``''``.

    ``add_message`` takes the channel id returned by ``register_channel``; ``flush`` ends the chunk
    in progress and flushes the stream; ``finish`` writes the summary and the closing magic.
    """

    def __init__(self, stream: IO[bytes], *, chunk_bytes: int = 1 << 20, compression: str = 'zstd') -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'unknown MCAP compression {compression!r}; expected one of {COMPRESSIONS}')
        self._stream = stream
        self._chunk_bytes = chunk_bytes
        self._compression = compression
        self._compress = _compressor(compression)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_ns = 0
        self._end_ns = 0
        self._chunk = bytearray()
        # per channel id: log time and chunk offset of each message, interleaved
        self._index: dict[int, array] = {}
        self._metadata_indexes: list[MetadataIndex] = []

    @property
    def message_count(self) -> int:
        """Messages in the finished chunks (all of them once ``flush`` or ``finish`` ran)."""
        return self._message_count

    @property
    def message_times(self) -> tuple[int, int]:
        """The least and greatest log time in the finished chunks; (0, 0) before the first."""
        return self._start_ns, self._end_ns

    def start(self, profile: str = '', library: str = 'ppsr_ros') -> None:
        self._stream.write(MAGIC)
        self._write_records([Header(profile=profile, library=library)])

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """Write a metadata record (name and string pairs) into the data section, indexed in the summary."""
        self._finish_chunk()
        offset = self._stream.tell()
        record = _records([Metadata(name=name, metadata={str(k): str(v) for k, v in metadata.items()})])
        self._stream.write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._append(_records([schema]))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._index[channel.id] = array('Q')
        self._append(_records([channel]))
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Append one message record to the chunk in progress (the hot path)."""
        chunk = self._chunk
        entries = self._index[channel_id]
        entries.append(log_time)
        entries.append(len(chunk))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                               sequence & 0xFFFFFFFF, log_time, publish_time)
        chunk += data
        if len(chunk) > self._chunk_bytes:
            self._finish_chunk()

    def flush(self) -> None:
        """End the chunk in progress (if it holds a message) and flush the stream."""
        self._finish_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """End the last chunk and write the data end, the summary, the footer and the magic."""
        self._finish_chunk()
        self._write_records([DataEnd(data_section_crc=0)])
        summary_start = self._stream.tell()
        groups = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [Statistics(
                message_count=self._message_count, schema_count=len(self._schemas),
                channel_count=len(self._channels), attachment_count=0,
                metadata_count=len(self._metadata_indexes),
                chunk_count=len(self._chunk_indexes), message_start_time=self._start_ns,
                message_end_time=self._end_ns, channel_message_counts=dict(self._channel_counts))]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            data = _records(records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary),
                                         group_length=len(data)))
            summary += data
        summary_offset_start = summary_start + len(summary)
        summary += _records(offsets)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(summary))
        self._stream.write(summary)
        self._write_records([Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                    summary_crc=crc)])
        self._stream.write(MAGIC)

    # -- internals ------------------------------------------------------------------------------
    def _append(self, record: bytes) -> None:
        self._chunk += record
        if len(self._chunk) > self._chunk_bytes:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        # channels in the order of their first message in the chunk, as the mcap library writes them
        indexed = dict(sorted(((cid, entries) for cid, entries in self._index.items() if entries),
                              key=lambda item: item[1][1]))
        if not indexed:
            return  # schemas and channels alone wait for the first message's chunk
        data = bytes(self._chunk)
        times = [entries[0::2] for entries in indexed.values()]
        start, end = min(min(t) for t in times), max(max(t) for t in times)
        stored = self._compress(data) if self._compress else data
        chunk_start = self._stream.tell()
        chunk_record = _records([Chunk(compression=self._compression, data=stored, message_start_time=start,
                                       message_end_time=end, uncompressed_crc=zlib.crc32(data),
                                       uncompressed_size=len(data))])
        self._stream.write(chunk_record)
        index_start = chunk_start + len(chunk_record)
        offsets: dict[int, int] = {}
        indexes = bytearray()
        for cid, entries in indexed.items():
            offsets[cid] = index_start + len(indexes)
            if sys.byteorder != 'little':
                entries = array('Q', entries)
                entries.byteswap()
            pairs = entries.tobytes()
            indexes += _MESSAGE_INDEX.pack(Opcode.MESSAGE_INDEX, 6 + len(pairs), cid, len(pairs))
            indexes += pairs
            count = len(entries) // 2
            self._channel_counts[cid] = self._channel_counts.get(cid, 0) + count
            self._message_count += count
        self._stream.write(indexes)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=len(chunk_record), message_index_offsets=offsets,
            message_index_length=len(indexes), compression=self._compression,
            compressed_size=len(stored), uncompressed_size=len(data)))
        self._start_ns = start if len(self._chunk_indexes) == 1 else min(self._start_ns, start)
        self._end_ns = max(self._end_ns, end)
        self._chunk = bytearray()
        for cid in indexed:
            self._index[cid] = array('Q')

    def _write_records(self, records: list) -> None:
        self._stream.write(_records(records))


def _records(records: list) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class LibraryWriter:
    """``mcap.writer.Writer`` behind :class:`McapWriter`'s interface (the count and times it keeps itself).

    What ``ppsr recover`` rewrites files with, and the bags when ``PPSR_MCAP_WRITER=library``
    (``ppsr_ros.bagio.BagWriter``). ``benchmarks/recorder_throughput.py --writers fast library`` measures
    the recorder with each against the bare writer over DDS; the library's lossless rate was 0.75-1.00 x
    that floor in four runs (mean 0.87), the fast writer's 0.75-2.00 x (mean 1.27), so the fast writer
    stays the default (README: Bags).
    """

    def __init__(self, stream: IO[bytes], *, chunk_bytes: int = 1 << 20, compression: str = 'zstd') -> None:
        from mcap.writer import CompressionType, Writer

        kinds = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, '': CompressionType.NONE}
        self._writer = Writer(stream, chunk_size=chunk_bytes, compression=kinds[compression])
        self._count = 0
        self._start_ns = self._end_ns = 0
        self.start = self._writer.start
        self.add_metadata = self._writer.add_metadata
        self.register_schema = self._writer.register_schema
        self.register_channel = self._writer.register_channel
        self.flush = self._writer.flush
        self.finish = self._writer.finish

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def message_times(self) -> tuple[int, int]:
        return self._start_ns, self._end_ns

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if not self._count or log_time < self._start_ns:
            self._start_ns = log_time
        self._end_ns = max(self._end_ns, log_time)
        self._count += 1
        self._writer.add_message(channel_id, log_time, data, publish_time, sequence)


#: the writers a bag can be written with: this module's (the default) or the mcap library's
WRITERS = {'fast': McapWriter, 'library': LibraryWriter}


def make_writer(stream: IO[bytes], *, chunk_bytes: int, compression: str, kind: str = 'fast'
                ) -> McapWriter | LibraryWriter:
    """The writer ``kind`` names (:data:`WRITERS`).

    Raises:
        ValueError: on an unknown kind.
    """
    if kind not in WRITERS:
        raise ValueError(f'unknown MCAP writer {kind!r}; expected one of {", ".join(WRITERS)}')
    return WRITERS[kind](stream, chunk_bytes=chunk_bytes, compression=compression)

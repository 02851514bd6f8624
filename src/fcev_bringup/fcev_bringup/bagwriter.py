# SPDX-License-Identifier: Apache-2.0
"""Bulk writer of rosbag2 bags with MCAP storage.

The offline engine produces every message of a run at once, as numpy columns. Writing them
one by one through a generic serializer and bag writer costs a few microseconds per message,
which dominates a sweep (16 runs x 13 topics x 18,000 messages). This module therefore

* serializes fixed-layout messages (all varying fields primitive, strings and sequences
  constant per topic) in bulk with the codec the analysis reader shares
  (:class:`fcev_common.codec.FixedLayout`; :class:`FixedLayout` here raises this
  package's :class:`~fcev_bringup.errors.BagWriterError`);
* writes MCAP files chunk by chunk from numpy record arrays (:class:`BagWriter`): one
  topic per chunk, chunks of about ``chunk_bytes``, with message indexes, chunk indexes,
  statistics and summary offsets, plus the rosbag2 ``metadata.yaml``.

The file layout follows the MCAP specification (https://mcap.dev/spec) and the records
that the rosbag2 MCAP storage plugin writes (profile ``ros2``, schema encoding
``ros2msg``, message encoding ``cdr``, a ``rosbag2`` metadata record). Chunks of different
topics overlap in time, which the specification allows; indexed readers (rosbag2,
``rosbags``) merge them in log-time order, and a reader that asks for one topic only reads
that topic's chunks.

A live recorder keeps one writer open for the whole run and calls :meth:`BagWriter.flush`
periodically: each flush appends the pending chunks and rewrites the open file's summary
and footer behind them, so the file is a complete MCAP file after every flush (and after
the process is killed). The bag is split into a new MCAP file once the open one exceeds
``split_bytes`` or ``split_duration_ns``, as rosbag2 splits; ``metadata.yaml``, which
lists every file, is rewritten at splits, when topics were added, and on close only, so
the cost of a flush depends on the size of the open file, never on the length of the
run. After a crash, and for how metadata is made durable, see
:mod:`fcev_bringup.bag_index`.
"""

from __future__ import annotations

import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fcev_common import codec
from fcev_common.typestore import fcev_msg_dir, fcev_typestore

from .bag_index import DEFAULT_QOS, dump_yaml, file_entry, reindex, topic_entry, write_atomic
from .errors import BagWriterError

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from numpy.typing import ArrayLike, NDArray
    from rosbags.typesys.store import Typestore

__all__ = ['BagWriter', 'FixedLayout', 'fcev_msg_dir', 'fcev_typestore', 'reindex', 'write_atomic']

#: Bytes of a message record before its payload: opcode, length, channel id, sequence,
#: log time, publish time.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8


class FixedLayout(codec.FixedLayout):
    """:class:`fcev_common.codec.FixedLayout` whose refusals are :class:`BagWriterError`.

    A bag that cannot be written is an error of this package (:mod:`fcev_bringup.errors`),
    which the command line reports on one line.
    """

    error = BagWriterError


_u16 = struct.Struct('<H').pack
_u32 = struct.Struct('<I').pack
_u64 = struct.Struct('<Q').pack


def _string(text: str) -> bytes:
    data = text.encode()
    return _u32(len(data)) + data


def _record(opcode: int, body: bytes) -> bytes:
    return bytes((opcode,)) + _u64(len(body)) + body


@dataclass
class _Topic:
    channel_id: int
    name: str
    msgtype: str
    schema_id: int
    type_hash: str
    count: int = 0
    last_time_ns: int = -1
    file_count: int = 0


@dataclass
class _File:
    """What ``metadata.yaml`` says about one MCAP file of the bag."""

    name: str
    start_ns: int = -1
    end_ns: int = -1
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


@dataclass
class _ChunkIndex:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    index_offsets: list[tuple[int, int]]
    index_length: int
    compressed_size: int
    uncompressed_size: int


@dataclass
class BagWriter:
    """Writer of one rosbag2 bag (directory with ``metadata.yaml`` and its MCAP files).

    Parameters
    ----------
    path : pathlib.Path
        Bag directory; must not exist.
    typestore : rosbags.typesys.store.Typestore
        Type store with every message type that will be written (:func:`fcev_typestore`).
    chunk_bytes : int
        Target uncompressed size of a chunk [bytes].
    compression : str
        Chunk compression: ``""`` (none, the fastest) or ``"zstd"``.
    custom_data : mapping of str to str
        Key/value pairs stored in ``metadata.yaml``'s ``custom_data``.
    split_bytes : int
        Start a new MCAP file at the first write after a flush once the open file is
        larger than this [bytes]; 0 never splits by size.
    split_duration_ns : int
        Likewise for a write whose first log time is this much or more after the open
        file's first message [ns], as rosbag2's ``max_bag_duration``; 0 never splits by
        duration.

    Notes
    -----
    Register every topic with :meth:`add_topic`, then write each topic's messages with
    :meth:`write_fixed` or :meth:`write_serialized` in non-decreasing log time (several
    calls per topic are fine). :meth:`close` writes the summary section, the footer and
    ``metadata.yaml``; use the writer as a context manager so that a failed run leaves
    no partial bag directory. A writer that stays open calls :meth:`flush` to make what
    it wrote durable and readable (see the module documentation); topics may then be
    added between writes too.
    """

    path: Path
    typestore: Typestore
    chunk_bytes: int = 1 << 20
    compression: str = ''
    custom_data: Mapping[str, str] = field(default_factory=dict)
    split_bytes: int = 0
    split_duration_ns: int = 0
    _topics: dict[str, _Topic] = field(default_factory=dict, init=False)
    _schemas: dict[str, tuple[int, str]] = field(default_factory=dict, init=False)
    _chunks: list[_ChunkIndex] = field(default_factory=list, init=False)
    _file: Any = field(default=None, init=False)
    _position: int = field(default=0, init=False)
    _started: bool = field(default=False, init=False)
    #: closed files, then the open one (last)
    _files: list[_File] = field(default_factory=list, init=False)
    #: end of the data section while a flush's summary and footer follow it [bytes]
    _data_end: int | None = field(default=None, init=False)
    _listed_topics: int = field(default=-1, init=False)
    _channel_records: dict[int, bytes] = field(default_factory=dict, init=False)
    #: bytes written to the bag directory by the last :meth:`flush` (MCAP and metadata)
    flushed_bytes: int = field(default=0, init=False)
    #: times metadata.yaml was written
    metadata_writes: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.compression not in ('', 'zstd'):
            msg = f"compression = {self.compression!r}: must be '' or 'zstd'"
            raise BagWriterError(msg)
        for name in ('split_bytes', 'split_duration_ns'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                msg = f'{name} = {value!r}: must be an integer >= 0 (0: no split)'
                raise BagWriterError(msg)
        if self.path.exists():
            msg = f'{self.path} exists already; a bag is never overwritten'
            raise BagWriterError(msg)
        self.path.mkdir(parents=True)
        self._open_file()

    @property
    def mcap_path(self) -> Path:
        """The open (last) MCAP file."""
        return self.path / self._files[-1].name

    def _open_file(self) -> None:
        self._files.append(_File(f'{self.path.name}_{len(self._files)}.mcap'))
        self._chunks = []
        self._position = 0
        self._data_end = None
        for topic in self._topics.values():
            topic.file_count = 0
        self._file = self.mcap_path.open('xb')
        self._emit(codec.MCAP_MAGIC)
        self._emit(_record(codec.OP_HEADER, _string('ros2') + _string('fcev_bringup')))

    # -- low level -----------------------------------------------------------------------
    def _emit(self, data: bytes | memoryview) -> None:
        self._file.write(data)
        self._position += len(data)

    def _reopen(self) -> None:
        """Drop the summary and footer of the last flush: the data section goes on."""
        if self._data_end is not None:
            self._file.seek(self._data_end)
            self._file.truncate()
            self._position = self._data_end
            self._data_end = None

    def _schema_record(self, schema_id: int, msgtype: str, definition: str) -> bytes:
        return _record(
            codec.OP_SCHEMA,
            _u16(schema_id) + _string(msgtype) + _string('ros2msg') + _string(definition),
        )

    def _channel_record(self, topic: _Topic) -> bytes:
        record = self._channel_records.get(topic.channel_id)
        if record is None:
            record = self._channel_records[topic.channel_id] = self._new_channel_record(topic)
        return record

    def _new_channel_record(self, topic: _Topic) -> bytes:
        qos = dump_yaml(DEFAULT_QOS, sort_keys=True).strip()
        metadata = _string('offered_qos_profiles') + _string(qos)
        return _record(
            codec.OP_CHANNEL,
            _u16(topic.channel_id)
            + _u16(topic.schema_id)
            + _string(topic.name)
            + _string('cdr')
            + _u32(len(metadata))
            + metadata,
        )

    # -- public --------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, type_hash: str | None = None) -> None:
        """Register a topic.

        Parameters
        ----------
        topic : str
            Absolute topic name, e.g. ``/site1/coupling/out``.
        msgtype : str
            Message type, e.g. ``fcev_msgs/msg/Site1Coupling``.
        type_hash : str, optional
            RIHS01 hash of the type for ``metadata.yaml`` (default: the type store's).

        Raises
        ------
        BagWriterError
            If the topic exists already or the type is unknown.

        Notes
        -----
        A topic added after the first write gets its schema and channel records in the
        data section, before its first message; a flushed file stays complete.
        """
        if topic in self._topics:
            msg = f'{topic}: topic added twice'
            raise BagWriterError(msg)
        if msgtype not in self.typestore.fielddefs:
            msg = f'{topic}: unknown message type {msgtype!r}'
            raise BagWriterError(msg)
        new_schema = msgtype not in self._schemas
        if new_schema:
            definition, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = (len(self._schemas) + 1, definition)
        schema_id, definition = self._schemas[msgtype]
        entry = _Topic(
            len(self._topics) + 1,
            topic,
            msgtype,
            schema_id,
            type_hash or self.typestore.hash_rihs01(msgtype),
        )
        self._topics[topic] = entry
        if self._started:  # the data section goes on with the new schema and channel
            flushed = self._data_end is not None
            self._reopen()
            if new_schema:
                self._emit(self._schema_record(schema_id, msgtype, definition))
            self._emit(self._channel_record(entry))
            if flushed:
                self._write_summary(final=False)

    def last_time_ns(self, topic: str) -> int:
        """Log time of the newest message written on ``topic`` (-1 before the first) [ns]."""
        return self._topics[topic].last_time_ns

    def _split_due(self, first_ns: int) -> bool:
        """Whether a write starting at ``first_ns`` goes to a new file: only right after a
        flush (the open file is complete), when it is too large or too long."""
        current = self._files[-1]
        return self._data_end is not None and bool(
            (self.split_bytes and self._data_end >= self.split_bytes)
            or (
                self.split_duration_ns
                and current.start_ns >= 0
                and first_ns - current.start_ns >= self.split_duration_ns
            )
        )

    def _start(self, first_ns: int = -1) -> None:
        if self._started:
            if first_ns >= 0 and self._split_due(first_ns):
                self._split()
            self._reopen()
            return
        self._started = True
        for msgtype, (schema_id, definition) in self._schemas.items():
            self._emit(self._schema_record(schema_id, msgtype, definition))
        for topic in self._topics.values():
            self._emit(self._channel_record(topic))

    def _topic(self, topic: str, log_time_ns: NDArray[np.int64]) -> _Topic:
        try:
            entry = self._topics[topic]
        except KeyError:
            msg = f'{topic}: topic was not added; topics: {sorted(self._topics)}'
            raise BagWriterError(msg) from None
        if log_time_ns.ndim != 1:
            msg = f'{topic}: log times must be a 1-D array [ns]'
            raise BagWriterError(msg)
        if log_time_ns.size and (
            np.any(np.diff(log_time_ns) < 0)
            or log_time_ns[0] < entry.last_time_ns
            or log_time_ns[0] < 0
        ):
            msg = f'{topic}: log times must be non-negative and non-decreasing [ns]'
            raise BagWriterError(msg)
        return entry

    def write_fixed(self, topic: str, log_time_ns: ArrayLike, payloads: NDArray[np.uint8]) -> None:
        """Write messages of equal size.

        Parameters
        ----------
        topic : str
            A registered topic.
        log_time_ns : array_like of int
            Log (= publish) time of each message [ns], non-decreasing.
        payloads : numpy.ndarray
            ``uint8`` array ``(n_messages, size)`` of CDR messages, e.g. from
            :meth:`FixedLayout.serialize`.
        """
        times = np.asarray(log_time_ns, dtype=np.int64)
        entry = self._topic(topic, times)
        if payloads.ndim != 2 or payloads.shape[0] != times.size or payloads.dtype != np.uint8:
            msg = f'{topic}: payloads must be uint8 of shape ({times.size}, size)'
            raise BagWriterError(msg)
        self._start(int(times[0]) if times.size else -1)
        n, size = payloads.shape
        if n == 0:
            return
        dtype = np.dtype(
            [
                ('op', 'u1'),
                ('length', '<u8'),
                ('channel', '<u2'),
                ('sequence', '<u4'),
                ('log_time', '<u8'),
                ('publish_time', '<u8'),
                ('data', 'u1', (size,)),
            ],
        )
        records = np.empty(n, dtype=dtype)
        records['op'] = codec.OP_MESSAGE
        records['length'] = _MESSAGE_OVERHEAD - 9 + size
        records['channel'] = entry.channel_id
        sequence = np.arange(entry.count, entry.count + n, dtype=np.uint64)
        records['sequence'] = sequence.astype(np.uint32)
        records['log_time'] = times
        records['publish_time'] = times
        records['data'] = payloads
        per_chunk = max(1, self.chunk_bytes // dtype.itemsize)
        for start in range(0, n, per_chunk):
            stop = min(n, start + per_chunk)
            offsets = np.arange(stop - start, dtype=np.uint64) * np.uint64(dtype.itemsize)
            self._write_chunk(entry, times[start:stop], offsets, records[start:stop].tobytes())
        self._count(entry, n, times)

    def write_serialized(
        self, topic: str, log_time_ns: ArrayLike, payloads: Sequence[bytes]
    ) -> None:
        """Write messages of any size (e.g. ``diagnostic_msgs/msg/DiagnosticArray``).

        Parameters
        ----------
        topic, log_time_ns
            As for :meth:`write_fixed`.
        payloads : sequence of bytes
            CDR messages, e.g. from ``typestore.serialize_cdr``.
        """
        times = np.asarray(log_time_ns, dtype=np.int64)
        entry = self._topic(topic, times)
        if len(payloads) != times.size:
            msg = f'{topic}: {len(payloads)} payloads for {times.size} log times'
            raise BagWriterError(msg)
        self._start(int(times[0]) if times.size else -1)
        head = struct.Struct('<BQHIQQ')
        start = 0
        while start < times.size:
            parts: list[bytes] = []
            offsets: list[int] = []
            size = 0
            index = start
            while index < times.size and (size < self.chunk_bytes or index == start):
                data = payloads[index]
                offsets.append(size)
                stamp = int(times[index])
                parts.append(
                    head.pack(
                        codec.OP_MESSAGE,
                        _MESSAGE_OVERHEAD - 9 + len(data),
                        entry.channel_id,
                        (entry.count + index) & 0xFFFFFFFF,
                        stamp,
                        stamp,
                    ),
                )
                parts.append(bytes(data))
                size += _MESSAGE_OVERHEAD + len(data)
                index += 1
            offsets_array = np.asarray(offsets, dtype=np.uint64)
            self._write_chunk(entry, times[start:index], offsets_array, b''.join(parts))
            start = index
        if times.size:
            self._count(entry, times.size, times)

    def _count(self, entry: _Topic, n: int, times: NDArray[np.int64]) -> None:
        entry.count += n
        entry.file_count += n
        entry.last_time_ns = int(times[-1])
        current = self._files[-1]
        current.counts[entry.name] = entry.file_count
        first, last = int(times[0]), int(times[-1])
        current.start_ns = first if current.start_ns < 0 else min(current.start_ns, first)
        current.end_ns = max(current.end_ns, last)

    def _write_chunk(
        self,
        entry: _Topic,
        times: NDArray[np.int64],
        offsets: NDArray[np.uint64],
        records: bytes,
    ) -> None:
        if self.compression == 'zstd':
            # optional dependency, only for compressed bags: Python 3.14's module or the backport
            try:
                from compression import zstd  # type: ignore[import-not-found]  # noqa: PLC0415 -- optional dependency: zstd
            except ImportError:
                from backports import zstd  # type: ignore[no-redef]  # noqa: PLC0415 -- optional dependency: zstd
            data = zstd.compress(records)
        else:
            data = records
        start_ns, end_ns = int(times[0]), int(times[-1])
        body_head = (
            _u64(start_ns)
            + _u64(end_ns)
            + _u64(len(records))
            + _u32(0)
            + _string(self.compression)
            + _u64(len(data))
        )
        chunk_offset = self._position
        self._emit(bytes((codec.OP_CHUNK,)) + _u64(len(body_head) + len(data)) + body_head)
        self._emit(data)
        chunk_length = self._position - chunk_offset
        pairs = np.empty((times.size, 2), dtype='<u8')
        pairs[:, 0] = times
        pairs[:, 1] = offsets
        index_offset = self._position
        index_body = _u16(entry.channel_id) + _u32(pairs.nbytes) + pairs.tobytes()
        self._emit(_record(codec.OP_MESSAGE_INDEX, index_body))
        self._chunks.append(
            _ChunkIndex(
                start_ns,
                end_ns,
                chunk_offset,
                chunk_length,
                [(entry.channel_id, index_offset)],
                self._position - index_offset,
                len(data),
                len(records),
            ),
        )

    def _metadata(self, files: Sequence[_File]) -> dict[str, Any]:
        """rosbag2 bag information of ``files`` (all of the bag, or one file's)."""
        used = [f for f in files if f.start_ns >= 0]
        start = min((f.start_ns for f in used), default=0)
        duration = (max(f.end_ns for f in used) - start) if used else 0
        counts = {name: sum(f.counts.get(name, 0) for f in files) for name in self._topics}
        topics = [
            topic_entry(t.name, t.msgtype, t.type_hash, counts[t.name])
            for t in self._topics.values()
        ]
        return {
            'version': 9,
            'storage_identifier': 'mcap',
            'relative_file_paths': [f.name for f in files],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(counts.values()),
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'files': [
                file_entry(
                    f.name, max(f.start_ns, 0), max(f.end_ns - f.start_ns, 0), f.message_count
                )
                for f in files
            ],
            'custom_data': dict(self.custom_data),
            'ros_distro': 'jazzy',
        }

    def _write_summary(self, *, final: bool = True) -> None:
        """Metadata record (``final`` only), data end, summary section, footer and magic of
        the open file.

        A flush writes no metadata record: its YAML would cost the flush more than the
        data (the summary's statistics hold the counts that :func:`reindex` needs).
        """
        metadata_offset = self._position
        if final:
            serialized = dump_yaml(self._metadata(self._files[-1:])).strip()
            entries = _string('serialized_metadata') + _string(serialized)
            record = _string('rosbag2') + _u32(len(entries)) + entries
            self._emit(_record(codec.OP_METADATA, record))
        metadata_length = self._position - metadata_offset
        self._emit(_record(codec.OP_DATA_END, _u32(0)))

        summary_start = self._position
        schema_start = self._position
        for msgtype, (schema_id, definition) in self._schemas.items():
            self._emit(self._schema_record(schema_id, msgtype, definition))
        channel_start = self._position
        for topic in self._topics.values():
            self._emit(self._channel_record(topic))
        chunk_index_start = self._position
        for chunk in self._chunks:
            pairs = b''.join(_u16(cid) + _u64(offset) for cid, offset in chunk.index_offsets)
            self._emit(
                _record(
                    codec.OP_CHUNK_INDEX,
                    _u64(chunk.start_ns)
                    + _u64(chunk.end_ns)
                    + _u64(chunk.offset)
                    + _u64(chunk.length)
                    + _u32(len(pairs))
                    + pairs
                    + _u64(chunk.index_length)
                    + _string(self.compression)
                    + _u64(chunk.compressed_size)
                    + _u64(chunk.uncompressed_size),
                ),
            )
        metadata_index_start = self._position
        if final:
            self._emit(
                _record(
                    codec.OP_METADATA_INDEX,
                    _u64(metadata_offset) + _u64(metadata_length) + _string('rosbag2'),
                ),
            )
        statistics_start = self._position
        channel_counts = b''.join(
            _u16(t.channel_id) + _u64(t.file_count) for t in self._topics.values()
        )
        start_ns = min((c.start_ns for c in self._chunks), default=0)
        end_ns = max((c.end_ns for c in self._chunks), default=0)
        self._emit(
            _record(
                codec.OP_STATISTICS,
                _u64(sum(t.file_count for t in self._topics.values()))
                + _u16(len(self._schemas))
                + _u32(len(self._topics))
                + _u32(0)
                + _u32(int(final))
                + _u32(len(self._chunks))
                + _u64(start_ns)
                + _u64(end_ns)
                + _u32(len(channel_counts))
                + channel_counts,
            ),
        )
        offsets_start = self._position
        groups = (
            (codec.OP_SCHEMA, schema_start, channel_start),
            (codec.OP_CHANNEL, channel_start, chunk_index_start),
            (codec.OP_CHUNK_INDEX, chunk_index_start, metadata_index_start),
            (codec.OP_METADATA_INDEX, metadata_index_start, statistics_start),
            (codec.OP_STATISTICS, statistics_start, offsets_start),
        )
        for opcode, begin, end in groups:
            if end > begin:
                body = bytes((opcode,)) + _u64(begin) + _u64(end - begin)
                self._emit(_record(codec.OP_SUMMARY_OFFSET, body))
        self._emit(_record(codec.OP_FOOTER, _u64(summary_start) + _u64(offsets_start) + _u32(0)))
        self._emit(codec.MCAP_MAGIC)
        self._data_end = metadata_offset

    def _sync_file(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def _write_bag_metadata(self) -> int:
        """Rewrite ``metadata.yaml`` (every file); return its size [bytes]."""
        info = self._metadata(self._files)
        text = dump_yaml({'rosbag2_bagfile_information': info})
        write_atomic(self.path / 'metadata.yaml', text)
        self._listed_topics = len(self._topics)
        self.metadata_writes += 1
        return len(text.encode())

    def _split(self) -> None:
        """Close the open file with its final summary and continue in the next one, which
        is a complete (empty) MCAP file before ``metadata.yaml`` lists it."""
        self._reopen()
        self._write_summary()
        self._sync_file()
        self._file.close()
        self._open_file()
        for msgtype, (schema_id, definition) in self._schemas.items():
            self._emit(self._schema_record(schema_id, msgtype, definition))
        for topic in self._topics.values():
            self._emit(self._channel_record(topic))
        self._write_summary(final=False)
        self._sync_file()
        self._write_bag_metadata()

    def flush(self) -> int:
        """Make everything written so far durable and readable; return the bytes written.

        Rewrites the open file's summary and footer behind its data (the file is then a
        complete MCAP file) and hands it to the operating system, so it survives the
        process (SIGKILL); files are fsync'd before ``metadata.yaml`` lists them (first
        flush, splits, close), and that is fsync'd too. ``metadata.yaml`` is rewritten on the first
        flush and when topics were added since it was last written. After a flush, a
        write beyond ``split_bytes`` or ``split_duration_ns`` starts a new file.
        """
        self._start()
        begin = self._position
        self._write_summary(final=False)
        self._file.flush()
        written = self._position - begin
        if self._listed_topics != len(self._topics):
            self._sync_file()  # on disk before metadata.yaml lists it
            written += self._write_bag_metadata()
        self.flushed_bytes = written
        return written

    def close(self) -> None:
        """Write the summary section, the footer and ``metadata.yaml``; close the file."""
        self._start()
        self._write_summary()
        self._sync_file()
        self._file.close()
        self._file = None
        self._write_bag_metadata()

    def abort(self) -> None:
        """Close the file and remove the bag directory."""
        if self._file is not None:
            self._file.close()
            self._file = None
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

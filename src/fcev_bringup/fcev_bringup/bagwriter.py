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
"""

from __future__ import annotations

import copy
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from fcev_common import codec
from fcev_common.typestore import fcev_msg_dir, fcev_typestore

from .errors import BagWriterError

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from numpy.typing import ArrayLike, NDArray
    from rosbags.typesys.store import Typestore

__all__ = [
    'BagWriter',
    'FixedLayout',
    'fcev_msg_dir',
    'fcev_typestore',
]

#: Bytes of a message record before its payload: opcode, length, channel id, sequence,
#: log time, publish time.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8

# Default QoS offered by the engine's publishers (rosbag2 v9 notation, rclpy defaults:
# keep last 10, reliable, volatile, infinite durations).
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_DEFAULT_QOS: list[dict[str, Any]] = [
    {
        'history': 'keep_last',
        'depth': 10,
        'reliability': 'reliable',
        'durability': 'volatile',
        'deadline': dict(_INFINITE),
        'lifespan': dict(_INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(_INFINITE),
        'avoid_ros_namespace_conventions': False,
    },
]


class FixedLayout(codec.FixedLayout):
    """:class:`fcev_common.codec.FixedLayout` whose refusals are :class:`BagWriterError`.

    A bag that cannot be written is an error of this package (:mod:`fcev_bringup.errors`),
    which the command line reports on one line.
    """

    error = BagWriterError


def _u16(value: int) -> bytes:
    return struct.pack('<H', value)


def _u32(value: int) -> bytes:
    return struct.pack('<I', value)


def _u64(value: int) -> bytes:
    return struct.pack('<Q', value)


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
    count: int = 0
    last_time_ns: int = -1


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
    """Writer of one rosbag2 bag (directory with ``metadata.yaml`` and one MCAP file).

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

    Notes
    -----
    Register every topic with :meth:`add_topic`, then write each topic's messages with
    :meth:`write_fixed` or :meth:`write_serialized` in non-decreasing log time (several
    calls per topic are fine). :meth:`close` writes the summary section, the footer and
    ``metadata.yaml``; use the writer as a context manager so that a failed run leaves
    no partial bag directory.
    """

    path: Path
    typestore: Typestore
    chunk_bytes: int = 1 << 20
    compression: str = ''
    custom_data: Mapping[str, str] = field(default_factory=dict)
    _topics: dict[str, _Topic] = field(default_factory=dict, init=False)
    _schemas: dict[str, tuple[int, str]] = field(default_factory=dict, init=False)
    _chunks: list[_ChunkIndex] = field(default_factory=list, init=False)
    _file: Any = field(default=None, init=False)
    _position: int = field(default=0, init=False)
    _started: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.compression not in ('', 'zstd'):
            msg = f"compression = {self.compression!r}: must be '' or 'zstd'"
            raise BagWriterError(msg)
        if self.path.exists():
            msg = f'{self.path} exists already; a bag is never overwritten'
            raise BagWriterError(msg)
        self.path.mkdir(parents=True)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self._file = self.mcap_path.open('xb')
        self._emit(codec.MCAP_MAGIC)
        self._emit(_record(codec.OP_HEADER, _string('ros2') + _string('fcev_bringup')))

    # -- low level -----------------------------------------------------------------------
    def _emit(self, data: bytes | memoryview) -> None:
        self._file.write(data)
        self._position += len(data)

    def _schema_record(self, schema_id: int, msgtype: str, definition: str) -> bytes:
        return _record(
            codec.OP_SCHEMA,
            _u16(schema_id) + _string(msgtype) + _string('ros2msg') + _string(definition),
        )

    def _channel_record(self, topic: _Topic) -> bytes:
        qos = yaml.safe_dump(_DEFAULT_QOS, default_flow_style=False).strip()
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
    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a topic.

        Parameters
        ----------
        topic : str
            Absolute topic name, e.g. ``/site1/coupling/out``.
        msgtype : str
            Message type, e.g. ``fcev_msgs/msg/Site1Coupling``.

        Raises
        ------
        BagWriterError
            If the topic exists already, the type is unknown or messages were written.
        """
        if self._started:
            msg = f'{topic}: topics must be added before the first message is written'
            raise BagWriterError(msg)
        if topic in self._topics:
            msg = f'{topic}: topic added twice'
            raise BagWriterError(msg)
        if msgtype not in self.typestore.fielddefs:
            msg = f'{topic}: unknown message type {msgtype!r}'
            raise BagWriterError(msg)
        if msgtype not in self._schemas:
            definition, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = (len(self._schemas) + 1, definition)
        schema_id = self._schemas[msgtype][0]
        self._topics[topic] = _Topic(len(self._topics) + 1, topic, msgtype, schema_id)

    def _start(self) -> None:
        if self._started:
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
        self._start()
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
        entry.count += n
        entry.last_time_ns = int(times[-1])

    def write_serialized(
        self, topic: str, log_time_ns: ArrayLike, payloads: Sequence[bytes]
    ) -> None:
        """Write messages of any size (e.g. ``diagnostic_msgs/msg/DiagnosticArray``).

        Parameters
        ----------
        topic : str
            A registered topic.
        log_time_ns : array_like of int
            Log (= publish) time of each message [ns], non-decreasing.
        payloads : sequence of bytes
            CDR messages, e.g. from ``typestore.serialize_cdr``.
        """
        times = np.asarray(log_time_ns, dtype=np.int64)
        entry = self._topic(topic, times)
        if len(payloads) != times.size:
            msg = f'{topic}: {len(payloads)} payloads for {times.size} log times'
            raise BagWriterError(msg)
        self._start()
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
        entry.count += times.size
        if times.size:
            entry.last_time_ns = int(times[-1])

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

    def _metadata(self) -> dict[str, Any]:
        counts = [t.count for t in self._topics.values()]
        starts = [c.start_ns for c in self._chunks]
        ends = [c.end_ns for c in self._chunks]
        start = min(starts) if starts else 0
        duration = (max(ends) - start) if ends else 0
        topics = [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': copy.deepcopy(_DEFAULT_QOS),
                    'type_description_hash': self.typestore.hash_rihs01(t.msgtype),
                },
                'message_count': t.count,
            }
            for t in self._topics.values()
        ]
        return {
            'version': 9,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.mcap_path.name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(counts),
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'files': [
                {
                    'path': self.mcap_path.name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': sum(counts),
                },
            ],
            'custom_data': dict(self.custom_data),
            'ros_distro': 'jazzy',
        }

    def close(self) -> None:
        """Write the summary section, the footer and ``metadata.yaml``; close the file."""
        self._start()
        info = self._metadata()
        serialized = yaml.safe_dump(info, default_flow_style=False, sort_keys=False).strip()
        metadata_offset = self._position
        entries = _string('serialized_metadata') + _string(serialized)
        self._emit(_record(codec.OP_METADATA, _string('rosbag2') + _u32(len(entries)) + entries))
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
        self._emit(
            _record(
                codec.OP_METADATA_INDEX,
                _u64(metadata_offset) + _u64(metadata_length) + _string('rosbag2'),
            ),
        )
        statistics_start = self._position
        channel_counts = b''.join(_u16(t.channel_id) + _u64(t.count) for t in self._topics.values())
        start_ns = min((c.start_ns for c in self._chunks), default=0)
        end_ns = max((c.end_ns for c in self._chunks), default=0)
        self._emit(
            _record(
                codec.OP_STATISTICS,
                _u64(sum(t.count for t in self._topics.values()))
                + _u16(len(self._schemas))
                + _u32(len(self._topics))
                + _u32(0)
                + _u32(1)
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
        self._file.close()
        self._file = None

        text = yaml.safe_dump(
            {'rosbag2_bagfile_information': info}, default_flow_style=False, sort_keys=False
        )
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text, encoding='utf-8')
        os.replace(tmp, self.path / 'metadata.yaml')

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

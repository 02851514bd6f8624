# SPDX-License-Identifier: Apache-2.0
"""Durable metadata of the bags :class:`fcev_bringup.bagwriter.BagWriter` writes.

* :func:`write_atomic`: replace a file atomically and durably (temporary file, fsync,
  rename, fsync of the directory), used for ``metadata.yaml`` and ``manifest.json``;
* :func:`dump_yaml`: the YAML text of ``metadata.yaml`` (libyaml's emitter when present);
* :func:`reindex`: rebuild ``metadata.yaml`` from the summaries of a bag's MCAP files
  after a crash, as ``ros2 bag reindex`` does;
* :data:`DEFAULT_QOS`: the QoS the engine's publishers offer, in rosbag2 v9 notation.

After a crash the last file's counts in ``metadata.yaml`` may be stale: :func:`reindex`
rebuilds them from the files. Every rewrite of ``metadata.yaml`` is atomic and durable,
and the writer fsyncs the MCAP files before ``metadata.yaml`` lists them; between those
points a flush leaves the data to the operating system's write-back (an fsync per second
cost 100-150 ms of the recorder's thread on this machine under load).
"""

from __future__ import annotations

import copy
import os
import struct
from pathlib import Path
from typing import Any

import yaml

from fcev_common import codec

from .errors import BagWriterError

__all__ = [
    'DEFAULT_QOS',
    'dump_yaml',
    'file_counts',
    'file_entry',
    'fsync_directory',
    'reindex',
    'topic_entry',
    'write_atomic',
]

# Default QoS offered by the engine's publishers (rosbag2 v9 notation, rclpy defaults:
# keep last 10, reliable, volatile, infinite durations).
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
DEFAULT_QOS: list[dict[str, Any]] = [
    {
        'history': 'keep_last',
        'depth': 10,
        'reliability': 'reliable',
        'durability': 'volatile',
        'deadline': dict(INFINITE),
        'lifespan': dict(INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(INFINITE),
        'avoid_ros_namespace_conventions': False,
    },
]


#: libyaml's emitter when PyYAML has it (same text, a tenth of the time: a flush writes the
#: open file's metadata record), else PyYAML's own
DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)


def dump_yaml(data: Any, *, sort_keys: bool = False) -> str:
    return yaml.dump(data, Dumper=DUMPER, default_flow_style=False, sort_keys=sort_keys)


def fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Replace ``path`` by ``text`` atomically and durably.

    The text goes to ``<path>.tmp``, which is fsync'd and renamed over ``path``; the
    directory is fsync'd after the rename, so after a crash or a power cut the file is
    either the old or the new one, complete.
    """
    path = Path(path)
    tmp = path.with_name(path.name + '.tmp')
    with tmp.open('w', encoding='utf-8') as fobj:
        fobj.write(text)
        fobj.flush()
        os.fsync(fobj.fileno())
    os.replace(tmp, path)
    fsync_directory(path.parent)


def read_string(data: bytes, at: int) -> tuple[str, int]:
    (size,) = struct.unpack_from('<I', data, at)
    return data[at + 4 : at + 4 + size].decode(), at + 4 + size


def file_counts(path: Path) -> tuple[dict[str, tuple[str, int]], int, int]:
    """Per topic ``(type, messages)``, first and last log time [ns] of an MCAP file
    written by :class:`BagWriter`, from its summary (schemas, channels, statistics)."""
    footer_size = 1 + 8 + 8 + 8 + 4
    with path.open('rb') as fobj:
        size = fobj.seek(0, os.SEEK_END)
        if size < len(codec.MCAP_MAGIC) * 2 + footer_size:
            msg = f'{path}: too short for an MCAP file ({size} bytes)'
            raise BagWriterError(msg)
        fobj.seek(size - footer_size - len(codec.MCAP_MAGIC))
        footer = fobj.read(footer_size + len(codec.MCAP_MAGIC))
        if footer[0] != codec.OP_FOOTER or footer[footer_size:] != codec.MCAP_MAGIC:
            msg = f'{path}: no MCAP footer (the file was cut short while it was written)'
            raise BagWriterError(msg)
        summary_start, offsets_start = struct.unpack_from('<QQ', footer, 9)
        fobj.seek(summary_start)
        summary = fobj.read(offsets_start - summary_start)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    counts: dict[int, int] = {}
    start = end = 0
    at = 0
    while at < len(summary):
        opcode = summary[at]
        (length,) = struct.unpack_from('<Q', summary, at + 1)
        body = at + 9
        if opcode == codec.OP_SCHEMA:
            (schema_id,) = struct.unpack_from('<H', summary, body)
            schemas[schema_id], _ = read_string(summary, body + 2)
        elif opcode == codec.OP_CHANNEL:
            channel_id, schema_id = struct.unpack_from('<HH', summary, body)
            topic, _ = read_string(summary, body + 4)
            channels[channel_id] = (topic, schema_id)
        elif opcode == codec.OP_STATISTICS:
            # message count u64, schema count u16, four u32 counts, then the times
            start, end, pairs_size = struct.unpack_from('<QQI', summary, body + 26)
            pairs = summary[body + 46 : body + 46 + pairs_size]
            for pos in range(0, pairs_size, 10):
                channel_id, count = struct.unpack_from('<HQ', pairs, pos)
                counts[channel_id] = count
        at = body + length
    topics = {
        topic: (schemas[schema_id], counts.get(channel_id, 0))
        for channel_id, (topic, schema_id) in channels.items()
    }
    return topics, start, end


def topic_entry(name: str, msgtype: str, type_hash: str, count: int) -> dict[str, Any]:
    """One item of ``topics_with_message_count`` in ``metadata.yaml``."""
    return {
        'topic_metadata': {
            'name': name,
            'type': msgtype,
            'serialization_format': 'cdr',
            'offered_qos_profiles': copy.deepcopy(DEFAULT_QOS),
            'type_description_hash': type_hash,
        },
        'message_count': count,
    }


def file_entry(path: str, start_ns: int, duration_ns: int, count: int) -> dict[str, Any]:
    """One item of ``files`` in ``metadata.yaml``."""
    return {
        'path': path,
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'duration': {'nanoseconds': duration_ns},
        'message_count': count,
    }


def reindex(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Rebuild the counts and times of ``metadata.yaml`` of a bag written by
    :class:`BagWriter` from its MCAP files.

    After a crash (SIGKILL, power cut), ``metadata.yaml`` lists every file and topic of the
    bag but the counts of the open file date from the last split. Each file's summary holds
    its counts as of its last flush; this rewrites ``metadata.yaml`` from them
    (:func:`write_atomic`), keeping the topics' metadata (type hash, QoS) it had.

    Returns
    -------
    dict
        The bag information written.

    Raises
    ------
    BagWriterError
        The directory has no MCAP file, or one of them was cut short while it was
        written (its footer is missing).
    """
    path = Path(path)
    names = sorted(
        (p.name for p in path.glob(f'{path.name}_*.mcap')),
        key=lambda n: int(n[len(path.name) + 1 : -len('.mcap')]),
    )
    if not names:
        msg = f'{path}: no MCAP file {path.name}_<i>.mcap to reindex'
        raise BagWriterError(msg)
    try:
        old = yaml.safe_load((path / 'metadata.yaml').read_text(encoding='utf-8'))
        old = old['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        old = {'version': 9, 'storage_identifier': 'mcap', 'topics_with_message_count': []}
    topics = {
        item['topic_metadata']['name']: {**item, 'message_count': 0}
        for item in old.get('topics_with_message_count', [])
    }
    files = []
    for name in names:
        counts, start, end = file_counts(path / name)
        for topic, (msgtype, count) in counts.items():
            entry = topics.setdefault(topic, topic_entry(topic, msgtype, '', 0))
            entry['message_count'] += count
        total = sum(count for _, count in counts.values())
        files.append(file_entry(name, start if total else 0, end - start if total else 0, total))
    used = [f for f in files if f['message_count']]
    start = min((f['starting_time']['nanoseconds_since_epoch'] for f in used), default=0)
    end = max(
        (
            f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in used
        ),
        default=0,
    )
    bag = {
        **old,
        'relative_file_paths': names,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': list(topics.values()),
        'files': files,
    }
    write_atomic(path / 'metadata.yaml', dump_yaml({'rosbag2_bagfile_information': bag}))
    return bag

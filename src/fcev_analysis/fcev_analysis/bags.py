# SPDX-License-Identifier: Apache-2.0
"""Reading rosbag2 bags (MCAP and sqlite3) into numpy arrays.

The bag is opened with :class:`rosbags.highlevel.AnyReader`, which validates it and
decodes the message types from the definitions stored in the bag. Bags without stored
definitions (older sqlite3 bags) are decoded with the ROS 2 Jazzy types plus the
``fcev_msgs`` types parsed from their ``.msg`` files (found through the ament index,
``share/fcev_msgs/msg``, with a fallback to the source tree ``src/fcev_msgs/msg``); this
type store is built on first need, never at import.

Fast path: messages whose fields of interest sit in a fixed-layout prefix of the CDR
payload (primitives and strings, e.g. a ``std_msgs/Header`` followed by ``float64``
fields) are decoded in bulk with numpy: the byte offset of every field is computed per
message from the CDR alignment rules and the length of each string (``frame_id``), and
the values are gathered with one fancy index per field. For MCAP files the record
structure is walked by a compiled function instead of per-record Python. Anything the
fast path cannot do (big-endian CDR, sequences before a wanted field, one topic on
several channels) goes through rosbags' deserializer message by message.

The CDR layout rules (field order, primitives) and the bulk encoder are those of
:mod:`fcev_common.codec`, which the engine's bag writer uses too (``encode_fixed`` is
re-exported here).
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numba
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError

from fcev_common.codec import (
    MCAP_MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    PRIMITIVES,
    encode_fixed,
    wire_fields,
)
from fcev_common.typestore import fcev_msg_dir, fcev_typestore

from .errors import BagError, TopicError

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from rosbags.typesys.store import Typestore

__all__ = [
    'TopicData',
    'decode_fixed',
    'encode_fixed',
    'fcev_msg_dir',
    'fcev_typestore',
    'read_topics',
]


@dataclass(frozen=True)
class TopicData:
    """Decoded fields of one topic of one bag, sorted by header stamp.

    Attributes
    ----------
    topic : str
        Topic name.
    msgtype : str
        Message type, e.g. ``fcev_msgs/msg/VehicleState``.
    stamp_ns : numpy.ndarray
        ``header.stamp`` of every message [ns], int64, strictly increasing.
    log_time_ns : numpy.ndarray
        Bag log time of every message [ns], int64.
    fields : Mapping[str, numpy.ndarray]
        Requested fields (dotted paths for nested fields), float64 arrays.
    """

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    fields: Mapping[str, np.ndarray]


# --------------------------------------------------------------------------- types


# --------------------------------------------------------------------- CDR layout


def _gather(buf: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    size = np.dtype(dtype).itemsize
    if size == 1:
        return buf[at].view(dtype)
    idx = at[:, None] + np.arange(size, dtype=np.int64)
    return np.ascontiguousarray(buf[idx]).view(dtype).reshape(len(at))


def decode_fixed(
    store: Typestore,
    msgtype: str,
    buf: np.ndarray,
    starts: np.ndarray,
    lengths: np.ndarray,
    fields: Sequence[str],
) -> dict[str, np.ndarray] | None:
    """Decode fields of many CDR messages at once.

    Parameters
    ----------
    store : Typestore
        Type store that knows ``msgtype``.
    msgtype : str
        Message type of every payload.
    buf : numpy.ndarray
        uint8 buffer holding the serialized payloads.
    starts : numpy.ndarray
        Offset of each payload in ``buf`` [byte], int64.
    lengths : numpy.ndarray
        Length of each payload [byte], int64.
    fields : Sequence[str]
        Dotted field paths to decode, e.g. ``('header.stamp.sec', 'speed')``.

    Returns
    -------
    dict[str, numpy.ndarray] or None
        One array per field (native numpy dtype of the field), or None when the fast
        path does not apply (big-endian payloads, a wanted field behind a sequence or a
        fixed array, an unknown field).

    Raises
    ------
    ValueError
        If a payload is shorter than the layout it must have (truncated message).
    """
    n = len(starts)
    wanted = set(fields)
    out: dict[str, np.ndarray] = {}
    if n == 0:
        items = {p: t for k, p, t in wire_fields(store, msgtype) if k == 'prim'}
        if not wanted <= set(items):
            return None
        return {f: np.empty(0, dtype=PRIMITIVES[items[f]]) for f in fields}
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    if np.any(lengths < 4):
        msg = 'payload shorter than the CDR encapsulation header'
        raise ValueError(msg)
    # CDR_LE encapsulation: 0x00 0x01.
    if np.any(buf[starts] != 0) or np.any(buf[starts + 1] != 1):
        return None
    base = starts + 4
    body = lengths - 4
    pos = np.zeros(n, dtype=np.int64)
    for kind, path, typ in wire_fields(store, msgtype):
        if not wanted - set(out):
            break
        if kind == 'prim':
            dtype = PRIMITIVES[typ]
            size = np.dtype(dtype).itemsize
            pos = (pos + size - 1) // size * size
            if np.any(pos + size > body):
                msg = f'payload too short for field {path}'
                raise ValueError(msg)
            if path in wanted:
                out[path] = _gather(buf, base + pos, dtype)
            pos += size
        elif kind == 'string':
            pos = (pos + 3) // 4 * 4
            if np.any(pos + 4 > body):
                msg = f'payload too short for string {path}'
                raise ValueError(msg)
            strlen = _gather(buf, base + pos, '<u4').astype(np.int64)
            pos += 4 + strlen
            if np.any(pos > body):
                msg = f'payload too short for string {path}'
                raise ValueError(msg)
        else:
            break
    if wanted - set(out):
        return None
    return {f: out[f] for f in fields}


# ------------------------------------------------------------------------- MCAP


@numba.njit(cache=True)
def _count_records(buf: np.ndarray, begin: int, end: int) -> tuple[int, int]:
    i = begin
    n = 0
    while i + 9 <= end:
        size = 0
        for b in range(8):
            size |= np.int64(buf[i + 1 + b]) << (8 * b)
        if size < 0 or i + 9 + size > end:
            return n, i
        n += 1
        i += 9 + size
    return n, i


@numba.njit(cache=True)
def _fill_records(
    buf: np.ndarray, begin: int, end: int, ops: np.ndarray, starts: np.ndarray, sizes: np.ndarray
) -> None:
    i = begin
    n = 0
    while i + 9 <= end and n < len(ops):
        size = 0
        for b in range(8):
            size |= np.int64(buf[i + 1 + b]) << (8 * b)
        ops[n] = buf[i]
        starts[n] = i + 9
        sizes[n] = size
        n += 1
        i += 9 + size


def _walk(
    buf: np.ndarray, begin: int, end: int, what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    count, stop = _count_records(buf, begin, end)
    if stop != end:
        msg = f'{what} is truncated or corrupt at byte {stop}'
        raise ValueError(msg)
    ops = np.empty(count, dtype=np.uint8)
    starts = np.empty(count, dtype=np.int64)
    sizes = np.empty(count, dtype=np.int64)
    _fill_records(buf, begin, end, ops, starts, sizes)
    return ops, starts, sizes


def _u32(data: bytes | np.ndarray, at: int) -> int:
    return int.from_bytes(bytes(data[at : at + 4]), 'little')


def _u64(data: bytes | np.ndarray, at: int) -> int:
    return int.from_bytes(bytes(data[at : at + 8]), 'little')


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == 'zstd':
        try:
            from compression import zstd  # type: ignore[import-not-found]  # noqa: PLC0415 -- optional dependency: zstd (Python 3.14)
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef]  # noqa: PLC0415 -- optional dependency: backports.zstd
        raw = zstd.decompress(data)
    elif compression == 'lz4':
        from lz4.frame import decompress  # type: ignore[import-untyped]  # noqa: PLC0415 -- optional dependency: lz4

        raw = decompress(data)
    else:
        msg = f'unsupported chunk compression {compression!r}'
        raise ValueError(msg)
    if len(raw) != size:
        msg = f'chunk size mismatch: expected {size} bytes, got {len(raw)}'
        raise ValueError(msg)
    return raw


def _mcap_messages(
    path: Path, topics: Sequence[str]
) -> dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    """Message records of the given topics in one MCAP file.

    Returns, per topic, a list of segments ``(buf, log_time_ns, data_start, data_size)``.
    """
    with path.open('rb') as fobj:
        size = path.stat().st_size
        if size < 16:
            msg = 'file is too short for MCAP'
            raise ValueError(msg)
        mapped = mmap.mmap(fobj.fileno(), 0, access=mmap.ACCESS_READ)
    filebuf = np.frombuffer(mapped, dtype=np.uint8)
    if bytes(filebuf[:8]) != MCAP_MAGIC or bytes(filebuf[-8:]) != MCAP_MAGIC:
        msg = 'MCAP magic missing (truncated file?)'
        raise ValueError(msg)
    ops, starts, sizes = _walk(filebuf, 8, size - 8, 'file')

    segments: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    top_msgs = ops == OP_MESSAGE
    if np.any(top_msgs):
        segments.append((filebuf, ops[top_msgs], starts[top_msgs], sizes[top_msgs]))
    for start, rsize in zip(starts[ops == OP_CHUNK], sizes[ops == OP_CHUNK], strict=True):
        start = int(start)
        uncompressed = _u64(filebuf, start + 16)
        clen = _u32(filebuf, start + 28)
        compression = bytes(filebuf[start + 32 : start + 32 + clen]).decode()
        rec_at = start + 32 + clen
        rec_len = _u64(filebuf, rec_at)
        data_at = rec_at + 8
        if data_at + rec_len > start + rsize:
            msg = 'chunk records exceed the chunk'
            raise ValueError(msg)
        if compression:
            raw = _decompress(
                bytes(filebuf[data_at : data_at + rec_len]), compression, uncompressed
            )
            cbuf = np.frombuffer(raw, dtype=np.uint8)
            cops, cstarts, csizes = _walk(cbuf, 0, len(cbuf), 'chunk')
            segments.append((cbuf, cops, cstarts, csizes))
        else:
            cops, cstarts, csizes = _walk(filebuf, data_at, data_at + rec_len, 'chunk')
            segments.append((filebuf, cops, cstarts, csizes))

    # Channels: top level (summary) and inside chunks.
    channels: dict[int, str] = {}
    chan_sources = [(filebuf, starts[ops == OP_CHANNEL])]
    chan_sources += [(b, s[o == OP_CHANNEL]) for b, o, s, _ in segments]
    for buf, chan_starts in chan_sources:
        for at in chan_starts:
            at = int(at)
            cid = int(buf[at]) | (int(buf[at + 1]) << 8)
            tlen = _u32(buf, at + 4)
            channels[cid] = bytes(buf[at + 8 : at + 8 + tlen]).decode()
    ids: dict[str, list[int]] = {}
    for cid, topic in channels.items():
        ids.setdefault(topic, []).append(cid)

    result: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]] = {}
    for topic in topics:
        if len(ids.get(topic, [])) != 1:
            continue
        cid = ids[topic][0]
        parts = []
        for buf, cops, cstarts, csizes in segments:
            sel = cops == OP_MESSAGE
            mstarts = cstarts[sel]
            msizes = csizes[sel]
            if len(mstarts) == 0:
                continue
            chan = _gather(buf, mstarts, '<u2')
            mine = chan == cid
            mstarts = mstarts[mine]
            msizes = msizes[mine]
            if np.any(msizes < 22):
                msg = 'message record too short'
                raise ValueError(msg)
            log_time = _gather(buf, mstarts + 6, '<u8').astype(np.int64)
            parts.append((buf, log_time, mstarts + 22, msizes - 22))
        result[topic] = parts
    return result


# ------------------------------------------------------------------------ reader


def _stamp_fields() -> tuple[str, str]:
    return ('header.stamp.sec', 'header.stamp.nanosec')


def _open_reader(bag: Path):  # noqa: ANN202
    try:
        reader = AnyReader([bag])
        reader.open()
    except AnyReaderError as err:
        if 'no type definitions' not in str(err):
            raise BagError(str(bag), f'cannot be opened: {err}') from None
    else:
        return reader
    try:
        reader = AnyReader([bag], default_typestore=fcev_typestore())
        reader.open()
    except AnyReaderError as err:
        raise BagError(str(bag), f'cannot be opened: {err}') from None
    return reader


def _finish(
    bag: Path,
    topic: str,
    msgtype: str,
    stamp_ns: np.ndarray,
    log_ns: np.ndarray,
    fields: dict[str, np.ndarray],
) -> TopicData:
    if len(stamp_ns) == 0:
        raise TopicError(str(bag), topic, 'has no messages')
    order = np.argsort(stamp_ns, kind='stable')
    stamp_ns = stamp_ns[order]
    keep = np.ones(len(stamp_ns), dtype=bool)
    keep[1:] = np.diff(stamp_ns) > 0
    sel = order[keep]
    out = {k: np.asarray(v, dtype=np.float64)[sel] for k, v in fields.items()}
    for key, val in out.items():
        if not np.all(np.isfinite(val)):
            bad = int(np.count_nonzero(~np.isfinite(val)))
            raise TopicError(str(bag), topic, f'field {key} has {bad} non-finite values')
    return TopicData(topic, msgtype, stamp_ns[keep], log_ns[sel], out)


def read_topics(bag: str | Path, request: Mapping[str, Sequence[str]]) -> dict[str, TopicData]:
    """Read fields of topics from a rosbag2 bag.

    Parameters
    ----------
    bag : str or pathlib.Path
        Bag directory (with ``metadata.yaml``; MCAP or sqlite3 storage).
    request : Mapping[str, Sequence[str]]
        Fields to decode per topic, dotted paths relative to the message, e.g.
        ``{'/site2/vehicle/state': ('speed', 'distance')}``. Every topic must carry a
        ``std_msgs/Header``; its ``stamp`` becomes :attr:`TopicData.stamp_ns`.

    Returns
    -------
    dict[str, TopicData]
        One entry per requested topic, sorted by header stamp (messages with a stamp
        equal to the previous one are dropped).

    Raises
    ------
    BagError
        If the bag is missing, cannot be opened, or is corrupt or truncated.
    TopicError
        If a topic is missing, empty, of a type without the requested field, or has
        non-finite values.
    """
    bag = Path(bag)
    if not bag.exists():
        raise BagError(str(bag), 'does not exist') from None
    reader = _open_reader(bag)
    try:
        return _read(reader, bag, request)
    finally:
        reader.close()


def _read(reader, bag: Path, request: Mapping[str, Sequence[str]]) -> dict[str, TopicData]:  # noqa: ANN001
    conns: dict[str, list] = {}
    for conn in reader.connections:
        conns.setdefault(conn.topic, []).append(conn)
    for topic in request:
        if topic not in conns:
            raise TopicError(str(bag), topic, 'is missing') from None
    store = reader.typestore
    result: dict[str, TopicData] = {}
    pending = list(request)

    storages = [
        st for r in reader.readers for st in getattr(getattr(r, 'storage', None), 'storages', [])
    ]
    storage_paths = [Path(st.path) for st in storages if hasattr(st, 'path')]
    is_mcap = bool(storages) and all(type(st).__name__ == 'McapReader' for st in storages)
    is_mcap = is_mcap and len(storage_paths) == len(storages)
    if is_mcap:
        try:
            per_file = [_mcap_messages(p, pending) for p in storage_paths]
        except (ValueError, OSError) as err:
            raise BagError(str(bag), f'corrupt or truncated MCAP data: {err}') from None
        for topic in list(pending):
            if len(conns[topic]) != 1 or any(topic not in f for f in per_file):
                continue
            msgtype = conns[topic][0].msgtype
            names = [*_stamp_fields(), *request[topic]]
            logs, cols = [], {k: [] for k in names}
            fast = True
            for parts in (f[topic] for f in per_file):
                for buf, log_time, dstart, dsize in parts:
                    try:
                        dec = decode_fixed(store, msgtype, buf, dstart, dsize, names)
                    except ValueError as err:
                        raise TopicError(str(bag), topic, f'corrupt message: {err}') from None
                    except KeyError:
                        dec = None
                    if dec is None:
                        fast = False
                        break
                    logs.append(log_time)
                    for k in names:
                        cols[k].append(dec[k])
                if not fast:
                    break
            if not fast:
                continue
            count = sum(len(x) for x in logs)
            if count != conns[topic][0].msgcount and conns[topic][0].msgcount:
                raise BagError(
                    str(bag),
                    f'topic {topic}: {count} messages in the data but '
                    f'{conns[topic][0].msgcount} in the index',
                ) from None
            merged = {k: np.concatenate(v) if v else np.empty(0) for k, v in cols.items()}
            stamp_ns = merged.pop('header.stamp.sec').astype(np.int64) * 1_000_000_000 + merged.pop(
                'header.stamp.nanosec'
            ).astype(np.int64)
            log_ns = np.concatenate(logs) if logs else np.empty(0, dtype=np.int64)
            result[topic] = _finish(bag, topic, msgtype, stamp_ns, log_ns, merged)
            pending.remove(topic)

    for topic in pending:
        result[topic] = _read_slow(reader, bag, topic, conns[topic], request[topic])
    return {t: result[t] for t in request}


def _read_slow(reader, bag: Path, topic: str, conns: list, names: Sequence[str]) -> TopicData:  # noqa: ANN001
    raws: list[bytes] = []
    logs: list[int] = []
    msgtypes = {c.msgtype for c in conns}
    if len(msgtypes) != 1:
        raise TopicError(str(bag), topic, f'has several types {sorted(msgtypes)}') from None
    msgtype = msgtypes.pop()
    try:
        for _, timestamp, raw in reader.messages(connections=conns):
            raws.append(raw)
            logs.append(timestamp)
    except Exception as err:  # noqa: BLE001  (rosbags raises several unrelated types for bad data)
        raise BagError(str(bag), f'corrupt or truncated data on {topic}: {err}') from None
    allnames = [*_stamp_fields(), *names]
    dec = None
    if raws:
        lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=len(raws))
        starts = np.zeros(len(raws), dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        buf = np.frombuffer(b''.join(raws), dtype=np.uint8)
        try:
            dec = decode_fixed(reader.typestore, msgtype, buf, starts, lengths, allnames)
        except ValueError as err:
            raise TopicError(str(bag), topic, f'corrupt message: {err}') from None
        except KeyError:
            dec = None
    if dec is None:
        cols: dict[str, list[float]] = {k: [] for k in allnames}
        for raw in raws:
            try:
                msg = reader.deserialize(raw, msgtype)
            except AnyReaderError as err:
                raise TopicError(str(bag), topic, f'corrupt message: {err}') from None
            for k in allnames:
                obj = msg
                try:
                    for part in k.split('.'):
                        obj = getattr(obj, part)
                except AttributeError:
                    raise TopicError(str(bag), topic, f'{msgtype} has no field {k}') from None
                cols[k].append(float(obj))
        dec = {k: np.asarray(v) for k, v in cols.items()}
    stamp_ns = dec.pop('header.stamp.sec').astype(np.int64) * 1_000_000_000 + dec.pop(
        'header.stamp.nanosec'
    ).astype(np.int64)
    return _finish(bag, topic, msgtype, stamp_ns, np.asarray(logs, dtype=np.int64), dec)

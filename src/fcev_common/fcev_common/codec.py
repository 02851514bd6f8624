# SPDX-License-Identifier: Apache-2.0
"""Fixed-layout CDR messages in bulk, and the MCAP record opcodes.

Both the offline engine's bag writer and the analysis reader handle messages whose fields
of interest are primitives at offsets that the CDR rules fix (a ``std_msgs/Header`` with a
constant ``frame_id``, then numbers). This module holds what they share:

* :func:`wire_fields`: a message type flattened into its fields in wire order;
* :class:`FixedLayout`: the byte layout of such a type and the bulk encoder (a template
  message serialized once by ``rosbags``, the varying fields written into an
  ``(n_messages, size)`` byte array at their offsets); :func:`encode_fixed` is the
  one-call form;
* :func:`encode_diagnostic_array`: ``diagnostic_msgs/DiagnosticArray`` (strings and
  sequences, no fixed layout) straight from plain status tuples;
* the MCAP magic and record opcodes (https://mcap.dev/spec).

Notes
-----
Offsets follow XCDR1, the ROS 2 default, little endian: a 4-byte encapsulation header
(``00 01 00 00``), then each primitive aligned to its size (at most 8) relative to the
end of the header, a string as a uint32 length (including the terminating NUL) and its
bytes, a sequence as a uint32 count and its elements.

References
----------
Object Management Group, *DDS-XTypes 1.3*, section 7.4 (extended CDR encoding, XCDR1).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from rosbags.interfaces import Nodetype

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from numpy.typing import ArrayLike, NDArray
    from rosbags.typesys.store import Typestore

__all__ = [
    'CDR_HEADER_SIZE',
    'MCAP_MAGIC',
    'OP_CHANNEL',
    'OP_CHUNK',
    'OP_CHUNK_INDEX',
    'OP_DATA_END',
    'OP_FOOTER',
    'OP_HEADER',
    'OP_MESSAGE',
    'OP_MESSAGE_INDEX',
    'OP_METADATA',
    'OP_METADATA_INDEX',
    'OP_SCHEMA',
    'OP_STATISTICS',
    'OP_SUMMARY_OFFSET',
    'PRIMITIVES',
    'CodecError',
    'FixedLayout',
    'LayoutField',
    'align',
    'encode_diagnostic_array',
    'encode_fixed',
    'wire_fields',
]

#: numpy dtype of each CDR primitive (little endian).
PRIMITIVES: dict[str, str] = {
    'bool': 'u1',
    'byte': 'u1',
    'char': 'u1',
    'int8': 'i1',
    'uint8': 'u1',
    'int16': '<i2',
    'uint16': '<u2',
    'int32': '<i4',
    'uint32': '<u4',
    'int64': '<i8',
    'uint64': '<u8',
    'float32': '<f4',
    'float64': '<f8',
}
#: Bytes of the CDR encapsulation header in front of every payload.
CDR_HEADER_SIZE = 4

MCAP_MAGIC = b'\x89MCAP0\r\n'
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

_TIME_TYPE = 'builtin_interfaces/msg/Time'
_NS_PER_S = 1_000_000_000


class CodecError(ValueError):
    """A message type or a value that a fixed layout cannot encode (the message says why)."""


def align(pos: int, size: int) -> int:
    """``pos`` rounded up to a multiple of ``size`` [byte]."""
    return (pos + size - 1) // size * size


def wire_fields(store: Typestore, msgtype: str, prefix: str = '') -> list[tuple[str, str, str]]:
    """A message type flattened into ``(kind, path, type)`` items in wire order.

    ``kind`` is ``prim`` (a primitive, ``type`` its name), ``string``, ``seq`` (a
    sequence of any element type) or ``other`` (fixed arrays and the like, which end a
    fixed layout); ``path`` is the dotted field path, e.g. ``header.stamp.sec``.
    """
    items: list[tuple[str, str, str]] = []
    for name, (node, arg) in store.fielddefs[msgtype][1]:
        path = f'{prefix}{name}'
        if node == Nodetype.NAME:
            items.extend(wire_fields(store, arg, f'{path}.'))
        elif node == Nodetype.BASE:
            typ = arg[0]
            if typ in PRIMITIVES:
                items.append(('prim', path, typ))
            elif typ == 'string':
                items.append(('string', path, typ))
            else:
                items.append(('other', path, typ))
        elif node == Nodetype.SEQUENCE:
            items.append(('seq', path, ''))
        else:
            items.append(('other', path, ''))
    return items


def _time_paths(store: Typestore, msgtype: str, prefix: str = '') -> set[str]:
    """Dotted paths of the ``builtin_interfaces/msg/Time`` fields of a type."""
    out: set[str] = set()
    for name, (node, arg) in store.fielddefs[msgtype][1]:
        if node == Nodetype.NAME:
            if arg == _TIME_TYPE:
                out.add(f'{prefix}{name}')
            out |= _time_paths(store, arg, f'{prefix}{name}.')
    return out


@dataclass(frozen=True)
class LayoutField:
    """Offset of a primitive after the encapsulation header [byte], and its dtype."""

    offset: int
    dtype: np.dtype[Any]


class FixedLayout:
    """CDR byte layout of a message type whose varying fields are primitives.

    Parameters
    ----------
    typestore : rosbags.typesys.store.Typestore
        Type store that knows ``msgtype`` and its dependencies.
    msgtype : str
        Message type, e.g. ``fcev_msgs/msg/Site1Coupling``.
    constants : mapping of str to object, optional
        Values of fields that are the same in every message of a topic, by dotted path
        (``header.frame_id``, ``direction``, ``present``). Strings must be constant
        (their length moves later offsets); sequences must be empty.

    Attributes
    ----------
    fields : dict of str to LayoutField
        Every primitive field by dotted path.
    time_fields : set of str
        Paths of the ``builtin_interfaces/msg/Time`` fields (``header.stamp``).
    template : numpy.ndarray
        The payload with the constants and every varying field 0, uint8.
    size : int
        Payload size [byte], encapsulation header included.

    Notes
    -----
    The template is serialized by ``typestore.serialize_cdr``, so the constant parts
    are exactly ``rosbags``'; the computed size is checked against it. Errors are raised
    as :attr:`error` (:class:`CodecError`; a package's own subclass may name its own
    error type there).
    """

    error: ClassVar[type[Exception]] = CodecError

    def __init__(
        self,
        typestore: Typestore,
        msgtype: str,
        constants: Mapping[str, object] | None = None,
    ) -> None:
        self.msgtype = msgtype
        self._typestore = typestore
        self._constants = dict(constants or {})
        self.fields: dict[str, LayoutField] = {}
        self.time_fields = _time_paths(typestore, msgtype)
        used: set[str] = set()
        pos = 0
        for kind, path, typ in wire_fields(typestore, msgtype):
            if kind == 'prim':
                dtype = np.dtype(PRIMITIVES[typ])
                pos = align(pos, min(dtype.itemsize, 8))
                self.fields[path] = LayoutField(pos, dtype)
                pos += dtype.itemsize
            elif kind == 'string':
                value = str(self._constants.get(path, ''))
                pos = align(pos, 4) + 4 + len(value.encode()) + 1
            elif kind == 'seq':
                if path in self._constants:
                    msg = f'{msgtype}: sequence field {path!r} must stay empty in a fixed layout'
                    raise self.error(msg)
                pos = align(pos, 4) + 4
            else:
                msg = f'{msgtype}: field {path!r} (arrays) is not supported in a fixed layout'
                raise self.error(msg)
            if path in self._constants:
                used.add(path)
        unused = set(self._constants) - used
        if unused:
            msg = f'{msgtype}: unknown constant field(s) {sorted(unused)}'
            raise self.error(msg)
        message = self._build(msgtype, '')
        template = np.frombuffer(bytes(typestore.serialize_cdr(message, msgtype)), dtype=np.uint8)
        if template.size != pos + CDR_HEADER_SIZE:
            msg = (
                f'{msgtype}: computed CDR size {pos + CDR_HEADER_SIZE} differs from the '
                f"serializer's {template.size}"
            )
            raise self.error(msg)
        self.template = template
        self.size = int(template.size)

    def _build(self, msgtype: str, prefix: str) -> object:
        """The template message: constants where given, else 0, empty strings, sequences."""
        kwargs: dict[str, object] = {}
        for name, (node, desc) in self._typestore.fielddefs[msgtype][1]:
            path = prefix + name
            if node == Nodetype.BASE:
                typename = desc[0]
                value = self._constants.get(path)
                if typename == 'string':
                    kwargs[name] = str(value or '')
                elif typename == 'bool':
                    kwargs[name] = bool(value or False)
                elif typename.startswith('float'):
                    kwargs[name] = float(value or 0.0)  # type: ignore[arg-type]
                else:
                    kwargs[name] = int(value or 0)  # type: ignore[call-overload]
            elif node == Nodetype.NAME:
                kwargs[name] = self._build(desc, path + '.')
            else:
                sub_node, sub_desc = desc[0]
                if sub_node == Nodetype.BASE and sub_desc[0] != 'string':
                    kwargs[name] = np.empty(0, dtype=np.dtype(PRIMITIVES[sub_desc[0]]))
                else:
                    kwargs[name] = []
        return self._typestore.types[msgtype](**kwargs)

    def serialize(self, n_messages: int, columns: Mapping[str, ArrayLike]) -> NDArray[np.uint8]:
        """Serialize ``n_messages`` messages at once.

        Parameters
        ----------
        n_messages : int
            Number of messages [-].
        columns : mapping of str to array_like
            Value of each varying field by dotted path, each a scalar or an array of shape
            ``(n_messages,)``; fields not given keep the template's value. A
            ``builtin_interfaces/msg/Time`` field (e.g. ``header.stamp``) may be given as
            integer nanoseconds [ns]; it is split into ``sec`` and ``nanosec``.

        Returns
        -------
        numpy.ndarray
            ``uint8`` array of shape ``(n_messages, size)``, one CDR message per row.
        """
        out = np.empty((n_messages, self.size), dtype=np.uint8)
        out[:] = self.template
        for path, values in columns.items():
            if path in self.time_fields:
                ns = np.asarray(values, dtype=np.int64)
                self._put(out, path + '.sec', ns // _NS_PER_S)
                self._put(out, path + '.nanosec', ns % _NS_PER_S)
            else:
                self._put(out, path, values)
        return out

    def _put(self, out: NDArray[np.uint8], path: str, values: ArrayLike) -> None:
        try:
            spec = self.fields[path]
        except KeyError:
            msg = f'{self.msgtype} has no primitive field {path!r}; fields: {sorted(self.fields)}'
            raise self.error(msg) from None
        column = np.broadcast_to(np.asarray(values).astype(spec.dtype), (out.shape[0],))
        start = CDR_HEADER_SIZE + spec.offset
        width = spec.dtype.itemsize
        out[:, start : start + width] = (
            np.ascontiguousarray(column).view(np.uint8).reshape(out.shape[0], width)
        )


def encode_fixed(
    store: Typestore,
    msgtype: str,
    values: Mapping[str, ArrayLike],
    n: int,
    strings: Mapping[str, str] | None = None,
) -> NDArray[np.uint8]:
    """Serialize ``n`` messages of one type in bulk (:class:`FixedLayout` in one call).

    Parameters
    ----------
    store : Typestore
        Type store that knows ``msgtype``.
    msgtype : str
        Message type.
    values : mapping of str to array_like
        Values per dotted primitive field path, arrays of length ``n`` or scalars;
        missing primitive fields are 0.
    n : int
        Number of messages.
    strings : mapping of str to str, optional
        Constant value per string field (default empty strings); sequences are empty.

    Returns
    -------
    numpy.ndarray
        uint8 array of shape ``(n, size)``; row ``i`` is the payload of message ``i``.
    """
    return FixedLayout(store, msgtype, strings).serialize(n, values)


_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')


def _put_string(out: bytearray, text: str) -> None:
    """A CDR string: aligned uint32 length (with the NUL), the bytes, the NUL."""
    data = text.encode()
    out += bytes(-(len(out) - CDR_HEADER_SIZE) % 4)
    out += _U32.pack(len(data) + 1)
    out += data
    out.append(0)


def encode_diagnostic_array(stamp_ns: int, statuses: Sequence[Any], frame_id: str = '') -> bytes:
    """CDR payload of a ``diagnostic_msgs/DiagnosticArray``.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` [ns].
    statuses : sequence
        Each with ``level`` (0..3), ``name``, ``message``, ``hardware_id`` and ``values``
        (``(key, value)`` string pairs), e.g. :class:`fcev_common.diagnostics.Status`.
    frame_id : str
        ``header.frame_id``.

    Returns
    -------
    bytes
        The message as ``rosbags``' ``serialize_cdr`` writes it (little endian), without
        building message objects.
    """
    out = bytearray(b'\x00\x01\x00\x00')
    out += _TIME.pack(stamp_ns // _NS_PER_S, stamp_ns % _NS_PER_S)
    _put_string(out, frame_id)
    out += bytes(-(len(out) - CDR_HEADER_SIZE) % 4)
    out += _U32.pack(len(statuses))
    for status in statuses:
        out.append(status.level)  # byte: no alignment
        _put_string(out, status.name)
        _put_string(out, status.message)
        _put_string(out, status.hardware_id)
        out += bytes(-(len(out) - CDR_HEADER_SIZE) % 4)
        out += _U32.pack(len(status.values))
        for key, value in status.values:
            _put_string(out, key)
            _put_string(out, value)
    return bytes(out)

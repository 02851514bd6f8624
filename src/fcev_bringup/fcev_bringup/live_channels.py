# SPDX-License-Identifier: Apache-2.0
"""Channels of the live view: ROS messages as JSON, their JSON schemas, rate limits.

The ``live_view`` node (:mod:`fcev_bringup.live_view_node`) exposes ROS topics on a
Foxglove WebSocket server, one JSON channel per topic. This module holds what it does
that needs no ``rclpy``:

- :func:`message_json` turns a ROS message into a JSON object with the message's own
  field names and nesting: a ``builtin_interfaces/Time`` or ``Duration`` (the header
  stamp) becomes a number of seconds, floats stay numbers (``null`` when NaN or
  infinite: JSON has no such numbers), integers, booleans and strings stay as they are,
  sequences and arrays become lists, a single ``octet`` an integer. A path such as
  ``/site2/vehicle/state.speed`` or ``/link/statistics.delay_last`` in a Foxglove panel
  therefore names the same field as in the ROS message.
- :func:`json_schema` is the JSON schema of a message type in the same form, titled
  with the ROS type name (``fcev_msgs/msg/VehicleState``), so that a client knows every
  field before the first message.
- :class:`RateGate` limits the messages of one channel to a maximum rate.
- :func:`channel_topic` names a channel after its topic, relative to the node
  namespace, and :func:`check_host` keeps the server on the loopback interface unless
  told otherwise.
"""

from __future__ import annotations

import importlib
import ipaddress
import math
import re
from functools import lru_cache
from typing import Any, Callable

from fcev_common.contract import BAG_TOPICS, SITES, site_topics

__all__ = [
    'DEFAULT_TOPICS',
    'RateGate',
    'channel_topic',
    'check_host',
    'json_schema',
    'message_class',
    'message_json',
]

#: Topics the live view exposes by default and their message types: every topic of a
#: run's bag (sent, received and estimated coupling samples of both directions, the
#: model states, link statistics, diagnostics) and the status of both observers.
DEFAULT_TOPICS: tuple[tuple[str, str], ...] = (
    *BAG_TOPICS,
    *((site_topics(s).observer_status, 'fcev_msgs/msg/ObserverStatus') for s in SITES),
)

_INTEGERS = {
    'octet',
    'char',
    'byte',
    'int8',
    'uint8',
    'int16',
    'uint16',
    'int32',
    'uint32',
    'int64',
    'uint64',
}
_FLOATS = {'float', 'double', 'long double', 'float32', 'float64'}
_TIMES = {'builtin_interfaces/Time', 'builtin_interfaces/Duration'}
_SEQUENCE = re.compile(r'^sequence<(.+?)(?:, *\d+)?>$')
_ARRAY = re.compile(r'^(.+)\[\d*\]$')
_STRING = re.compile(r'^w?string(?:<\d+>)?$')


def message_class(type_name: str) -> type:
    """The Python class of a ROS message type (``pkg/msg/Name`` or ``pkg/Name``).

    Raises
    ------
    ValueError
        ``type_name`` is not of that form or names no installed message.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {type_name!r}: must be pkg/msg/Name')
    package, kind, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r}: not installed') from None


def _fields(cls: type) -> dict[str, str]:
    return cls.get_fields_and_field_types()


def _type_name(cls: type) -> str:
    package = cls.__module__.split('.')[0]
    return f'{package}/msg/{cls.__name__}'


def _element(type_str: str) -> str | None:
    """Element type of a sequence or array type string, ``None`` for a scalar."""
    match = _SEQUENCE.match(type_str) or _ARRAY.match(type_str)
    return match.group(1) if match else None


def _schema(type_str: str) -> dict[str, Any]:
    element = _element(type_str)
    if element is not None:
        return {'type': 'array', 'items': _schema(element)}
    if type_str in _TIMES:
        return {'type': 'number', 'description': f'{type_str} in seconds [s]'}
    if type_str in _FLOATS:
        return {'type': 'number', 'description': 'null when NaN or infinite'}
    if type_str in _INTEGERS:
        return {'type': 'integer'}
    if type_str == 'boolean':
        return {'type': 'boolean'}
    if _STRING.match(type_str):
        return {'type': 'string'}
    return _object_schema(message_class(type_str))


def _object_schema(cls: type) -> dict[str, Any]:
    return {'type': 'object', 'properties': {name: _schema(t) for name, t in _fields(cls).items()}}


def json_schema(cls: type) -> dict[str, Any]:
    """JSON schema of the objects :func:`message_json` makes of ``cls`` messages.

    Titled with the ROS type name (``fcev_msgs/msg/VehicleState``).
    """
    return {'title': _type_name(cls), **_object_schema(cls)}


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _octet(value: Any) -> int:
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def _seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@lru_cache(maxsize=None)
def _converter(type_str: str) -> Callable[[Any], Any]:
    element = _element(type_str)
    if element is not None:
        convert = _converter(element)
        return lambda values: [convert(v) for v in values]
    if type_str in _TIMES:
        return _seconds
    if type_str in _FLOATS:
        return _finite
    if type_str in ('octet', 'byte', 'char'):
        return _octet
    if type_str in _INTEGERS:
        return int
    if type_str == 'boolean':
        return bool
    if _STRING.match(type_str):
        return str
    return _message_converter(message_class(type_str))


@lru_cache(maxsize=None)
def _message_converter(cls: type) -> Callable[[Any], dict[str, Any]]:
    fields = tuple((name, _converter(t)) for name, t in _fields(cls).items())
    return lambda msg: {name: convert(getattr(msg, name)) for name, convert in fields}


def message_json(msg: Any) -> dict[str, Any]:
    """The JSON object of ROS message ``msg`` (see the module documentation)."""
    return _message_converter(type(msg))(msg)


class RateGate:
    """Admits at most ``max_rate_hz`` samples per second, on average, of one stream.

    Samples are admitted on a grid of period ``1 / max_rate_hz``: the first sample at or
    after each grid point passes, the others are dropped, so a faster stream is thinned
    to the maximum rate and a slower one passes whole. After a pause the grid restarts
    at the next sample; in any window of ``T`` seconds at most ``T * max_rate_hz + 2``
    samples pass.

    Parameters
    ----------
    max_rate_hz : float
        Maximum mean rate [Hz], > 0.
    """

    def __init__(self, max_rate_hz: float) -> None:
        if not max_rate_hz > 0.0:
            raise ValueError(f'max_rate_hz = {max_rate_hz!r}: must be > 0 [Hz]')
        self.period_ns = max(1, round(1e9 / max_rate_hz))
        self._due: int | None = None

    def admit(self, t_ns: int) -> bool:
        """Whether the sample arriving at ``t_ns`` [ns] (a monotonic clock) passes."""
        if self._due is not None and t_ns < self._due:
            return False
        due = t_ns if self._due is None else max(self._due, t_ns - self.period_ns)
        self._due = due + self.period_ns
        return True


def channel_topic(topic: str) -> str:
    """Channel name of ``topic``: the name as given, relative ones with a leading ``/``.

    A relative topic (``site1/coupling/out``) resolves in the node's namespace, while its
    channel keeps the name without the namespace (``/site1/coupling/out``), so the
    shipped layout fits every platform instance.
    """
    return topic if topic.startswith('/') else '/' + topic


def check_host(host: str, allow_remote: bool) -> str:
    """``host`` if the server may listen there, else a :class:`ValueError`.

    The server has no authentication: it listens on a loopback address (``127.0.0.1``,
    ``::1``, ``localhost``) unless ``allow_remote`` is set.
    """
    if not host:
        raise ValueError(
            'parameter host is empty: give the address to listen on (127.0.0.1 for this host only)'
        )
    if allow_remote or host == 'localhost':
        return host
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ValueError(
            f'parameter host = {host!r}: must be a loopback address (127.0.0.1, '
            '::1, localhost); the live view has no authentication, set '
            'allow_remote:=true to serve other hosts on a trusted network'
        )
    return host

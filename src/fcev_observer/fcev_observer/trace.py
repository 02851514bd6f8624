# SPDX-License-Identifier: Apache-2.0
"""Reading measured delay traces for the link's trace-replay model.

Three formats are accepted:

``one_way``
    Plain text (or CSV), one measured one-way delay per line; with several columns the
    last one holds the delay. Blank lines, ``#`` comments and one non-numeric header
    line are skipped. Unit from ``unit`` (``s`` or ``ms``).
``rtt``
    As ``one_way`` but each value is a round-trip time; the one-way delay is RTT/2
    (symmetric path assumption).
``ping``
    The plain output of ``ping`` (iputils, BSD/macOS or Windows): every reply line with
    ``time=12.3 ms`` (or ``time<1ms``) gives one RTT in milliseconds; one-way = RTT/2.
    Summary and timeout lines are skipped (timeouts are not replayed as losses; use the
    link's loss model for those).

The one-way delays are returned in integer nanoseconds, in file order.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .errors import ParameterError, TraceError

__all__ = ['TRACE_FORMATS', 'TRACE_UNITS', 'load_trace', 'parse_trace']

TRACE_FORMATS = ('one_way', 'rtt', 'ping')
TRACE_UNITS = {'s': 1e9, 'ms': 1e6, 'us': 1e3}

_PING_TIME = re.compile(r'time\s*([=<])\s*([0-9]+(?:[.,][0-9]+)?)\s*(ms|s|us|µs)?', re.I)
_PING_UNIT_NS = {'ms': 1e6, 's': 1e9, 'us': 1e3, 'µs': 1e3, None: 1e6}


def _parse_columns(text: str, source: str) -> list[float]:
    values: list[float] = []
    header_skipped = False
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        field = re.split(r'[,;\s]+', line.rstrip(',; \t'))[-1]
        try:
            values.append(float(field))
        except ValueError:
            if not values and not header_skipped:
                header_skipped = True
                continue
            raise TraceError(source, f'line {number}: {raw.strip()!r} is not a number') from None
    return values


def _parse_ping(text: str) -> list[float]:
    values: list[float] = []
    for raw in text.splitlines():
        if 'rtt ' in raw or 'round-trip' in raw or 'min/avg' in raw:
            continue
        match = _PING_TIME.search(raw)
        if match is None:
            continue
        unit = match.group(3)
        scale = _PING_UNIT_NS[unit.lower() if unit else None]
        values.append(float(match.group(2).replace(',', '.')) * scale)
    return values


def parse_trace(text: str, fmt: str, unit: str = 's', source: str = '<text>') -> np.ndarray:
    """Parse trace text into one-way delays.

    Parameters
    ----------
    text : str
        File content.
    fmt : str
        ``one_way``, ``rtt`` or ``ping``.
    unit : str
        Unit of the values for ``one_way``/``rtt``: ``s``, ``ms`` or ``us``
        (``ping`` reads the unit from each line).
    source : str
        Name used in error messages.

    Returns
    -------
    numpy.ndarray
        One-way delays [ns], int64, >= 0.
    """
    if fmt not in TRACE_FORMATS:
        raise ParameterError('trace.format', fmt, '-', f'one of {", ".join(TRACE_FORMATS)}')
    if fmt == 'ping':
        values_ns = np.asarray(_parse_ping(text), dtype=float)
        halve = True
    else:
        if unit not in TRACE_UNITS:
            raise ParameterError('trace.unit', unit, '-', f'one of {", ".join(TRACE_UNITS)}')
        values_ns = np.asarray(_parse_columns(text, source), dtype=float) * TRACE_UNITS[unit]
        halve = fmt == 'rtt'
    if values_ns.size == 0:
        raise TraceError(source, f'no delay values found (format {fmt!r})')
    if not np.all(np.isfinite(values_ns)) or np.any(values_ns < 0):
        bad = int(np.flatnonzero(~np.isfinite(values_ns) | (values_ns < 0))[0])
        raise TraceError(source, f'value {bad} is negative or not finite; delays must be >= 0')
    if halve:
        values_ns = values_ns / 2.0
    return np.rint(values_ns).astype(np.int64)


def load_trace(path: str | Path, fmt: str, unit: str = 's') -> np.ndarray:
    """Read a delay trace file; see :func:`parse_trace` for the formats.

    Returns
    -------
    numpy.ndarray
        One-way delays [ns], int64.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8', errors='replace')
    except OSError as exc:
        raise TraceError(str(p), exc.strerror or 'cannot be read') from None
    return parse_trace(text, fmt, unit, source=str(p))

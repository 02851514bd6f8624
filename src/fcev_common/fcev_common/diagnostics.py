# SPDX-License-Identifier: Apache-2.0
"""The platform's ``/diagnostics``: one set of status builders for the nodes and the engine.

Every ``diagnostic_msgs/DiagnosticStatus`` the platform publishes (the live nodes) or
records (the offline engine's bags) is built here, as plain data (:class:`Status`), so
that both engines report the same situation with the same name, level, message and keys;
:func:`to_message` turns a status into a message of whichever message classes the caller
uses (``diagnostic_msgs.msg`` in a node, a ``rosbags`` type store in the engine). No
``rclpy`` here.

The contract (names, levels, keys) is ``docs/design.md``, "Diagnostics":

``fcev/link/<direction>`` (delay relay; offline engine), :func:`link_status`
    WARN while the relay is inactive (the emulated link cut), when no sample was
    delivered or samples were lost since the previous report, or when invalid samples
    have been dropped; OK otherwise.
``fcev/observer/<site>`` (observer node of ``<site>``; offline engine), :func:`observer_status`
    ERROR while the sliding gain times the measured delay is outside ``(0, pi/2)``; WARN
    when invalid samples have been dropped or sequence numbers were missing, or samples
    were rejected (out of range, stamped ahead) or the sender's clock stepped; OK
    otherwise.
``<site>: coupling input`` (site node), :func:`receiver_status`
    WARN when samples have been dropped (invalid, late, stamped ahead, out of range,
    foreign, at a ``seq`` jump), sequence numbers were missing, the numbering or the
    publisher restarted or the sender's clock stepped; ERROR when the samples have
    stopped (``stale``).
``<site>: link`` (site node in paced mode), :func:`link_health_status`
    As the coupling input, and ERROR while the link monitor has the link down.

Counts are totals since the start; delays are in seconds with six decimals, ``nan``
before the first sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

__all__ = [
    'ERROR',
    'LINK_KEYS',
    'OBSERVER_KEYS',
    'OK',
    'RECEIVER_COUNTERS',
    'RECEIVER_KEYS',
    'STALE',
    'WARN',
    'LinkCounts',
    'LinkHealth',
    'ObserverCounts',
    'ReceiverCounts',
    'Status',
    'coupling_input_name',
    'link_health_name',
    'link_health_status',
    'link_status',
    'observer_counts',
    'observer_status',
    'receiver_status',
    'to_message',
]

#: Levels of ``diagnostic_msgs/DiagnosticStatus``.
OK, WARN, ERROR, STALE = 0, 1, 2, 3

#: Keys of the statuses, in message order.
LINK_KEYS = (
    'received',
    'delivered',
    'lost',
    'invalid',
    'gaps',
    'late',
    'blocked',
    'delay_last_s',
    'delay_mean_s',
    'delay_p99_s',
)
OBSERVER_KEYS = (
    'compensator',
    'signals',
    'gain_per_s',
    'delay_s',
    'gain_delay_product',
    'stable',
    'samples',
    'late',
    'invalid',
    'gaps',
    'rejected',
)
_HEALTH_KEYS = ('state', 'outages', 'silent_since_s', 'down_since_s', 'last_arrival_s', 'timeout_s')


class Status(NamedTuple):
    """One diagnostic status as plain data (the fields of ``DiagnosticStatus``)."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]

    def value(self, key: str) -> str:
        """The value of ``key``."""
        for k, v in self.values:
            if k == key:
                return v
        raise KeyError(f'{self.name}: no key {key!r}; keys: {", ".join(k for k, _ in self.values)}')


class LinkCounts(NamedTuple):
    """One direction of the link at a report time (the relay's counters).

    Counts since the start [-] (``blocked``: dropped while the relay was inactive); delays
    ``arrival - stamp`` of the delivered samples [s], NaN before the first one: the last,
    the mean and the 99th percentile.
    """

    received: int
    delivered: int
    lost: int
    invalid: int
    gaps: int
    late: int
    delay_last_s: float
    delay_mean_s: float
    delay_p99_s: float
    blocked: int = 0


class ObserverCounts(NamedTuple):
    """The compensators of one receiving site at a report time.

    Attributes
    ----------
    compensator : str
        Compensator kind.
    signals : sequence of str
        The received signals it estimates.
    gain_per_s : float
        Gain in use [1/s] (0 without a gain).
    delay_s : float
        Measured delay [s], NaN before the first sample.
    stable : bool
        Whether gain times delay is inside the stable range (always true without a gain).
    samples, late, invalid, gaps : int
        Accepted samples, samples dropped as late or invalid, missing sequence numbers.
    rejected : int
        Samples dropped as out of range or stamped too far ahead, as foreign or at a
        ``seq`` jump, and sender clock steps (docs/design.md, "Hostile input on the
        coupling topics").
    """

    compensator: str
    signals: Sequence[str]
    gain_per_s: float
    delay_s: float
    stable: bool
    samples: int
    late: int
    invalid: int
    gaps: int
    rejected: int = 0


class ReceiverCounts(NamedTuple):
    """A site's receiver of one coupling topic: counts [-] and the newest sample's delay [s].

    The drops and events of :class:`fcev_common.coupling.CouplingReceiver`: stamped too
    far ahead, out of range, from a foreign publisher, dropped at a ``seq`` jump; the
    numbering or publisher taken up again (``restarts``) and sender clock steps.
    """

    received: int
    accepted: int
    invalid: int
    late: int
    gaps: int
    delay_s: float
    ahead: int = 0
    out_of_range: int = 0
    foreign: int = 0
    seq_jumps: int = 0
    restarts: int = 0
    clock_steps: int = 0


#: Keys of a receiver's status, in message order: the :class:`ReceiverCounts` fields.
RECEIVER_KEYS = ReceiverCounts._fields
#: Counters of a coupling receiver, the :class:`ReceiverCounts` fields but the delay: also
#: the names of the :class:`fcev_common.coupling.CouplingReceiver` attributes that count.
RECEIVER_COUNTERS = tuple(k for k in RECEIVER_KEYS if k != 'delay_s')


class LinkHealth(NamedTuple):
    """State of a site's link monitor (:class:`fcev_common.link_health.LinkMonitor`).

    ``topic`` is the watched topic; times on the node clock [s], timeout [s].
    """

    up: bool
    state: str
    outages: int
    silent_since_s: float
    down_since_s: float
    last_arrival_s: float
    timeout_s: float
    topic: str


def coupling_input_name(site: str) -> str:
    """Name of the status of the coupling input that ``site``'s model consumes."""
    return f'{site}: coupling input'


def link_health_name(site: str) -> str:
    """Name of the status of ``site``'s link (the remote samples and the link monitor)."""
    return f'{site}: link'


def _seconds(value: float) -> str:
    return f'{value:.6f}'


def link_status(
    direction: str, now: LinkCounts, previous: LinkCounts | None = None, active: bool = True
) -> Status:
    """Status ``fcev/link/<direction>``.

    ``previous`` are the counts of the previous report (None at the first); ``active``
    is false while the relay does not relay (a managed node before activation).
    """
    new_lost = now.lost - (previous.lost if previous is not None else 0)
    if not active:
        level, message = WARN, 'inactive: samples are not relayed'
    elif previous is not None and now.delivered == previous.delivered:
        level, message = WARN, 'no sample delivered in the last period'
    elif new_lost > 0:
        level, message = WARN, f'{new_lost} sample(s) lost in the last period'
    elif now.invalid:
        level, message = WARN, f'{now.invalid} invalid samples dropped'
    elif math.isfinite(now.delay_mean_s):
        level, message = OK, f'mean delay {now.delay_mean_s:.3f} s'
    else:
        level, message = OK, 'waiting for samples'
    values = (
        str(int(now.received)),
        str(int(now.delivered)),
        str(int(now.lost)),
        str(int(now.invalid)),
        str(int(now.gaps)),
        str(int(now.late)),
        str(int(now.blocked)),
        _seconds(now.delay_last_s),
        _seconds(now.delay_mean_s),
        _seconds(now.delay_p99_s),
    )
    return Status(level, f'fcev/link/{direction}', message, 'link', tuple(zip(LINK_KEYS, values)))


def observer_counts(
    statuses: Sequence[dict[str, Any]], signals: Sequence[str], gaps: int, withheld: int = 0
) -> ObserverCounts:
    """The counts of a site's compensators from their status dictionaries.

    ``statuses`` are the ``Compensator.status()`` of each received signal (keys
    ``compensator``, ``gain``, ``delay``, ``stable``, ``samples``, ``late``, ``invalid``;
    ``out_of_range``, ``ahead`` and ``clock_steps`` where present).
    Over the signals: gain and delay of the first (the signals share stamps and arrivals),
    stable only if all are, the fewest accepted samples and the most dropped ones.
    ``withheld`` are the samples the observer's receiver kept from the compensators as
    foreign or at a ``seq`` jump (:meth:`fcev_common.coupling.CouplingReceiver.admits`),
    added to ``rejected``.
    """
    first = statuses[0]
    return ObserverCounts(
        compensator=first['compensator'],
        signals=tuple(signals),
        gain_per_s=first['gain'],
        delay_s=first['delay'],
        stable=all(s['stable'] for s in statuses),
        samples=min(s['samples'] for s in statuses),
        late=max(s['late'] for s in statuses),
        invalid=max(s['invalid'] for s in statuses),
        gaps=gaps,
        rejected=withheld
        + max(
            s.get('out_of_range', 0) + s.get('ahead', 0) + s.get('clock_steps', 0) for s in statuses
        ),
    )


def observer_status(site: str, counts: ObserverCounts) -> Status:
    """Status ``fcev/observer/<site>`` of the compensators at a receiving site."""
    c = counts
    product = c.gain_per_s * c.delay_s if math.isfinite(c.delay_s) else math.nan
    if not c.stable:
        level = ERROR
        message = f'{c.compensator}: gain*delay {product:.3g} outside (0, pi/2)'
    elif c.invalid or c.gaps:
        level, message = WARN, f'{c.invalid} invalid samples dropped, {c.gaps} gaps'
    elif c.rejected:
        level = WARN
        message = f'{c.rejected} samples out of range or stamped ahead, or clock steps'
    elif c.compensator == 'sliding':
        level, message = OK, f'sliding, gain {c.gain_per_s:.4g} 1/s, delay {c.delay_s:.3f} s'
    else:
        level, message = OK, f'{c.compensator}, delay {c.delay_s:.3f} s'
    values = (
        c.compensator,
        ','.join(c.signals),
        f'{c.gain_per_s:.6g}',
        _seconds(c.delay_s),
        f'{product:.6g}',
        'true' if c.stable else 'false',
        str(int(c.samples)),
        str(int(c.late)),
        str(int(c.invalid)),
        str(int(c.gaps)),
        str(int(c.rejected)),
    )
    return Status(
        level, f'fcev/observer/{site}', message, 'observer', tuple(zip(OBSERVER_KEYS, values))
    )


def receiver_status(name: str, counts: ReceiverCounts, stale: bool = False) -> Status:
    """Status of a site's coupling receiver (``<site>: coupling input``)."""
    c = counts
    level, message = OK, 'ok'
    hostile = (
        ('ahead', c.ahead),
        ('out of range', c.out_of_range),
        ('foreign', c.foreign),
        ('seq jumps', c.seq_jumps),
        ('restarts', c.restarts),
        ('clock steps', c.clock_steps),
        ('late', c.late),
    )
    if c.invalid or c.gaps:
        level, message = WARN, f'{c.invalid} invalid samples dropped, {c.gaps} gaps'
    elif any(n for _, n in hostile):
        level, message = WARN, ', '.join(f'{n} {what}' for what, n in hostile if n)
    if stale:
        level, message = ERROR, 'no samples: link down'
    values = tuple(_seconds(v) if k == 'delay_s' else str(v) for k, v in zip(RECEIVER_KEYS, c))
    return Status(level, name, message, 'coupling', tuple(zip(RECEIVER_KEYS, values)))


def link_health_status(
    site: str, counts: ReceiverCounts, health: LinkHealth, extra: Sequence[tuple[str, Any]] = ()
) -> Status:
    """Status ``<site>: link``: the remote samples' receiver and the link monitor.

    ``extra`` are more ``(key, value)`` pairs of the site (safe state, overruns).
    """
    base = receiver_status(link_health_name(site), counts)
    level, message = base.level, base.message
    if not health.up:
        level = ERROR
        message = (
            f'link down: no sample on {health.topic} for more than '
            f'{health.timeout_s:g} s; safe state'
        )
    h = health
    values = (
        h.state,
        str(h.outages),
        _seconds(h.silent_since_s),
        _seconds(h.down_since_s),
        _seconds(h.last_arrival_s),
        f'{h.timeout_s:g}',
    )
    more = tuple(zip(_HEALTH_KEYS, values)) + tuple((k, str(v)) for k, v in extra)
    return base._replace(level=level, message=message, values=base.values + more)


def to_message(status: Status, status_type: Any, key_value_type: Any) -> Any:
    """``status`` as a message of the given ``DiagnosticStatus`` and ``KeyValue`` classes.

    The level is taken from the class's constants (``OK`` .. ``STALE``), which are bytes
    in ``diagnostic_msgs.msg`` and integers in a ``rosbags`` type store.
    """
    levels = (status_type.OK, status_type.WARN, status_type.ERROR, status_type.STALE)
    return status_type(
        level=levels[status.level],
        name=status.name,
        message=status.message,
        hardware_id=status.hardware_id,
        values=[key_value_type(key=k, value=v) for k, v in status.values],
    )

# SPDX-License-Identifier: Apache-2.0
"""Receiving side of a coupling topic: validity, range, stamp, seq, publisher, link health."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, make_dataclass
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from fcev_common.contract import relative, site_topics
from fcev_common.diagnostics import (
    RECEIVER_COUNTERS,
    LinkHealth,
    ReceiverCounts,
    coupling_input_name,
    link_health_name,
    link_health_status,
    receiver_status,
    to_message,
)
from fcev_common.handoff import EstimateBuffer
from fcev_common.link_health import (
    ANY_VALUE,
    MAX_SEQ_STEP,
    RANGE_MARGIN,
    REANCHOR_SAMPLES,
    STAMP_TOLERANCE_NS,
    VALUE_LIMIT,
    LinkMonitor,
    SignalRange,
    coupling_ranges,
)
from fcev_common.lockstep import time_to_ns
from fcev_common.parameters import ConfigError, Param

__all__ = [
    'ANY_VALUE',
    'MAX_SEQ_STEP',
    'PIN_CHECK_PERIOD_S',
    'RANGE_MARGIN',
    'REANCHOR_SAMPLES',
    'STAMP_TOLERANCE_NS',
    'VALUE_LIMIT',
    'WITHHELD',
    'CouplingReceiver',
    'SignalRange',
    'SiteInput',
    'coupling_ranges',
    'site_input_parameters',
    'take_queued',
]

#: Period of a site input's check of the publishers on its topics [s] (node clock).
PIN_CHECK_PERIOD_S = 0.2
#: Drops of :meth:`CouplingReceiver.accept` that only the receiver can judge (a
#: compensator knows no ``seq`` and no publisher): an observer keeps such samples from its
#: compensators, and passes the others on for the compensators to drop and count.
WITHHELD = ('foreign', 'seq_jumps')

#: The counters of a :class:`CouplingReceiver`: an ``int`` attribute, initially 0 and
#: keyword-only in the constructor, for each name of
#: :data:`fcev_common.diagnostics.RECEIVER_COUNTERS`, the one list of them.
_ReceiverCounters = make_dataclass(
    '_ReceiverCounters', [(n, int, field(default=0)) for n in RECEIVER_COUNTERS], kw_only=True
)


@dataclass
class CouplingReceiver(_ReceiverCounters):
    """Keeps the newest valid sample of a coupling topic (zero-order hold); hostile input
    cannot move it (docs/design.md, "Hostile input on the coupling topics").

    A sample is taken only if it passes, in this order (each drop is counted):

    1. ``foreign``: it comes from the pinned publisher (``publisher`` of :meth:`accept`,
       where the middleware names it; the first accepted one is pinned), and no other
       publisher is matched on the topic (:meth:`check_publishers`, from the ROS graph);
    2. ``ahead``: its stamp leads the arrival by at most ``tolerance_ns``;
    3. ``seq_jumps``: ``seq`` moves by at most :data:`MAX_SEQ_STEP` from the newest one
       (missing numbers are counted once each, ``gaps``); after a larger jump
       :data:`REANCHOR_SAMPLES` samples in a row that follow each other take the new
       numbering up (a wrap, ``restarts``); a smaller ``seq`` stamped later than every
       sample so far is a restart of the sender's numbering (``restarts``);
    4. ``invalid`` (NaN or infinite) and ``out_of_range`` (outside the field's
       :class:`SignalRange`, ``ranges``);
    5. ``late``: its stamp is newer than the newest accepted one, or its ``seq`` follows
       the newest one while its stamp is older: the sender's clock stepped back (an NTP
       correction), counted in ``clock_steps``, and the stream is re-anchored on the new
       stamps instead of dropping every sample until the clock has caught up.

    The delay of the newest sample is ``arrival - stamp`` [ns] on the receiver's clock.
    The counters (``received``, ``accepted`` and the drops and events above) are ``int``
    attributes named after :data:`fcev_common.diagnostics.RECEIVER_COUNTERS`.

    Attributes
    ----------
    fields : sequence of str
        Float fields of the message the site uses.
    ranges : sequence of SignalRange
        Accepted range of each field (default :data:`ANY_VALUE`; see
        :func:`coupling_ranges`).
    tolerance_ns : int
        How far a stamp may lead the arrival [ns] (:data:`STAMP_TOLERANCE_NS`).
    values : list of float
        Newest accepted values, initially 0 (docs/design.md, Step and exchange semantics, 5).
    dropped : str
        Counter of the newest sample's drop (``ahead``, ``seq_jumps``, ...), ``''`` if it
        was taken.
    sender_status : int
        Coupling status (``status`` field) of the newest sample (by stamp, or by ``seq``
        after a clock step) that passed checks 1 to 3, valid values or not: an e-stop is
        honoured even from a sample whose values are dropped.
    """

    name: str
    fields: Sequence[str]
    ranges: Sequence[SignalRange] = ()
    tolerance_ns: int = STAMP_TOLERANCE_NS
    values: list = field(default_factory=list)
    last_seq: int = -1
    last_stamp_ns: int = -1
    last_delay_ns: int = 0
    last_arrival_ns: int = -1
    sender_status: int = 0
    status_stamp_ns: int = -1
    publisher: Any = None
    foreign_publishers: int = 0
    dropped: str = ''
    _candidate_seq: int = -1
    _candidate_run: int = 0

    def __post_init__(self) -> None:
        if not self.values:
            self.values = [0.0] * len(self.fields)
        if not self.ranges:
            self.ranges = (ANY_VALUE,) * len(self.fields)
        if len(self.ranges) != len(self.fields):
            raise ValueError(
                f'{self.name}: ranges has {len(self.ranges)} entries; must have one per '
                f'field ({len(self.fields)}: {", ".join(self.fields)})'
            )
        if self.tolerance_ns < 0:
            raise ValueError(f'{self.name}: tolerance_ns = {self.tolerance_ns}: must be >= 0 [ns]')

    def accept(self, msg: Any, arrival_ns: int, publisher: Any = None) -> bool:
        """Take ``msg`` if it passes the checks of the class; return whether it was taken.

        ``publisher`` identifies the sample's publisher (its GID) where the middleware
        gives it; None: not known. A dropped sample's counter is named in
        :attr:`dropped` (``''`` if taken). A duplicate ``seq`` is dropped as ``late``.
        """
        self.received += 1
        self.dropped = ''
        if self.foreign_publishers or (
            publisher is not None and self.publisher is not None and publisher != self.publisher
        ):
            self.foreign += 1
            self.dropped = 'foreign'
            return False
        stamp = time_to_ns(msg.header.stamp)
        if stamp - arrival_ns > self.tolerance_ns:
            self.ahead += 1
            self.dropped = 'ahead'
            return False
        follows = self._sequence(int(msg.seq), stamp)
        if follows is None:
            self.dropped = 'seq_jumps'
            return False
        if stamp > self.status_stamp_ns or follows:
            self.sender_status = msg.status
            self.status_stamp_ns = stamp
        vals = [getattr(msg, f) for f in self.fields]
        if not all(math.isfinite(v) for v in vals):
            self.invalid += 1
            self.dropped = 'invalid'
            return False
        if not all(r.contains(v) for r, v in zip(self.ranges, vals)):
            self.out_of_range += 1
            self.dropped = 'out_of_range'
            return False
        if stamp <= self.last_stamp_ns:
            if not (follows and self.accepted):
                self.late += 1
                self.dropped = 'late'
                return False
            self.clock_steps += 1  # newer by seq, older by stamp: re-anchored
        if publisher is not None and self.publisher is None:
            self.publisher = publisher
        self.last_stamp_ns = stamp
        self.last_arrival_ns = arrival_ns
        self.last_delay_ns = arrival_ns - stamp
        self.values = vals
        self.accepted += 1
        return True

    def _sequence(self, seq: int, stamp: int) -> bool | None:
        """Check ``seq``: True if it follows the newest one, False if not newer, None if
        the sample is dropped as a jump. Counts gaps, jumps and restarts."""
        if self.last_seq < 0:
            self.last_seq = seq
            return True
        step = seq - self.last_seq
        if -MAX_SEQ_STEP <= step <= MAX_SEQ_STEP:
            self._candidate_run = 0
            if step < 0 and stamp > self.status_stamp_ns:
                self.restarts += 1  # numbered anew, stamped later: the sender restarted
                self.last_seq = seq
                return True
            if step <= 0:
                return False
            self.gaps += step - 1
            self.last_seq = seq
            return True
        if self._candidate_run and 0 < seq - self._candidate_seq <= MAX_SEQ_STEP:
            self._candidate_run += 1
        else:
            self._candidate_run = 1
        self._candidate_seq = seq
        if self._candidate_run < REANCHOR_SAMPLES:
            self.seq_jumps += 1
            return None
        self._candidate_run = 0
        self.restarts += 1
        self.last_seq = seq
        return True

    def check_publishers(self, gids: Sequence[Any]) -> bool:
        """Compare the publishers matched on the topic (their GIDs, from the ROS graph)
        with the pinned one; return whether the stream is trusted.

        The first time exactly one publisher is matched it is pinned. While any other
        publisher is matched every sample is dropped and counted as ``foreign``: the
        receiver cannot tell their samples apart, and a forged stream must not keep the
        link up (the link monitor sees no valid sample and enters the safe state). A new
        publisher alone on the topic after the pinned one has gone (the sender
        restarted) is pinned in its place (``restarts``).
        """
        ids = {bytes(g) for g in gids}
        if self.publisher not in ids and len(ids) == 1:
            if self.publisher is not None:
                self.restarts += 1
            self.publisher = next(iter(ids))
        self.foreign_publishers = len(ids - {self.publisher})
        return not self.foreign_publishers

    def counts(self) -> ReceiverCounts:
        """The counters (:data:`fcev_common.diagnostics.RECEIVER_COUNTERS`, attributes of the
        same names) and the newest sample's delay [s], for the diagnostics."""
        return ReceiverCounts(
            delay_s=self.last_delay_ns * 1e-9, **{n: getattr(self, n) for n in RECEIVER_COUNTERS}
        )

    def status(
        self, stale_after_ns: int | None = None, now_ns: int | None = None
    ) -> DiagnosticStatus:
        """Diagnostic status (:func:`fcev_common.diagnostics.receiver_status`): WARN for
        dropped samples, ERROR when stale."""
        stale = (
            stale_after_ns is not None
            and now_ns is not None
            and self.last_arrival_ns >= 0
            and now_ns - self.last_arrival_ns > stale_after_ns
        )
        return to_message(
            receiver_status(self.name, self.counts(), stale), DiagnosticStatus, KeyValue
        )


def take_queued(subscription: Any, callback: Any, limit: int) -> int:
    """Run ``callback(msg)`` on the messages queued on ``subscription`` now, at most
    ``limit`` (its QoS depth: no more can be queued); return how many. Never waits.

    A single-threaded executor takes one message per subscription per wait, so a node
    whose callbacks run late falls behind on every subscription while its step timer
    catches up in one call; taking the queue at the step hands it what has arrived. The
    executor's own take of a message taken here finds none and runs no callback.
    """
    handle = subscription.handle
    for n in range(limit):
        with handle:
            taken = handle.take_message(subscription.msg_type, subscription.raw)
        if taken is None:
            return n
        callback(taken[0])
    return limit


def site_input_parameters(site: str) -> tuple[Param, ...]:
    """Parameters of a site node's coupling input, start time and link health."""
    topics = site_topics(site)
    incoming, estimate = relative(topics.incoming), relative(topics.estimate)
    return (
        Param(
            'input_topic',
            incoming,
            f'Coupling input the model consumes: {incoming} (the '
            f"remote samples) or {estimate} (the observer's reconstruction); relative "
            'to the node namespace [-].',
        ),
        Param(
            'start_time_s',
            0.0,
            'Paced mode: time of step 0 on the node clock (on the wall '
            'clock: UNIX time, the same at both sites) [s]; 0 starts when ready.',
            low=0.0,
        ),
        Param(
            'link.timeout_s',
            0.5,
            f'Paced mode: silence on {incoming} after which '
            'the link is down and the safe state is entered [s]; must exceed the one-way '
            'delay; 0 disables (at start only).',
            low=0.0,
            high=60.0,
            dynamic=True,
        ),
        Param(
            'link.resume_s',
            0.5,
            'Paced mode: time the samples must flow again before the safe state is left [s].',
            low=0.0,
            high=60.0,
            dynamic=True,
        ),
        Param(
            'link.check_age',
            True,
            'Paced mode: count only samples no older than '
            'link.timeout_s (arrival - stamp; needs synchronised clocks) as the link being '
            'back, not the backlog retransmitted after an outage [-].',
        ),
    )


class SiteInput:
    """Coupling input of a site node: the values its model uses and the link's health.

    The model consumes ``input_topic`` (the remote samples, or the observer's estimate
    of them). The link is judged on the remote samples themselves,
    ``<site>/coupling/in`` (relative to the node namespace; on two hosts remapped to the
    other site's ``…/coupling/out``): in paced mode a
    :class:`~fcev_common.link_health.LinkMonitor` is fed their arrivals and checked at
    every step. In lock-step mode time is simulated and the link cannot fall silent, so
    there is no monitor. The monitor's timeout and resume time may change while the node
    runs (:meth:`check_link_timing`, :meth:`set_link_timing`). In paced mode the
    publishers of the watched topics are pinned every :data:`PIN_CHECK_PERIOD_S`
    (:meth:`check_publishers`). ``ranges`` are the
    accepted ranges of the fields (:func:`coupling_ranges`; default :data:`ANY_VALUE`).

    Paced mode: each step first takes the samples queued on the input and link
    subscriptions (:func:`take_queued`); on the observer's estimate it then takes the one
    stamped for it from :attr:`handoff` (:class:`fcev_common.handoff.EstimateBuffer`, fed
    every sample the receiver takes or drops as ``late`` only); docs/design.md, "Step
    hand-off in paced mode".
    """

    def __init__(
        self,
        node: Any,
        stepper: Any,
        site: str,
        msg_type: type,
        fields: Sequence[str],
        p: dict,
        profile: Any,
        upstream: str,
        ranges: Sequence[SignalRange] = (),
    ) -> None:
        self._node = node
        self._site = site
        self._link_name = link_health_name(site)
        self._lockstep = stepper.lockstep
        self.topic = p['input_topic']
        self.raw_topic = relative(site_topics(site).incoming)
        self.input = CouplingReceiver(coupling_input_name(site), fields, ranges)
        self.link = self.input
        stepper.add_input(self.topic, upstream, lag=1)
        self._stepper = stepper
        self._sub = node.create_subscription(msg_type, self.topic, self._on_input, profile)
        # paced: the subscriptions whose queue each step takes first (take_queued)
        self._queued = [(self._sub, self._on_input)]
        self._queue_depth = profile.depth
        self._t0_ns = 0
        estimate = relative(site_topics(site).estimate)
        self.handoff: EstimateBuffer | None = None
        if not self._lockstep and (
            node.resolve_topic_name(self.topic) == node.resolve_topic_name(estimate)
        ):
            self.handoff = EstimateBuffer(stepper.step_period_ns, self.input.values)
        timeout_ns = round(p['link.timeout_s'] * 1e9)
        self.monitor: LinkMonitor | None = None
        if not self._lockstep and timeout_ns > 0:
            self.monitor = LinkMonitor(
                timeout_ns, round(p['link.resume_s'] * 1e9), p['link.check_age']
            )
            if node.resolve_topic_name(self.topic) != node.resolve_topic_name(self.raw_topic):
                self.link = CouplingReceiver(self._link_name, fields, ranges)
                raw = node.create_subscription(msg_type, self.raw_topic, self._on_raw, profile)
                self._queued.append((raw, self._on_raw))
        if not self._lockstep:
            watched = [(self.input, self.topic)]
            if self.link is not self.input:
                watched.append((self.link, self.raw_topic))
            self._watched = [(rx, node.resolve_topic_name(t)) for rx, t in watched]
            node.create_timer(PIN_CHECK_PERIOD_S, self.check_publishers)

    def check_publishers(self) -> None:
        """Pin the publisher of each watched topic; another one matched makes its samples
        foreign (:meth:`CouplingReceiver.check_publishers`; the ROS graph's GIDs)."""
        for rx, topic in self._watched:
            infos = self._node.get_publishers_info_by_topic(topic)
            rx.check_publishers([bytes(i.endpoint_gid) for i in infos])

    def check_link_timing(self, timeout_s: float, resume_s: float) -> None:
        """Refuse a link timeout and resume time that the running monitor cannot take.

        Raises
        ------
        ConfigError
            There is no monitor (lock-step mode, or ``link.timeout_s`` 0 at start), the
            timeout is 0 (the monitor is switched off at start only), or, with
            ``link.check_age`` (synchronised clocks), the timeout does not exceed the
            measured one-way delay.
        """
        if self.monitor is None:
            why = (
                'lock-step mode has no link monitor (simulated time does not fall silent)'
                if self._lockstep
                else 'the link monitor is off (link.timeout_s was 0 at '
                'start); restart the node to switch it on'
            )
            raise ConfigError(f'parameters link.timeout_s, link.resume_s: {why}')
        if timeout_s <= 0.0:
            raise ConfigError(
                'parameter link.timeout_s = 0: the link monitor is switched off '
                'at start only; must be in (0, 60] while the node runs'
            )
        delay_s = self.link.last_delay_ns * 1e-9
        if self.monitor.check_age and self.link.accepted and timeout_s <= delay_s:
            raise ConfigError(
                f'parameter link.timeout_s = {timeout_s:g}: must exceed the '
                f'measured one-way delay {delay_s:.3f} s'
            )

    def set_link_timing(self, timeout_s: float, resume_s: float) -> None:
        """New timeout and resume time [s] of the monitor, from its next check."""
        self.monitor.timeout_ns = round(timeout_s * 1e9)
        self.monitor.resume_ns = round(resume_s * 1e9)

    def _now(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def _on_input(self, msg: Any) -> None:
        if self._lockstep:
            self._stepper.receive(self.topic, msg)
            return
        now = self._now()
        accepted = self.input.accept(msg, now)
        if self.handoff is not None and (accepted or self.input.dropped == 'late'):
            # keyed by stamp: a sample stamped ahead does not make the next ones late here
            values = [getattr(msg, f) for f in self.input.fields]
            self.handoff.put(time_to_ns(msg.header.stamp), values)
        if accepted and self.link is self.input and self.monitor is not None:
            self.monitor.arrived(now, self.input.last_stamp_ns)

    def _on_raw(self, msg: Any) -> None:
        now = self._now()
        if self.link.accept(msg, now):
            self.monitor.arrived(now, self.link.last_stamp_ns)

    def start(self, t0_ns: int) -> None:
        """The first step runs at ``t0_ns``: the link's silence is counted from there (and
        the hand-off's steps from the next one: no estimate is made for step 0)."""
        self._t0_ns = t0_ns
        if self.monitor is not None:
            self.monitor.start(t0_ns)

    def step(self, t_ns: int, released: dict[str, list]) -> tuple[list, bool]:
        """Values for step ``t_ns`` and whether the link state changed at this step."""
        if self._lockstep:
            for msg in released[self.topic]:
                self.input.accept(msg, t_ns)
            return self.input.values, False
        for sub, callback in self._queued:  # what has arrived, before it is judged
            take_queued(sub, callback, self._queue_depth)
        values = self.input.values
        if self.handoff is not None:
            self.handoff.take(t_ns, due=t_ns > self._t0_ns)
            values = self.handoff.values
        if self.monitor is None:
            return values, False
        before = self.monitor.state
        # the silence is judged on the clock's now; a transition is dated to the step
        return values, self.monitor.check(self._now(), t_ns) != before

    @property
    def link_up(self) -> bool:
        return self.monitor is None or self.monitor.up

    @property
    def remote_status(self) -> int:
        """Coupling status of the newest sample from the other site: from the remote samples
        themselves where the node subscribes to them, else from the consumed input (an
        observer's estimate carries the status of the newest sample it received)."""
        return self.link.sender_status

    def statuses(self, extra: Sequence[tuple[str, Any]] = ()) -> list[DiagnosticStatus]:
        """Diagnostics: the consumed input, and the link (ERROR while it is down)."""
        out = [self.input.status()]
        if self.monitor is None:
            return out
        m = self.monitor
        health = LinkHealth(
            m.up,
            str(m.state),
            m.outages,
            m.silent_since_ns * 1e-9,
            m.down_since_ns * 1e-9,
            m.last_arrival_ns * 1e-9,
            m.timeout_ns * 1e-9,
            self.raw_topic,
        )
        link = link_health_status(self._site, self.link.counts(), health, extra)
        return out + [to_message(link, DiagnosticStatus, KeyValue)]

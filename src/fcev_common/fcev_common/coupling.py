# SPDX-License-Identifier: Apache-2.0
"""Receiving side of a coupling topic: validity, sequence gaps, late samples, delay, link health."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from fcev_common.contract import relative, site_topics
from fcev_common.diagnostics import (
    LinkHealth,
    ReceiverCounts,
    coupling_input_name,
    link_health_name,
    link_health_status,
    receiver_status,
    to_message,
)
from fcev_common.link_health import LinkMonitor
from fcev_common.lockstep import time_to_ns
from fcev_common.parameters import ConfigError, Param

__all__ = ['CouplingReceiver', 'SiteInput', 'site_input_parameters']


@dataclass
class CouplingReceiver:
    """Keeps the newest valid sample of a coupling topic (zero-order hold).

    A sample with a NaN or infinite field is dropped and counted (``invalid``); one
    whose stamp is not newer than the newest accepted sample is dropped and counted
    (``late``); missing sequence numbers are counted once each (``gaps``). The delay
    of the newest sample is ``arrival - stamp`` [ns] on the receiver's clock.

    Attributes
    ----------
    fields : sequence of str
        Float fields of the message the site uses.
    values : list of float
        Newest accepted values, initially 0 (docs/design.md, Step and exchange semantics, 5).
    sender_status : int
        Coupling status (``status`` field) of the newest sample by stamp, valid or not: an
        e-stop is honoured even from a sample whose values are dropped.
    """

    name: str
    fields: Sequence[str]
    values: list = field(default_factory=list)
    received: int = 0
    accepted: int = 0
    invalid: int = 0
    late: int = 0
    gaps: int = 0
    last_seq: int = -1
    last_stamp_ns: int = -1
    last_delay_ns: int = 0
    last_arrival_ns: int = -1
    sender_status: int = 0
    status_stamp_ns: int = -1

    def __post_init__(self) -> None:
        if not self.values:
            self.values = [0.0] * len(self.fields)

    def accept(self, msg: Any, arrival_ns: int) -> bool:
        """Take ``msg`` if it is valid and newer; return whether it was taken."""
        self.received += 1
        # gaps first: a dropped invalid sample is counted as invalid, not also as a gap
        if self.last_seq >= 0 and msg.seq > self.last_seq + 1:
            self.gaps += msg.seq - self.last_seq - 1
        self.last_seq = max(self.last_seq, msg.seq)
        stamp = time_to_ns(msg.header.stamp)
        if stamp > self.status_stamp_ns:
            self.sender_status = msg.status
            self.status_stamp_ns = stamp
        vals = [getattr(msg, f) for f in self.fields]
        if not all(math.isfinite(v) for v in vals):
            self.invalid += 1
            return False
        if stamp <= self.last_stamp_ns:
            self.late += 1
            return False
        self.last_stamp_ns = stamp
        self.last_arrival_ns = arrival_ns
        self.last_delay_ns = arrival_ns - stamp
        self.values = vals
        self.accepted += 1
        return True

    def counts(self) -> ReceiverCounts:
        """The counters and the newest sample's delay [s], for the diagnostics."""
        return ReceiverCounts(
            self.received,
            self.accepted,
            self.invalid,
            self.late,
            self.gaps,
            self.last_delay_ns * 1e-9,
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
    runs (:meth:`check_link_timing`, :meth:`set_link_timing`).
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
    ) -> None:
        self._node = node
        self._site = site
        self._link_name = link_health_name(site)
        self._lockstep = stepper.lockstep
        self.topic = p['input_topic']
        self.raw_topic = relative(site_topics(site).incoming)
        self.input = CouplingReceiver(coupling_input_name(site), fields)
        self.link = self.input
        stepper.add_input(self.topic, upstream, lag=1)
        self._stepper = stepper
        node.create_subscription(msg_type, self.topic, self._on_input, profile)
        timeout_ns = round(p['link.timeout_s'] * 1e9)
        self.monitor: LinkMonitor | None = None
        if not self._lockstep and timeout_ns > 0:
            self.monitor = LinkMonitor(
                timeout_ns, round(p['link.resume_s'] * 1e9), p['link.check_age']
            )
            if node.resolve_topic_name(self.topic) != node.resolve_topic_name(self.raw_topic):
                self.link = CouplingReceiver(self._link_name, fields)
                node.create_subscription(msg_type, self.raw_topic, self._on_raw, profile)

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
        if self.input.accept(msg, now) and self.link is self.input and self.monitor is not None:
            self.monitor.arrived(now, self.input.last_stamp_ns)

    def _on_raw(self, msg: Any) -> None:
        now = self._now()
        if self.link.accept(msg, now):
            self.monitor.arrived(now, self.link.last_stamp_ns)

    def start(self, t0_ns: int) -> None:
        """The first step runs at ``t0_ns``: the link's silence is counted from there."""
        if self.monitor is not None:
            self.monitor.start(t0_ns)

    def step(self, t_ns: int, released: dict[str, list]) -> tuple[list, bool]:
        """Values for step ``t_ns`` and whether the link state changed at this step."""
        if self._lockstep:
            for msg in released[self.topic]:
                self.input.accept(msg, t_ns)
            return self.input.values, False
        if self.monitor is None:
            return self.input.values, False
        before = self.monitor.state
        # the silence is judged on the clock's now; a transition is dated to the step
        return self.input.values, self.monitor.check(self._now(), t_ns) != before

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

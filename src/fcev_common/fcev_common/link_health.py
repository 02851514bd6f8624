# SPDX-License-Identifier: Apache-2.0
"""Health of an incoming coupling stream: link up, link down, recovering.

A site on a wall clock cannot tell a slow link from a dead one by looking at the
values it holds; it can tell by the arrivals. :class:`LinkMonitor` is fed the arrival
time of every valid sample of the remote stream and asked, once per step, whether
the link is up:

* **down** when no sample has arrived for longer than ``timeout_ns`` (counted from the
  start while none has arrived yet, so a link that never comes up is detected too);
* **up** again once samples have kept arriving, no gap longer than ``timeout_ns``, for
  ``resume_ns`` (a single retransmitted burst does not end the safe state). With
  ``check_age`` the samples must also be fresh: their age ``arrival - stamp`` at most
  ``timeout_ns``. After an outage a reliable stream first delivers the backlog of
  samples sent while the link was down, in bursts, one repair round trip after
  another; they do not count as the link being back.

Detection needs no clock synchronisation: only arrival times on the receiver's own
clock are compared. The age check compares the sender's stamps with the receiver's
clock, so it needs synchronised clocks (as the observers' delay measurement does); with
``check_age`` off the resume is stamp-free too. Times are integer nanoseconds. No ROS
import: the site nodes and the tests use it alike.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['LINK_DOWN', 'LINK_UP', 'LinkMonitor']

LINK_UP = 'up'
LINK_DOWN = 'down'


@dataclass
class LinkMonitor:
    """Arrival-based link state with a timeout and a resume hold.

    Parameters
    ----------
    timeout_ns : int
        Silence after which the link is down [ns], > 0. The first sample arrives one
        one-way delay after the start, so the timeout must exceed the delay.
    resume_ns : int
        Time samples must keep arriving before a down link counts as up [ns], >= 0.
    check_age : bool
        Count only samples no older than ``timeout_ns`` as flowing.

    Attributes
    ----------
    state : str
        :data:`LINK_UP` or :data:`LINK_DOWN`.
    outages : int
        Times the link went down.
    down_since_ns : int
        Time of the check that found the link down, or its ``at_ns`` [ns] (-1 while up).
    silent_since_ns : int
        Arrival of the last sample before the current outage, or the start [ns].
    """

    timeout_ns: int
    resume_ns: int = 0
    check_age: bool = False
    state: str = LINK_UP
    outages: int = 0
    down_since_ns: int = -1
    silent_since_ns: int = -1
    last_arrival_ns: int = -1
    _start_ns: int = -1
    _flowing_since_ns: int = -1

    def __post_init__(self) -> None:
        if self.timeout_ns <= 0:
            raise ValueError(f'link timeout = {self.timeout_ns * 1e-9:g} s: must be > 0')
        if self.resume_ns < 0:
            raise ValueError(f'link resume time = {self.resume_ns * 1e-9:g} s: must be >= 0')

    def start(self, now_ns: int) -> None:
        """Start watching at ``now_ns`` (the first sample is due one delay later)."""
        self._start_ns = now_ns

    def arrived(self, arrival_ns: int, stamp_ns: int | None = None) -> None:
        """Record the arrival of a valid sample (``stamp_ns``: its sample time)."""
        stale = self.check_age and stamp_ns is not None and arrival_ns - stamp_ns > self.timeout_ns
        if stale or self.last_arrival_ns < 0 or arrival_ns - self.last_arrival_ns > self.timeout_ns:
            self._flowing_since_ns = arrival_ns
        self.last_arrival_ns = arrival_ns

    def check(self, now_ns: int, at_ns: int | None = None) -> str:
        """Link state at ``now_ns``; updates :attr:`state` and the outage counters.

        ``at_ns`` is the time recorded for a transition to down (default ``now_ns``),
        e.g. the time of the step that enters the safe state.
        """
        last = max(self.last_arrival_ns, self._start_ns)
        silent = now_ns - last > self.timeout_ns
        if self.state == LINK_UP:
            if silent:
                self.state = LINK_DOWN
                self.outages += 1
                self.down_since_ns = now_ns if at_ns is None else at_ns
                self.silent_since_ns = last
        elif (
            not silent
            and self._flowing_since_ns > self.silent_since_ns
            and self.last_arrival_ns - self._flowing_since_ns >= self.resume_ns
        ):
            self.state = LINK_UP
            self.down_since_ns = -1
        return self.state

    @property
    def up(self) -> bool:
        return self.state == LINK_UP

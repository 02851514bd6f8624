# SPDX-License-Identifier: Apache-2.0
"""Step-synchronous hand-off of the observer's estimates to a paced site.

In paced mode the observer publishes at its step ``k - 1`` the estimate for ``t_k``
(stamped ``t_k``) and the site consumes it at its step ``k``; both nodes wake at the same
instants, so when the site's step ``k`` runs the estimate for ``t_{k+1}`` may have
arrived as well. :class:`EstimateBuffer` keeps the received estimates keyed by stamp and
hands each step the one meant for it (docs/design.md, "Step hand-off in paced mode"):

* step ``k`` (time ``t_k``) takes the newest estimate stamped at or before ``t_k``, never
  one stamped later; it is *on time* when stamped within ``(t_k - dt, t_k]`` (on a
  common grid: exactly ``t_k``), else *late* (the one for ``t_k`` had not arrived);
  without any, the values held from before (initially the initial values);
* estimates stamped at or before the one taken last, and a second one of the same stamp,
  can never be chosen and are refused (``stale``, ``duplicate``);
* at most ``capacity`` estimates wait for their steps; one more evicts the one stamped
  furthest ahead (possibly itself, ``full``), so estimates stamped ahead, forged or
  not, never displace the one for the next step.

Every operation is bounded: ``put`` and ``take`` cost at most ``capacity`` comparisons
and nothing waits. Times are integer nanoseconds. No ROS import: the site nodes
(:class:`fcev_common.coupling.SiteInput`) and the tests use it alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

__all__ = ['HANDOFF_SPAN_NS', 'EstimateBuffer']

#: How far ahead of the step they are for estimates are kept waiting [ns]: four times
#: the stamp tolerance of the receivers (0.5 s), so a site whose steps run up to 1.5 s
#: behind its clock still finds the estimates for the steps it catches up.
HANDOFF_SPAN_NS = 2_000_000_000


@dataclass
class EstimateBuffer:
    """Received estimates keyed by stamp; one per step (see the module documentation).

    Attributes
    ----------
    step_ns : int
        Step of the consuming site [ns] (> 0).
    values : list of float
        The values taken at the last step (or held from before); the initial values
        until an estimate is taken.
    capacity : int
        Estimates kept waiting at most [-]; default ``HANDOFF_SPAN_NS // step_ns + 1``.
    stamp_ns : int
        Stamp of :attr:`values` [ns] (-1 before the first estimate is taken).
    on_time, late : int
        Steps counted by :meth:`take` that had their own estimate, and that had not (they
        used an older one, or the values held).
    max_lag_ns : int
        Largest ``t_k - stamp`` of the estimate a late step used [ns] (0: none late).
    stale, duplicate, full : int
        Estimates refused by :meth:`put` (see the module documentation).
    """

    step_ns: int
    values: list = field(default_factory=list)
    capacity: int = 0
    stamp_ns: int = -1
    on_time: int = 0
    late: int = 0
    max_lag_ns: int = 0
    stale: int = 0
    duplicate: int = 0
    full: int = 0
    _waiting: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.step_ns <= 0:
            raise ValueError(f'step_ns = {self.step_ns}: must be > 0 [ns]')
        if not self.capacity:
            self.capacity = HANDOFF_SPAN_NS // self.step_ns + 1
        if self.capacity < 1:
            raise ValueError(f'capacity = {self.capacity}: must be an integer >= 1 [-]')
        self.values = list(self.values)

    @property
    def waiting(self) -> int:
        """Estimates received for steps not taken yet [-]."""
        return len(self._waiting)

    def put(self, stamp_ns: int, values: Sequence[float]) -> str:
        """Keep the estimate stamped ``stamp_ns`` for its step; return ``''`` when kept,
        else the counter it was refused in (``stale``, ``duplicate``, ``full``)."""
        waiting = self._waiting
        if stamp_ns <= self.stamp_ns:
            self.stale += 1
            return 'stale'
        if stamp_ns in waiting:
            self.duplicate += 1
            return 'duplicate'
        waiting[stamp_ns] = list(values)
        if len(waiting) <= self.capacity:
            return ''
        furthest = max(waiting)
        del waiting[furthest]
        self.full += 1
        return 'full' if furthest == stamp_ns else ''

    def take(self, t_ns: int, due: bool = True) -> bool:
        """Values for the step at ``t_ns`` (then in :attr:`values`); whether they are its
        own estimate. Estimates stamped up to ``t_ns`` are used up. ``due``: the step
        is counted (False for a step no estimate is made for, step 0)."""
        waiting = self._waiting
        ready = [s for s in waiting if s <= t_ns]
        if ready:
            newest = max(ready)
            self.values = waiting[newest]
            self.stamp_ns = newest
            for s in ready:
                del waiting[s]
        own = self.stamp_ns >= 0 and self.stamp_ns > t_ns - self.step_ns
        if due:
            if own:
                self.on_time += 1
            else:
                self.late += 1
                if self.stamp_ns >= 0:
                    self.max_lag_ns = max(self.max_lag_ns, t_ns - self.stamp_ns)
        return own

# SPDX-License-Identifier: Apache-2.0
"""E-stop of a site: the latch, the reasons for the safe state, the coupling status sent.

Each site has a latched e-stop input (``~/estop``, ``~/estop/engage``,
``~/estop/reset``: :data:`fcev_common.contract.ESTOP_TOPIC` and its neighbours).
:class:`EStopLatch` is the latch: a request engages it, and only an explicit reset
releases it, never a plain ``false`` on the topic; the reset is refused while the link
to the other site is down, since the other site could not learn of it.

:class:`SafetySupervisor` decides once per step whether the site runs normally or in its
safe state, and which coupling status its sample carries. The site is in its safe state
while any of these reasons holds (:data:`REASONS`):

``estop``
    its own e-stop is latched;
``remote_estop``
    the newest sample from the other site says ``estop``;
``link_down``
    the link monitor finds the remote stream silent (:mod:`fcev_common.link_health`);
``inactive``
    the node was deactivated (:mod:`fcev_common.managed`).

The status is ``estop`` while the own latch is engaged, ``safe_state`` for any other
reason, else ``running`` (:data:`fcev_common.contract.COUPLING_STATUS`). A site held by
the other's e-stop reports ``safe_state``, not ``estop``: otherwise the two sites would
hold each other after the first one is reset. The remote site therefore enters its safe
state at its first step after the first ``estop`` sample arrives, one one-way delay plus
at most two steps after the engage (the sample leaves at the sender's next step).

Times are integer nanoseconds on the node clock. No ROS import.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fcev_common.contract import COUPLING_STATUS

__all__ = [
    'REASONS',
    'STATUS_ESTOP',
    'STATUS_RUNNING',
    'STATUS_SAFE_STATE',
    'EStopLatch',
    'SafetySupervisor',
    'status_name',
]

#: Coupling status codes (the ``STATUS_*`` constants of the coupling messages).
STATUS_RUNNING = COUPLING_STATUS.index('running')
STATUS_SAFE_STATE = COUPLING_STATUS.index('safe_state')
STATUS_ESTOP = COUPLING_STATUS.index('estop')
#: Reasons for the safe state, in the order they are reported.
REASONS: tuple[str, ...] = ('estop', 'remote_estop', 'link_down', 'inactive')


def status_name(code: int) -> str:
    """Name of a coupling status code; ``unknown(<code>)`` for a code outside the contract."""
    return COUPLING_STATUS[code] if 0 <= code < len(COUPLING_STATUS) else f'unknown({code})'


@dataclass
class EStopLatch:
    """A latched e-stop: engaged by a request, released only by a reset.

    Attributes
    ----------
    engaged : bool
        The e-stop is latched.
    engaged_ns : int
        Time of the request that latched it [ns] (-1 before the first).
    source : str
        What latched it (``topic``, ``service``).
    engagements : int
        Times it was latched.
    released_ns : int
        Time of the last reset that released it [ns] (-1 before the first).
    """

    engaged: bool = False
    engaged_ns: int = -1
    source: str = ''
    engagements: int = 0
    released_ns: int = -1

    def engage(self, now_ns: int, source: str) -> bool:
        """Latch at ``now_ns``; return whether it was released before (a new engagement).

        A request while engaged changes nothing: the time and source of the first stay.
        """
        if self.engaged:
            return False
        self.engaged = True
        self.engaged_ns = now_ns
        self.source = source
        self.engagements += 1
        return True

    def on_input(self, value: bool, now_ns: int, source: str = 'topic') -> bool:
        """A value on the e-stop topic: ``True`` latches, ``False`` is ignored (only a
        reset releases). Return whether it latched now."""
        return self.engage(now_ns, source) if value else False

    def reset(self, now_ns: int, link_up: bool) -> tuple[bool, str]:
        """Release the latch unless the link is down; ``(released or was not engaged,
        message)``."""
        if not self.engaged:
            return True, 'e-stop was not engaged'
        if not link_up:
            return False, (
                'reset refused: the link to the other site is down, so it could '
                'not learn of the reset; reset once the link is up again'
            )
        self.engaged = False
        self.released_ns = now_ns
        return True, 'e-stop released'


@dataclass
class SafetySupervisor:
    """Whether a site runs in its safe state, why, and the coupling status it sends.

    Parameters
    ----------
    latch : EStopLatch
        The site's own e-stop.

    Attributes
    ----------
    safe : bool
        The site is in its safe state (after the last :meth:`update`).
    reasons : tuple of str
        The reasons that hold, a subset of :data:`REASONS` in its order.
    safe_since_ns : int
        Step time of the last entry into the safe state [ns] (-1 before the first).
    remote_status : int
        Status of the newest sample from the other site.
    """

    latch: EStopLatch = field(default_factory=EStopLatch)
    safe: bool = False
    reasons: tuple[str, ...] = ()
    safe_since_ns: int = -1
    remote_status: int = STATUS_RUNNING
    entries: int = 0

    def update(self, t_ns: int, *, link_up: bool, remote_status: int, active: bool) -> bool:
        """Judge step ``t_ns``; return whether the safe state was entered or left."""
        self.remote_status = remote_status
        held = {
            'estop': self.latch.engaged,
            'remote_estop': remote_status == STATUS_ESTOP,
            'link_down': not link_up,
            'inactive': not active,
        }
        self.reasons = tuple(r for r in REASONS if held[r])
        safe = bool(self.reasons)
        changed = safe != self.safe
        if changed and safe:
            self.safe_since_ns = t_ns
            self.entries += 1
        self.safe = safe
        return changed

    @property
    def status(self) -> int:
        """Coupling status of the site's samples (see the module documentation)."""
        if self.latch.engaged:
            return STATUS_ESTOP
        return STATUS_SAFE_STATE if self.safe else STATUS_RUNNING

# SPDX-License-Identifier: Apache-2.0
"""QoS profiles of the FCEV platform, named once.

Coupling topics cross sites. They are RELIABLE with a KEEP_LAST history deep enough to
hold several seconds of 100 Hz samples, and TRANSIENT_LOCAL so that a receiver that
matches late (discovery across an Internet link takes seconds) still gets the samples
published before it matched; in lock-step runs nothing may be lost. Over a real
Internet link RELIABLE turns a lost packet into a retransmission, i.e. extra delay the
receiver measures from the stamps; choose ``COUPLING_BEST_EFFORT`` (parameter
``coupling_reliability: best_effort``) to get loss plus zero-order hold instead, which
is the study's semantics of a lost sample.

State topics stay inside a site: RELIABLE, VOLATILE, KEEP_LAST 1000 (10 s at 100 Hz: a
reliable writer overwrites samples a reader has not acknowledged yet once its history
is full, so the depth is what a recorder may fall behind, e.g. while a burst of
retransmitted coupling samples comes in after an outage, without losing a message).
The lock-step protocol topic is RELIABLE, TRANSIENT_LOCAL and deep, so that no step
report is ever missed.

Every profile keeps the last ``depth`` samples; :func:`keep_last` builds them, so that
each profile states only what sets it apart.
"""

from __future__ import annotations

from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

__all__ = ['COUPLING', 'COUPLING_BEST_EFFORT', 'STATE', 'STEP', 'coupling_profile', 'keep_last']

RELIABLE = QoSReliabilityPolicy.RELIABLE
BEST_EFFORT = QoSReliabilityPolicy.BEST_EFFORT
TRANSIENT_LOCAL = QoSDurabilityPolicy.TRANSIENT_LOCAL
VOLATILE = QoSDurabilityPolicy.VOLATILE


def keep_last(
    depth: int, reliability: QoSReliabilityPolicy, durability: QoSDurabilityPolicy
) -> QoSProfile:
    """A KEEP_LAST profile of ``depth`` samples with the given reliability and durability."""
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
    )


COUPLING = keep_last(1000, RELIABLE, TRANSIENT_LOCAL)
COUPLING_BEST_EFFORT = keep_last(100, BEST_EFFORT, VOLATILE)
STATE = keep_last(1000, RELIABLE, VOLATILE)
STEP = keep_last(1000, RELIABLE, TRANSIENT_LOCAL)
#: Accepted run-time parameter changes: a log that a recorder or tool joining late still gets.
PARAMETER_CHANGES = keep_last(1000, RELIABLE, TRANSIENT_LOCAL)


def coupling_profile(reliability: str) -> QoSProfile:
    """Coupling QoS for ``reliability`` in {"reliable", "best_effort"}."""
    if reliability == 'reliable':
        return COUPLING
    if reliability == 'best_effort':
        return COUPLING_BEST_EFFORT
    raise ValueError(
        f'coupling_reliability = {reliability!r}: must be one of "reliable", "best_effort"'
    )

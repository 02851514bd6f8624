# SPDX-License-Identifier: Apache-2.0
"""Site 1 coupling samples and diagnostic values for the coupling receiver's tests.

Loaded by ``conftest.py``, by path, as the module ``coupling_samples`` (the suite runs
with ``--import-mode=importlib``, so this directory is not on ``sys.path``).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus

from fcev_common.lockstep import ns_to_time
from fcev_msgs.msg import Site1Coupling

MS = 1_000_000
S = 1_000_000_000
#: The float fields of the site 1 coupling message a site 2 receiver takes.
FIELDS = ('torque_demand', 'source_power')


def sample(seq: int, stamp_ns: int, torque: float = 1.0, power: float = 2.0) -> Site1Coupling:
    """A site 1 coupling sample numbered ``seq``, stamped ``stamp_ns`` [ns]."""
    msg = Site1Coupling(seq=seq, torque_demand=torque, source_power=power)
    msg.header.stamp = ns_to_time(stamp_ns)
    return msg


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """The key-value pairs of a diagnostic status."""
    return {kv.key: kv.value for kv in status.values}

"""Receiving side of a coupling topic: validity, sequence gaps, late samples, delay."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from fcev_common.lockstep import time_to_ns

__all__ = ['CouplingReceiver']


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
        Newest accepted values, initially 0 (SPEC: received values start at 0).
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
        vals = [getattr(msg, f) for f in self.fields]
        if not all(math.isfinite(v) for v in vals):
            self.invalid += 1
            return False
        stamp = time_to_ns(msg.header.stamp)
        if stamp <= self.last_stamp_ns:
            self.late += 1
            return False
        self.last_stamp_ns = stamp
        self.last_arrival_ns = arrival_ns
        self.last_delay_ns = arrival_ns - stamp
        self.values = vals
        self.accepted += 1
        return True

    def status(self, stale_after_ns: int | None = None, now_ns: int | None = None
               ) -> DiagnosticStatus:
        """Diagnostic status: WARN for dropped samples, ERROR when stale."""
        level, message = DiagnosticStatus.OK, 'ok'
        if self.invalid or self.gaps:
            level = DiagnosticStatus.WARN
            message = f'{self.invalid} invalid samples dropped, {self.gaps} gaps'
        if (stale_after_ns is not None and now_ns is not None and self.last_arrival_ns >= 0
                and now_ns - self.last_arrival_ns > stale_after_ns):
            level, message = DiagnosticStatus.ERROR, 'no samples: link down'
        return DiagnosticStatus(level=level, name=self.name, hardware_id='coupling',
                                message=message, values=[
                                    KeyValue(key=k, value=str(v)) for k, v in (
                                        ('received', self.received), ('accepted', self.accepted),
                                        ('invalid', self.invalid), ('late', self.late),
                                        ('gaps', self.gaps),
                                        ('delay_s', f'{self.last_delay_ns * 1e-9:.6f}'))])

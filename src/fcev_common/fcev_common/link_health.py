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

What a genuine stream can carry is here too: how far a stamp may lead the receiving
clock, how far ``seq`` may move, and each coupling signal's physical range
(:func:`coupling_ranges`), for the receivers of both engines.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = [
    'ANY_VALUE',
    'LINK_DOWN',
    'LINK_UP',
    'MAX_SEQ_STEP',
    'RANGE_MARGIN',
    'REANCHOR_SAMPLES',
    'STAMP_TOLERANCE_NS',
    'VALUE_LIMIT',
    'LinkMonitor',
    'SignalRange',
    'coupling_ranges',
]

LINK_UP = 'up'
LINK_DOWN = 'down'

# What a genuine stream can carry (docs/design.md, "Hostile input on the coupling
# topics"): the receivers of the site nodes (fcev_common.coupling.CouplingReceiver) and
# the compensators (fcev_observer.compensators) of both engines drop what is outside.
#: How far a sample's stamp may lead the receiving clock [ns]: clock offset between the
#: sites plus the lead of an estimate (stamped for the next step). A sample stamped
#: further ahead is dropped and counted (``ahead``): it would hold off every genuine one.
STAMP_TOLERANCE_NS = 500_000_000
#: Largest forward step of ``seq`` between two accepted samples of one stream [-]
#: (100 000 steps: 1000 s without a sample at 10 ms). A larger step, or a step back by more,
#: is a jump: the sample is dropped and counted (``seq_jumps``); the numbering is taken
#: up again at :data:`REANCHOR_SAMPLES` samples in a row that follow each other.
MAX_SEQ_STEP = 100_000
#: Samples in a row, each following the previous one, that re-anchor a jumped numbering.
REANCHOR_SAMPLES = 2
#: Largest magnitude of a coupling value where no range is configured [signal unit]: far
#: beyond any signal of the car (powers are below 1e6 W), far below overflow.
VALUE_LIMIT = 1e9
#: Factor between a signal's physical envelope and its accepted range [-]. The range also
#: clamps the compensators' estimates, which overshoot the envelope: the sliding observer
#: of the paper experiment at 500 ms and lambda 1.5 1/s (lambda t_d = 0.75) estimates a
#: torque demand of 2.9 times the peak drive torque, the extrapolation over 50 samples
#: at 400 ms a source power of 1.8 times the motors' peak. Four times the envelope leaves
#: every shipped experiment unclamped (numbers unchanged) and still drops huge values.
RANGE_MARGIN = 4.0


class SignalRange(NamedTuple):
    """Accepted values of one coupling signal, ``low <= x <= high`` [signal unit]."""

    low: float
    high: float

    def contains(self, value: float) -> bool:
        """Whether ``value`` is finite and inside the range."""
        return self.low <= value <= self.high


#: The range of a signal without a configured one.
ANY_VALUE = SignalRange(-VALUE_LIMIT, VALUE_LIMIT)


def coupling_ranges(site: str, params: Any) -> dict[str, SignalRange]:
    """Physical range of each coupling signal ``site`` receives, from its own parameters.

    Each bound is :data:`RANGE_MARGIN` times the car's envelope as the receiving site's
    parameters give it (a pure function of them):

    * at ``site1`` (``params``: ``Site1Params``, the driver's vehicle and motor data):
      ``|vehicle_speed| <= r w_max / i`` [m/s] (motor top speed at the wheels) and
      ``|power_request| <= n P_peak / eta_t`` [W] (all motors at peak power);
    * at ``site2`` (``params``: ``Site2Params``): ``torque_demand`` from
      ``-(F_friction r / i + n P_peak / w_base)`` to ``n P_peak / w_base`` [N m] (friction
      brakes plus regeneration; peak drive torque) and ``|source_power| <= n P_peak /
      eta_min`` [W] (the motors' peak electrical power).

    Raises
    ------
    ValueError
        ``site`` is not ``site1`` or ``site2``.
    """
    m = RANGE_MARGIN
    if site == 'site1':
        d = params.driver
        speed = d.motor_max_speed_rad_s * d.tyre_radius_m / d.transmission_ratio
        power = d.n_motors * d.motor_peak_power_w / d.transmission_efficiency
        return {
            'vehicle_speed': SignalRange(-m * speed, m * speed),
            'power_request': SignalRange(-m * power, m * power),
        }
    if site == 'site2':
        motor, v = params.motor, params.vehicle
        drive = motor.n_motors * motor.peak_power_w / motor.base_speed_rad_s
        brake = params.brake.friction_max_force_n * v.tyre_radius_m / v.transmission_ratio
        power = motor.n_motors * motor.peak_power_w / motor.efficiency_min
        return {
            'torque_demand': SignalRange(-m * (brake + drive), m * drive),
            'source_power': SignalRange(-m * power, m * power),
        }
    raise ValueError(f"site = {site!r}: must be 'site1' or 'site2' [-]")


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

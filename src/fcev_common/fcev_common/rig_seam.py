# SPDX-License-Identifier: Apache-2.0
"""The rig seam: a site component as a bench, its topics and the checks of its measurements.

A component that a lab may own as hardware is ``model`` (in-process, the default) or
``rig`` (an external process: a test stand or the ``fcev_rig`` emulator) per site. The
site publishes the component's command every step and consumes the rig's measurement
through a :class:`MeasurementGate`, which checks each measurement (finite, within the
component's plausibility ranges, stamp within ``[t_k - max_age, t_k]``; one stamped up
to ``max_age`` after ``t_k`` waits for its step), counts and drops the rejected ones,
holds the newest accepted one and declares the rig down after ``timeout`` without an
accepted measurement, whereupon the site enters its safe state as for a silent link.
The contract is ``docs/design.md``, "Rig seam". No ``rclpy`` here.

Components (:data:`COMPONENTS`)
    ``fuel_cell`` (site 1): command ``/site1/fuel_cell/command``
    (``fcev_msgs/msg/FuelCellCommand``: power set-point [W]), measurement
    ``/site1/fuel_cell/state`` (``fcev_msgs/msg/FuelCellState``, the site's state topic).
    ``battery`` (site 1, the pack on a battery cycler): command ``/site1/battery/command``
    (``fcev_msgs/msg/BatteryCommand``: terminal power set-point [W, + discharging]),
    measurement ``/site1/battery/state`` (``sensor_msgs/msg/BatteryState``, the site's
    state topic); the gate takes ``voltage`` [V], ``current`` [A, < 0 discharging: the
    message's sign], ``percentage`` (the SOC in [0, 1]) and ``temperature`` [deg C].
    ``motor`` (site 2, the in-wheel e-motors on a dynamometer): command
    ``/site2/motor/command`` (``fcev_msgs/msg/MotorCommand``: torque set-point per motor
    [N*m], dynamometer speed [rad/s]), measurement ``/site2/motor/measurement``
    (``fcev_msgs/msg/MotorMeasurement``: torque and speed per motor, electrical power);
    the gate takes the total torque, the mean speed and the power. The site still
    publishes its motor state topic, from the measured values.
    ``road_load`` (site 2, the road load and the car's inertia on a chassis dynamometer):
    command ``/site2/road_load/command`` (``fcev_msgs/msg/RoadLoadCommand``: wheel torque
    [N*m]), measurement ``/site2/road_load/measurement`` (``geometry_msgs/msg/TwistStamped``:
    ``twist.linear.x`` the vehicle speed [m/s]); the site's vehicle takes the measured speed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from fcev_common.contract import STATES
from fcev_common.diagnostics import ERROR, OK, WARN, Status

__all__ = [
    'COMPONENTS',
    'SOURCES',
    'MeasurementGate',
    'RigComponent',
    'rig_status_name',
]

#: Where a component's values come from: the in-process model or a rig process.
SOURCES: tuple[str, ...] = ('model', 'rig')


class RigComponent(NamedTuple):
    """One component that may be a rig.

    Attributes
    ----------
    name : str
        Component name (``fuel_cell``), the prefix of its site parameters.
    title : str
        What it is, for parameter descriptions and logs (``fuel cell system``).
    site : str
        Site that owns it.
    command_topic, state_topic : str
        Absolute topic names in the root namespace.
    command_type, state_type : str
        Message types as named in bags (``fcev_msgs/msg/FuelCellCommand``).
    fields : tuple of str
        Measured fields, in the order of the gate's values.
    units : tuple of str
        Unit of each field.
    ranges : tuple of (float, float)
        Plausibility range of each field (inclusive); a measurement outside is dropped.
        The lower bounds leave room for sensor noise around zero.
    """

    name: str
    title: str
    site: str
    command_topic: str
    state_topic: str
    command_type: str
    state_type: str
    fields: tuple[str, ...]
    units: tuple[str, ...]
    ranges: tuple[tuple[float, float], ...]


#: The components that may be rigs, by name.
COMPONENTS: dict[str, RigComponent] = {
    'fuel_cell': RigComponent(
        name='fuel_cell',
        title='fuel cell system',
        site='site1',
        command_topic='/site1/fuel_cell/command',
        state_topic=STATES.fuel_cell,
        command_type='fcev_msgs/msg/FuelCellCommand',
        state_type='fcev_msgs/msg/FuelCellState',
        fields=('stack_voltage', 'current', 'power', 'h2_mass_flow', 'h2_consumed', 'efficiency'),
        units=('V', 'A', 'W', 'kg/s', 'kg', '-'),
        ranges=(
            (-10.0, 2000.0),
            (-100.0, 1.0e4),
            (-1.0e4, 1.0e6),
            (-1.0e-3, 1.0),
            (-1.0e-3, 1.0e4),
            (-0.5, 1.5),
        ),
    ),
    'battery': RigComponent(
        name='battery',
        title='battery pack',
        site='site1',
        command_topic='/site1/battery/command',
        state_topic=STATES.battery,
        command_type='fcev_msgs/msg/BatteryCommand',
        state_type='sensor_msgs/msg/BatteryState',
        fields=('voltage', 'current', 'percentage', 'temperature'),
        units=('V', 'A', '-', 'degC'),
        ranges=((-10.0, 2000.0), (-1.0e5, 1.0e5), (-0.05, 1.05), (-60.0, 200.0)),
    ),
    'motor': RigComponent(
        name='motor',
        title='in-wheel e-motors',
        site='site2',
        command_topic='/site2/motor/command',
        state_topic='/site2/motor/measurement',
        command_type='fcev_msgs/msg/MotorCommand',
        state_type='fcev_msgs/msg/MotorMeasurement',
        fields=('torque', 'speed', 'electrical_power'),
        units=('N*m', 'rad/s', 'W'),
        ranges=((-1.0e5, 1.0e5), (-10.0, 1.0e4), (-1.0e7, 1.0e7)),
    ),
    'road_load': RigComponent(
        name='road_load',
        title='chassis dynamometer (road load)',
        site='site2',
        command_topic='/site2/road_load/command',
        state_topic='/site2/road_load/measurement',
        command_type='fcev_msgs/msg/RoadLoadCommand',
        state_type='geometry_msgs/msg/TwistStamped',
        fields=('speed',),
        units=('m/s',),
        ranges=((-1.0, 100.0),),
    ),
}


def rig_status_name(site: str, component: str) -> str:
    """Name of the rig's status on ``/diagnostics``: ``site1: rig fuel_cell``."""
    return f'{site}: rig {component}'


class MeasurementGate:
    """Checks, counts, holds and times out the measurements of one rig component.

    Parameters
    ----------
    component : RigComponent
        The component (fields and ranges).
    max_age_ns : int
        Oldest usable measurement: stamp ``>= t_k - max_age_ns`` [ns], > 0.
    timeout_ns : int
        Rig down after this long without an accepted measurement [ns], >= ``max_age_ns``.

    Attributes
    ----------
    values : list of float
        Values the site uses at this step (the newest accepted measurement; zeros before
        the first one and while the rig is down).
    received, accepted, nonfinite, out_of_range, stale : int
        Counts since the start.
    """

    def __init__(self, component: RigComponent, max_age_ns: int, timeout_ns: int) -> None:
        if max_age_ns <= 0:
            raise ValueError(f'rig.max_age_s = {max_age_ns * 1e-9:g}: must be > 0 [s]')
        if timeout_ns < max_age_ns:
            raise ValueError(
                f'rig.timeout_s = {timeout_ns * 1e-9:g}: must be in '
                f'[rig.max_age_s = {max_age_ns * 1e-9:g}, inf) [s]'
            )
        self.component = component
        self.max_age_ns = int(max_age_ns)
        self.timeout_ns = int(timeout_ns)
        self._zero = [0.0] * len(component.fields)
        self._held = list(self._zero)
        self.values = list(self._zero)
        self.received = self.accepted = self.nonfinite = self.out_of_range = self.stale = 0
        self._t0_ns: int | None = None
        self._last_stamp_ns: int | None = None
        self._now_ns: int | None = None
        self._early: list[tuple[int, Sequence[float]]] = []
        self.down = False
        self.outages = 0

    @property
    def dropped(self) -> int:
        """Measurements rejected so far."""
        return self.nonfinite + self.out_of_range + self.stale

    def _check_values(self, values: Sequence[float]) -> str:
        if not all(math.isfinite(v) for v in values):
            return 'nonfinite'
        if not all(lo <= v <= hi for v, (lo, hi) in zip(values, self.component.ranges)):
            return 'out_of_range'
        return ''

    def _check_time(self, stamp_ns: int, t_ns: int) -> str:
        """'' (usable now), 'early' (stamped after t_k: for a later step) or 'stale'."""
        if stamp_ns > t_ns:
            # paced: a bench on its own clock may sample between t_k and the moment step k
            # runs; such a sample waits for its step, one far ahead is a clock fault
            return 'stale' if stamp_ns - t_ns > self.max_age_ns else 'early'
        if t_ns - stamp_ns > self.max_age_ns:
            return 'stale'
        if self._last_stamp_ns is not None and stamp_ns <= self._last_stamp_ns:
            return 'stale'  # not newer than the one held
        return ''

    def step(self, t_ns: int, samples: Iterable[tuple[int, Sequence[float]]]) -> bool:
        """Take the measurements released to the step at ``t_ns``; return whether the rig
        went down or came back at this step.

        Each sample is ``(stamp_ns, values)`` with the values in the order of
        ``component.fields``. The newest sample that passes the checks is held; every
        rejected one is counted by its reason. Samples taken before the run (older than
        ``max_age`` at the first step: a bench that published before the site started)
        are ignored.
        """
        if self._t0_ns is None:
            self._t0_ns = t_ns
        self._now_ns = t_ns
        candidates, self._early = self._early, []
        for stamp_ns, values in samples:
            if stamp_ns < self._t0_ns - self.max_age_ns:
                continue  # sampled before the run: a bench's backlog, not part of it
            self.received += 1
            reason = self._check_values(values)
            if reason:
                setattr(self, reason, getattr(self, reason) + 1)
            else:
                candidates.append((stamp_ns, values))
        for stamp_ns, values in sorted(candidates, key=lambda s: s[0]):
            reason = self._check_time(stamp_ns, t_ns)
            if reason == 'early':
                self._early.append((stamp_ns, values))
                continue
            if reason:
                self.stale += 1
                continue
            self.accepted += 1
            self._last_stamp_ns = stamp_ns
            self._held = [float(v) for v in values]
        reference = self._t0_ns if self._last_stamp_ns is None else self._last_stamp_ns
        down = t_ns - reference >= self.timeout_ns
        changed = down != self.down
        if changed and down:
            self.outages += 1
        self.down = down
        self.values = list(self._zero) if down or self._last_stamp_ns is None else self._held
        return changed

    def age_s(self) -> float:
        """Age of the held measurement at the last step [s] (``nan`` before the first)."""
        if self._last_stamp_ns is None or self._now_ns is None:
            return math.nan
        return (self._now_ns - self._last_stamp_ns) * 1e-9

    def status(self, site: str) -> Status:
        """The rig's status for ``/diagnostics``: ERROR while down, WARN once measurements
        were dropped, else OK."""
        if self.down:
            level = ERROR
            message = f'rig down: no valid measurement for {self.timeout_ns * 1e-9:g} s'
        elif self.dropped:
            level, message = WARN, f'{self.dropped} measurements dropped'
        else:
            level, message = OK, 'measurements flowing'
        values = (
            ('source', 'rig'),
            ('received', str(self.received)),
            ('accepted', str(self.accepted)),
            ('nonfinite', str(self.nonfinite)),
            ('out_of_range', str(self.out_of_range)),
            ('stale', str(self.stale)),
            ('age_s', f'{self.age_s():.6f}'),
            ('timeout_s', f'{self.timeout_ns * 1e-9:g}'),
            ('max_age_s', f'{self.max_age_ns * 1e-9:g}'),
            ('state', 'down' if self.down else 'up'),
            ('outages', str(self.outages)),
        )
        name = rig_status_name(site, self.component.name)
        return Status(level, name, message, site, values)

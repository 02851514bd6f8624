# SPDX-License-Identifier: Apache-2.0
"""The bag of one run of an engine result: every topic of ``docs/design.md``, "Bag layout".

The fixed-layout topics are serialized in bulk (:class:`fcev_bringup.bagwriter.FixedLayout`)
and written chunk by chunk (:class:`fcev_bringup.bagwriter.BagWriter`); ``/diagnostics``
is serialized message by message.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fcev_common.codec import encode_diagnostic_array
from fcev_common.contract import (
    BAG_TOPICS,
    DIAGNOSTICS_TOPIC,
    DIRECTION_NAMES,
    DIRECTIONS,
    LINK_STATISTICS_TOPIC,
    OBSERVER_STATUS_TYPE,
    STATES,
    site_topics,
)
from fcev_common.diagnostics import (
    LinkCounts,
    ObserverCounts,
    Status,
    link_status,
    observer_status,
)
from fcev_common.estop import STATUS_RUNNING
from fcev_observer.link_statistics import DELAY_KEYS, link_statistics
from fcev_observer.stability import STABLE_PRODUCT_MAX
from fcev_rig.battery import battery_measurement_fields
from fcev_site1.site import SITE1_OUTPUTS, battery_state_fields
from fcev_site2.site import SITE2_OUTPUTS

from ..bagwriter import BagWriter, FixedLayout, fcev_typestore
from .loop import (
    CS_DELAY,
    CS_GAIN,
    CS_INVALID,
    CS_LATE,
    CS_SAMPLES,
)

if TYPE_CHECKING:
    from ..experiment import RunConfig
    from .simulate import EngineResult

__all__ = ['BAG_TOPICS', 'diagnostic_statuses', 'write_bag']

# BAG_TOPICS (fcev_common.contract) is the bag layout; this module writes every topic of it
# that the offline engine has data for.


_BATTERY_CONSTANTS = {
    'present': True,
    'location': 'site1',
}


class _Layouts:
    """Type store and fixed CDR layouts, built once per process (on the first bag)."""

    _instance: _Layouts | None = None

    def __init__(self) -> None:
        self.typestore = fcev_typestore()
        ts = self.typestore
        # the coupling samples of each direction (contract order)
        self.coupling = tuple(FixedLayout(ts, d.message_type) for d in DIRECTIONS)
        self.fuel_cell = FixedLayout(ts, 'fcev_msgs/msg/FuelCellState')
        self.battery = FixedLayout(ts, 'sensor_msgs/msg/BatteryState', _BATTERY_CONSTANTS)
        self.battery_power = FixedLayout(ts, 'fcev_msgs/msg/BatteryPower')
        self.driver = FixedLayout(ts, 'fcev_msgs/msg/DriverState')
        self.motor = FixedLayout(ts, 'fcev_msgs/msg/MotorState')
        self.vehicle = FixedLayout(ts, 'fcev_msgs/msg/VehicleState')
        # both direction names have 14 characters: one layout serves both (patched per row)
        self.link = FixedLayout(
            ts, 'fcev_msgs/msg/LinkStatistics', {'direction': DIRECTION_NAMES[0]}
        )
        self._observer_status: dict[tuple[str, str], FixedLayout] = {}

    @classmethod
    def get(cls) -> _Layouts:
        if cls._instance is None:
            cls._instance = cls()
        return cls._instance

    def observer_status(self, compensator: str, signal: str) -> FixedLayout:
        """Layout of ``fcev_msgs/ObserverStatus`` for one compensator kind and signal
        (both strings constant per layout)."""
        key = (compensator, signal)
        if key not in self._observer_status:
            self._observer_status[key] = FixedLayout(
                self.typestore, OBSERVER_STATUS_TYPE, {'compensator': compensator, 'signal': signal}
            )
        return self._observer_status[key]


def _coupling_in(
    layout: Any,
    fields: Sequence[str],
    stamps_every: int,
    dt_ns: int,
    values: np.ndarray,
    arrival: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Relayed samples whose stamps fall on the recording grid, at their arrival.

    ``values`` holds the sent samples ``(n_steps, len(fields))``. Samples lost or arriving
    after the last step (the end of the run) are not in the bag.
    """
    j = np.arange(0, values.shape[0], stamps_every, dtype=np.int64)
    a = arrival[j]
    keep = a <= (values.shape[0] - 1) * dt_ns
    j, a = j[keep], a[keep]
    order = np.argsort(a, kind='stable')
    j, a = j[order], a[order]
    data = {'header.stamp': j * dt_ns, 'seq': j.astype(np.uint64), 'status': STATUS_RUNNING}
    for c, name in enumerate(fields):
        data[name] = values[j, c]
    return a, layout.serialize(j.size, data)


def diagnostic_statuses(
    run: RunConfig, stats: Sequence[dict[str, np.ndarray]], status: np.ndarray
) -> list[list[Status]]:
    """The ``/diagnostics`` statuses of a run at every report time (:mod:`fcev_common.diagnostics`).

    Parameters
    ----------
    run : RunConfig
        The run (its compensator kind).
    stats : sequence of dict
        :func:`~fcev_observer.link_statistics.link_statistics` of both directions at the
        report times.
    status : numpy.ndarray
        Compensator status of the run ``(n_diag, 4, 5)``, columns ``COMPENSATOR_STATUS``.

    Returns
    -------
    list of list of Status
        Per report time: the link of each direction, then the observer of each receiving
        site (site 2, site 1), as the delay relay and the observer nodes report them.
    """
    kind = run.compensator.kind
    n_diag = status.shape[0]
    links = []  # per direction: the counts at every report time
    for st in stats:
        columns = [st[key].tolist() for key in ('received', 'delivered', 'lost')]
        columns += [[0] * n_diag]  # invalid: the engine's sites send finite values only
        columns += [
            st[key].tolist() for key in ('gaps', 'late', 'delay_last', 'delay_mean', 'delay_p99')
        ]
        links.append([LinkCounts(*row) for row in zip(*columns)])
    observers = []  # per receiving site: the counts at every report time
    for d, direction in enumerate(DIRECTIONS):
        rows = status[:, 2 * d : 2 * d + 2]
        gain, delay = rows[:, 0, CS_GAIN], rows[:, 0, CS_DELAY]
        with np.errstate(invalid='ignore'):
            measured = np.isfinite(delay) & (delay > 0.0)
            product = gain * delay
            # stability.is_stable: 0 < lambda * t_d < pi/2, with a gain and a measured delay
            stable = (
                (kind != 'sliding') | ~measured | ((product > 0.0) & (product < STABLE_PRODUCT_MAX))
            )
        columns = [
            gain.tolist(),
            delay.tolist(),
            stable.tolist(),
            rows[:, :, CS_SAMPLES].min(axis=1).astype(np.int64).tolist(),
            rows[:, :, CS_LATE].max(axis=1).astype(np.int64).tolist(),
            rows[:, :, CS_INVALID].max(axis=1).astype(np.int64).tolist(),
            stats[d]['gaps'].tolist(),
        ]
        observers.append(
            [
                observer_status(direction.receiver, ObserverCounts(kind, direction.fields, *row))
                for row in zip(*columns)
            ]
        )
    out = []
    for i in range(n_diag):
        out.append(
            [
                link_status(name, links[d][i], links[d][i - 1] if i else None)
                for d, name in enumerate(DIRECTION_NAMES)
            ]
            + [o[i] for o in observers]
        )
    return out


def _diagnostics(times_ns: np.ndarray, statuses: Sequence[Sequence[Status]]) -> list[bytes]:
    """``diagnostic_msgs/DiagnosticArray`` payloads of the statuses at the report times."""
    return [encode_diagnostic_array(t, row) for t, row in zip(times_ns.tolist(), statuses)]


def _observer_status_rows(
    lay: _Layouts,
    kind: str,
    fields: Sequence[str],
    status: np.ndarray,
    gaps: np.ndarray,
    t_diag: np.ndarray,
) -> list[bytes]:
    """``…/observer/status`` payloads of one receiving site: one message per received
    signal (``fields``, in order) at every report time, as the observer node publishes.

    ``status`` is the site's compensator status ``(n_diag, len(fields), 5)`` (columns
    ``COMPENSATOR_STATUS``), ``gaps`` the sequence gaps of its link at the report times.
    """
    columns = []
    for c, signal in enumerate(fields):
        rows = status[:, c]
        gain, delay = rows[:, CS_GAIN], rows[:, CS_DELAY]
        measured = np.isfinite(delay) & (delay > 0.0)
        product = np.where(np.isfinite(delay), gain * delay, 0.0)
        delay = np.where(np.isfinite(delay), delay, 0.0)  # 0 before the first sample
        stable = (
            np.ones(delay.shape, dtype=bool)
            if kind != 'sliding'
            else ~measured | ((product > 0.0) & (product < STABLE_PRODUCT_MAX))
        )
        columns.append(
            lay.observer_status(kind, signal).serialize(
                t_diag.size,
                {
                    'header.stamp': t_diag,
                    'gain': gain,
                    'delay': delay,
                    'gain_delay_product': product,
                    'stable': stable,
                    'samples': rows[:, CS_SAMPLES],
                    'gaps': gaps,
                    'late': rows[:, CS_LATE],
                    'invalid': rows[:, CS_INVALID],
                },
            )
        )
    return [payload[i].tobytes() for i in range(t_diag.size) for payload in columns]


def _link_rows(
    lay: _Layouts, stats: Sequence[dict[str, np.ndarray]], t_diag: np.ndarray
) -> np.ndarray:
    """``/link/statistics`` payloads, both directions at every report time (interleaved)."""
    n_diag = t_diag.size
    offset = lay.link.template.tobytes().find(DIRECTION_NAMES[0].encode())
    rows = []
    for direction, st in zip(DIRECTION_NAMES, stats):
        payload = lay.link.serialize(
            n_diag,
            {
                'header.stamp': t_diag,
                'received': st['received'],
                'delivered': st['delivered'],
                'lost': st['lost'],
                'invalid': 0,
                'gaps': st['gaps'],
                'late': st['late'],
                **{key: st[key] for key in DELAY_KEYS},
            },
        )
        name = np.frombuffer(direction.encode(), dtype=np.uint8)
        payload[:, offset : offset + len(direction)] = name
        rows.append(payload)
    return np.stack(rows, axis=1).reshape(2 * n_diag, -1)


def write_bag(
    result: EngineResult,
    index: int,
    path: str | os.PathLike[str],
    *,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Write the bag of one run of a result (topics of :data:`BAG_TOPICS`).

    Parameters
    ----------
    result : EngineResult
        Simulated batch.
    index : int
        Batch index of the run.
    path : path-like
        Bag directory to create (must not exist).
    progress : callable, optional
        Called as ``progress(done_topics, n_topics)``.

    Notes
    -----
    Log times and stamps follow ``docs/design.md``: states and ``…/coupling/out`` at the
    sample time ``t_k`` on the recording grid (stamp ``t_k``, ``seq = k``); ``…/coupling/in``
    the samples stamped on the grid at their arrival time (lost samples missing);
    ``…/coupling/estimate`` the estimate for ``t_k`` stamped ``t_k``, logged at
    ``t_{k-1}`` when it was made (from ``k = record_every`` on); ``/diagnostics`` and
    ``/link/statistics`` (one message per direction) every diagnostics period.
    """
    lay = _Layouts.get()
    run = result.runs[index]
    dt_ns = result.dt_ns
    every = result.record_every
    t_rec = result.record_times_ns
    seq = np.arange(result.n_records, dtype=np.uint64) * np.uint64(every)
    y1 = result.site1[index]
    y2 = result.site2[index]
    est = result.estimates[index]
    col1 = {name: y1[:, i] for i, name in enumerate(SITE1_OUTPUTS)}
    col2 = {name: y2[:, i] for i, name in enumerate(SITE2_OUTPUTS)}
    n = result.n_records
    n_diag = result.status.shape[1]
    t_diag = np.arange(n_diag, dtype=np.int64) * (result.diag_every * dt_ns)
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, len(BAG_TOPICS))

    custom = {
        'fcev.engine': 'offline',
        'fcev.run_id': run.id,
        'fcev.compensator': run.compensator.kind,
        'fcev.step_s': repr(result.dt_s),
    }
    with BagWriter(Path(path), lay.typestore, custom_data=custom) as bag:
        for topic, msgtype in BAG_TOPICS:
            bag.add_topic(topic, msgtype)
        # offline there is no e-stop and no outage: every coupling sample says running
        stamp = {'header.stamp': t_rec, 'seq': seq, 'status': STATUS_RUNNING}
        est_stamp = {'header.stamp': t_rec[1:], 'seq': seq[1:], 'status': STATUS_RUNNING}
        outputs = ((y1, SITE1_OUTPUTS), (y2, SITE2_OUTPUTS))
        sent = (result.coupling12[index], result.coupling21[index])
        arrival = (result.arrival12[index], result.arrival21[index])
        for d, direction in enumerate(DIRECTIONS):  # sent, received, estimated by the receiver
            layout, fields = lay.coupling[d], direction.fields
            y, names = outputs[d]
            bag.write_fixed(
                direction.topic_out,
                t_rec,
                layout.serialize(n, {**stamp, **{f: y[:, names.index(f)] for f in fields}}),
            )
            tick()
            bag.write_fixed(
                direction.topic_in, *_coupling_in(layout, fields, every, dt_ns, sent[d], arrival[d])
            )
            tick()
            bag.write_fixed(
                direction.topic_estimate,
                t_rec[1:] - dt_ns,
                layout.serialize(
                    n - 1, {**est_stamp, **{f: est[1:, 2 * d + i] for i, f in enumerate(fields)}}
                ),
            )
            tick()
        header = {'header.stamp': t_rec}
        fc = {
            'stack_voltage': col1['fc_voltage'],
            'current': col1['fc_current'],
            'power': col1['fc_power'],
            'h2_mass_flow': col1['h2_mass_flow'],
            'h2_consumed': col1['h2_consumed'],
            'efficiency': col1['fc_efficiency'],
        }
        rig = result.fuel_cell_rig
        if rig is not None and rig.shape[1]:  # a rig's measurement is the fuel cell state
            fc = {name: rig[index][:, i] for i, name in enumerate(fc)}
        bag.write_fixed(
            STATES.fuel_cell,
            t_rec,
            lay.fuel_cell.serialize(n, {**header, **fc, 'power_command': col1['fc_power_command']}),
        )
        tick()
        battery = battery_state_fields(result.site1_params, col1)
        rig = result.battery_rig
        if rig is not None and rig.shape[1]:  # a rig's measurement is the battery state
            pack = result.battery_rig_params.battery
            battery = battery_measurement_fields(pack, *(rig[index][:, i] for i in range(4)))
        bag.write_fixed(
            STATES.battery,
            t_rec,
            lay.battery.serialize(
                n, {**header, **{k: np.broadcast_to(v, (n,)) for k, v in battery.items()}}
            ),
        )
        tick()
        bag.write_fixed(
            STATES.battery_power,
            t_rec,
            lay.battery_power.serialize(
                n,
                {
                    **header,
                    'power': col1['bat_power'],
                    'current': col1['bat_current'],
                    'temperature': col1['bat_temperature'],
                },
            ),
        )
        tick()
        bag.write_fixed(
            STATES.driver,
            t_rec,
            lay.driver.serialize(
                n,
                {
                    **header,
                    'reference_speed': col1['reference_speed'],
                    'torque_demand': col1['torque_demand'],
                    'feedback_speed': col1['feedback_speed'],
                },
            ),
        )
        tick()
        bag.write_fixed(
            STATES.motor,
            t_rec,
            lay.motor.serialize(
                n,
                {
                    **header,
                    'torque': col2['motor_torque'],
                    'speed': col2['motor_speed'],
                    'electrical_power': col2['motor_electrical_power'],
                    'efficiency': col2['motor_efficiency'],
                    'supply_power': col2['supply_power'],
                    'bus_energy_error': col2['bus_energy_error'],
                },
            ),
        )
        tick()
        bag.write_fixed(
            STATES.vehicle,
            t_rec,
            lay.vehicle.serialize(
                n,
                {
                    **header,
                    'speed': col2['vehicle_speed'],
                    'acceleration': col2['acceleration'],
                    'distance': col2['distance'],
                    'brake_force': col2['brake_force'],
                },
            ),
        )
        tick()
        stats = [
            link_statistics(result.arrival12[index], dt_ns, t_diag),
            link_statistics(result.arrival21[index], dt_ns, t_diag),
        ]
        bag.write_fixed(LINK_STATISTICS_TOPIC, np.repeat(t_diag, 2), _link_rows(lay, stats, t_diag))
        tick()
        statuses = diagnostic_statuses(run, stats, result.status[index])
        bag.write_serialized(DIAGNOSTICS_TOPIC, t_diag, _diagnostics(t_diag, statuses))
        tick()
        for d, direction in enumerate(DIRECTIONS):  # the observer of the receiving site
            bag.write_serialized(
                site_topics(direction.receiver).observer_status,
                np.repeat(t_diag, len(direction.fields)),
                _observer_status_rows(
                    lay,
                    run.compensator.kind,
                    direction.fields,
                    result.status[index][:, 2 * d : 2 * d + 2],
                    stats[d]['gaps'],
                    t_diag,
                ),
            )
            tick()
    if progress is not None and done < len(BAG_TOPICS):  # contract topics the engine does not fill
        progress(len(BAG_TOPICS), len(BAG_TOPICS))

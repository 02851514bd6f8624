# SPDX-License-Identifier: Apache-2.0
"""Batch set-up of the engine: link schedules, compensators, model copies; the result.

:func:`simulate` builds the buffers of :mod:`fcev_bringup.engine.loop` for a batch of runs
of one experiment, runs the compiled loop in segments (for progress reports) and returns
an :class:`EngineResult`; :func:`balance_errors` evaluates its physics checks.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fcev_common.contract import DIRECTION_NAMES, MODEL_COPY_KINDS
from fcev_common.link_health import SignalRange, coupling_ranges
from fcev_observer import compensators as comp
from fcev_observer.link import Channel, delivery_order, newest_usable
from fcev_observer.link_statistics import link_statistics
from fcev_observer.model_copy import (
    advance_site1_copy,
    advance_site2_copy,
    copy_buffers,
    extended_reference,
)
from fcev_site1.cycle import load_cycle
from fcev_site1.cycle import reference_speed as cycle_reference_speed
from fcev_site1.site import NO1, S1_H2_CONSUMED, SITE1_OUTPUTS, SITE1_STATE
from fcev_site2.site import (
    NO2,
    SITE2_OUTPUTS,
    SITE2_STATE,
    STATE_AERO_WORK,
    STATE_BRAKE_WORK,
    STATE_DRIVE_WORK,
    STATE_GRADE_WORK,
    STATE_MOTOR_ELECTRICAL_ENERGY,
    STATE_ROLLING_WORK,
    STATE_SPEED,
)

from ..errors import ParameterError
from ..experiment import load_site
from ..rigs import rig_config
from .loop import (
    COMPENSATED_SIGNALS,
    CS_DELAY,
    CS_GAIN,
    CS_INVALID,
    CS_LATE,
    CS_SAMPLES,
    N_KERNEL_PARAMS,
    N_SIGNALS,
    N_STATUS,
    N_TOTALS,
    TOTALS,
    Compensation,
    Copies,
    Links,
    Recording,
    Sites,
    engine_loop,
    rig_buffers,
)

if TYPE_CHECKING:
    from ..experiment import Experiment, RunConfig

__all__ = [
    'EngineResult',
    'ProgressCallback',
    'balance_errors',
    'compensation',
    'copies',
    'copy_groups',
    'links',
    'reference_speed',
    'signal_ranges',
    'simulate',
]

ProgressCallback = Callable[[int, int], None]


def reference_speed(experiment: Experiment) -> np.ndarray:
    """Reference speed of the experiment's cycle segment on the step grid [m/s].

    :func:`fcev_site1.cycle.reference_speed` of the experiment's ``cycle`` and ``step_s``.

    Returns
    -------
    numpy.ndarray
        ``v_ref(t_k)``, ``t_k = k dt`` from the segment start, ``k = 0 .. n_steps``.
    """
    cfg = experiment.cycle
    cycle = load_cycle(cfg.file if cfg.file is not None else cfg.name)
    return cycle_reference_speed(
        cycle,
        experiment.step_s,
        cfg.start_s,
        cfg.end_s,
        names=('cycle.start_s', 'cycle.end_s', 'step_s'),
    )


@dataclass
class EngineResult:
    """Traces of a batch of runs.

    Attributes
    ----------
    runs : tuple of RunConfig
        The runs, batch order.
    dt_s : float
        Step [s].
    dt_ns : int
        Step [ns].
    n_steps : int
        Steps simulated (``t_0 .. t_{n-1}``).
    record_every, diag_every : int
        Steps between recorded outputs / status records.
    v_ref : numpy.ndarray
        Reference speed on the grid, ``(n_steps + 1,)`` [m/s].
    site1, site2 : numpy.ndarray
        Recorded outputs ``(B, n_rec, NO1)`` and ``(B, n_rec, NO2)``, columns
        ``SITE1_OUTPUTS`` / ``SITE2_OUTPUTS``, at ``t = i * record_every * dt``.
    estimates : numpy.ndarray
        Estimates used by the sites ``(B, n_rec, 4)``, columns
        :data:`COMPENSATED_SIGNALS`, for the same times (row 0: the initial values).
    coupling12, coupling21 : numpy.ndarray
        Coupling samples of every step ``(B, n_steps, 2)``: (torque demand, source
        power) sent by site 1, (vehicle speed, power request) sent by site 2.
    arrival12, arrival21 : numpy.ndarray
        Arrival time of every sample [ns], ``LOST_NS`` if lost, ``(B, n_steps)``.
    status : numpy.ndarray
        Compensator status ``(B, n_diag, 4, 5)``, columns :data:`COMPENSATOR_STATUS`.
    site1_state, site2_state : numpy.ndarray
        Final states (at ``t_n``).
    totals : numpy.ndarray
        ``(B, 7)``, columns :data:`TOTALS`.
    simulation_wall_s : float
        Wall time of the time loop [s] (without compilation).
    compile_wall_s : float
        Wall time of the first call that compiled or loaded the loop [s] (0 if it was
        already loaded in this process).
    fuel_cell_rig : numpy.ndarray or None
        The fuel cell rig's outputs (its measurement topic) ``(B, n_rec, 6)`` when the
        fuel cell is a rig (``fcev_rig.model.RIG_OUTPUTS``), else ``(B, 0, 6)``.
    battery_rig : numpy.ndarray or None
        The battery rig's outputs (its measurement topic) ``(B, n_rec, 4)`` when the
        battery is a rig (``fcev_rig.battery.BATTERY_RIG_OUTPUTS``), else ``(B, 0, 4)``.
    battery_rig_params : fcev_rig.battery.BatteryRigParams or None
        The battery rig's parameters (its pack, for the measurement topic's capacity).
    """

    runs: tuple[RunConfig, ...]
    dt_s: float
    dt_ns: int
    n_steps: int
    record_every: int
    diag_every: int
    v_ref: np.ndarray
    site1: np.ndarray
    site2: np.ndarray
    estimates: np.ndarray
    coupling12: np.ndarray
    coupling21: np.ndarray
    arrival12: np.ndarray
    arrival21: np.ndarray
    status: np.ndarray
    site1_state: np.ndarray
    site2_state: np.ndarray
    totals: np.ndarray
    site1_params: Any
    site2_params: Any
    simulation_wall_s: float
    compile_wall_s: float
    fuel_cell_rig: np.ndarray | None = None
    battery_rig: np.ndarray | None = None
    battery_rig_params: Any = None

    @property
    def n_records(self) -> int:
        """Recorded samples per run."""
        return int(self.site1.shape[1])

    @property
    def record_times_ns(self) -> np.ndarray:
        """Times of the recorded samples [ns]."""
        return np.arange(self.n_records, dtype=np.int64) * (self.record_every * self.dt_ns)

    def index(self, run_id: str) -> int:
        """Batch index of a run."""
        for i, run in enumerate(self.runs):
            if run.id == run_id:
                return i
        msg = f'run {run_id!r} not in this result; runs: {", ".join(r.id for r in self.runs)}'
        raise KeyError(msg)

    def signal(self, name: str) -> np.ndarray:
        """Recorded output by name (``site1.<output>``, ``site2.<output>``), ``(B, n_rec)``."""
        site, _, bare = name.partition('.')
        if site == 'site1' and bare in SITE1_OUTPUTS:
            return self.site1[:, :, SITE1_OUTPUTS.index(bare)]
        if site == 'site2' and bare in SITE2_OUTPUTS:
            return self.site2[:, :, SITE2_OUTPUTS.index(bare)]
        known = [f'site1.{n}' for n in SITE1_OUTPUTS] + [f'site2.{n}' for n in SITE2_OUTPUTS]
        msg = f'{name!r} is no output; outputs: {", ".join(known)}'
        raise KeyError(msg)

    def final(self, name: str) -> np.ndarray:
        """Final state column by name (``site1.<state>``, ``site2.<state>``), ``(B,)``."""
        site, _, bare = name.partition('.')
        if site == 'site1' and bare in SITE1_STATE:
            return self.site1_state[:, SITE1_STATE.index(bare)]
        if site == 'site2' and bare in SITE2_STATE:
            return self.site2_state[:, SITE2_STATE.index(bare)]
        known = [f'site1.{n}' for n in SITE1_STATE] + [f'site2.{n}' for n in SITE2_STATE]
        msg = f'{name!r} is no state; states: {", ".join(known)}'
        raise KeyError(msg)

    def total(self, name: str) -> np.ndarray:
        """Run integral by name (:data:`TOTALS`), ``(B,)``."""
        return self.totals[:, TOTALS.index(name)]


def balance_errors(result: EngineResult) -> dict[str, np.ndarray]:
    """Relative errors of the physics checks of every run.

    Returns
    -------
    dict of str to numpy.ndarray
        ``bus_energy``: ``|∫(P_fc + P_bat) dt - ∫P_motor,el dt| / |∫P_motor,el dt|``
        (the sources at site 1 delivered what the motors at site 2 drew, across the
        link); ``unserved``: ``|∫(p_req - p_ist) dt| / ∫|p_req| dt`` at site 1;
        ``wheel``: ``|W_drive - W_brake - W_roll - W_aero - W_grade - E_kin| / (W_drive +
        W_brake)`` (site 2); ``faraday``: ``|m_H2 - (1 + f_purge) N M_H2 ∫I dt / (2F)| /
        m_H2``. Each ``(B,)`` [-].
    """
    s2 = result.site2_state
    source = result.total('fc_energy') + result.total('battery_energy')
    motor = s2[:, STATE_MOTOR_ELECTRICAL_ENERGY]
    bus = np.abs(source - motor) / np.maximum(np.abs(motor), 1e-12)
    requested = np.maximum(result.total('requested_abs'), 1e-12)
    unserved = np.abs(result.total('unserved_energy')) / requested
    v = s2[:, STATE_SPEED]
    k2 = result.site2_params.kernel()
    e_kin = 0.5 * k2.mass_kg * k2.rotational_mass_factor * v * v
    lhs = s2[:, STATE_DRIVE_WORK] - s2[:, STATE_BRAKE_WORK]
    rhs = s2[:, STATE_ROLLING_WORK] + s2[:, STATE_AERO_WORK] + s2[:, STATE_GRADE_WORK] + e_kin
    work = np.abs(s2[:, STATE_DRIVE_WORK]) + np.abs(s2[:, STATE_BRAKE_WORK])
    wheel = np.abs(lhs - rhs) / np.maximum(work, 1e-12)
    h2 = result.site1_state[:, S1_H2_CONSUMED]
    h2_per_coulomb = result.site1_params.kernel().fuel_cell.h2_kg_per_coulomb
    faraday_h2 = h2_per_coulomb * result.total('fc_charge')
    faraday = np.abs(h2 - faraday_h2) / np.maximum(np.abs(h2), 1e-300)
    return {'bus_energy': bus, 'unserved': unserved, 'wheel': wheel, 'faraday': faraday}


def links(runs: Sequence[RunConfig], n_steps: int, dt_ns: int) -> Links:
    """Link schedules of both directions of every run (:class:`Links`)."""
    batch = len(runs)
    arrival = np.empty((2, batch, n_steps), np.int64)
    order = np.zeros((2, batch, n_steps), np.int64)
    n_order = np.zeros((2, batch), np.int64)
    newest = np.empty((2, batch, n_steps + 1), np.int64)
    for b, run in enumerate(runs):
        for d, direction in enumerate(DIRECTION_NAMES):  # the link axis
            arrival[d, b] = Channel(run.links[direction]).schedule(n_steps, dt_ns)
            delivered = delivery_order(arrival[d, b])
            order[d, b, : delivered.size] = delivered
            n_order[d, b] = delivered.size
            newest[d, b] = newest_usable(arrival[d, b], n_steps + 1, dt_ns)
    return Links(
        sent=np.zeros((2, batch, n_steps, 2)),
        arrival=arrival,
        order=order,
        n_order=n_order,
        newest=newest,
        ptr=np.zeros((2, batch), np.int64),
    )


def signal_ranges(site1_params: Any, site2_params: Any) -> dict[tuple[str, str], SignalRange]:
    """Physical range of each received signal, ``(site, signal)`` as in
    :data:`COMPENSATED_SIGNALS`, from the receiving site's parameters
    (:func:`fcev_common.link_health.coupling_ranges`, as the observer nodes take them)."""
    params = {'site1': site1_params, 'site2': site2_params}
    return {(s, f): coupling_ranges(s, params[s])[f] for s, f in COMPENSATED_SIGNALS}


def compensation(
    runs: Sequence[RunConfig],
    dt_s: float,
    ranges: Mapping[tuple[str, str], SignalRange] | None = None,
) -> Compensation:
    """One compensator per received signal of every run, reset (:class:`Compensation`).

    ``ranges``: accepted range of each received signal (:func:`signal_ranges`); default
    the compensators' own (``VALUE_LIMIT``).
    """
    params = np.zeros((N_SIGNALS * len(runs), N_KERNEL_PARAMS))
    kernels = []
    for b, run in enumerate(runs):
        for c, (site, signal) in enumerate(COMPENSATED_SIGNALS):
            config = run.compensator.observer_config(f'{site}.{signal}')
            if ranges is not None:
                config = config.with_range(ranges[site, signal])
            kernel = config.kernel(dt_s)
            params[N_SIGNALS * b + c] = np.asarray(tuple(kernel), dtype=np.float64)
            kernels.append(kernel)
    rows = len(kernels)
    ring = max(k.ring_size for k in kernels)
    history = max(k.history_size for k in kernels)
    buf = comp.CompensatorBuffers(
        state=np.zeros((rows, comp.N_STATE)),
        counters=np.zeros((rows, comp.N_COUNTERS), np.int64),
        sample_ns=np.zeros((rows, ring), np.int64),
        sample_value=np.zeros((rows, ring)),
        history_ns=np.zeros((rows, history), np.int64),
        history_value=np.zeros((rows, history)),
        scratch=np.zeros((rows, comp.N_SCRATCH)),
    )
    for r, kernel in enumerate(kernels):
        comp.compensator_reset(kernel, buf, r)
    hold = np.asarray([run.compensator.kind == 'none' for run in runs], dtype=np.bool_)
    return Compensation(
        hold=hold, params=params, buffers=buf, estimate=np.zeros((len(runs), N_SIGNALS))
    )


def copies(
    runs: Sequence[RunConfig], site1_params: Any, site2_params: Any, v_ref: np.ndarray, dt_s: float
) -> Copies:
    """Model copies of the ``model_based`` runs, advanced to ``t_1`` (:class:`Copies`).

    ``site1_params`` and ``site2_params`` are the parameters of the copies (those of the
    sites, or the runs' ``model_copy``); ``v_ref`` is the extended reference speed
    (``n_steps + 2`` values).
    """
    mb = [b for b, run in enumerate(runs) if run.compensator.kind in MODEL_COPY_KINDS]
    index = np.full(len(runs), -1, np.int64)
    index[mb] = np.arange(len(mb))
    out = Copies(
        run=np.asarray(mb, dtype=np.int64),
        index=index,
        of_site2=copy_buffers('site1', site2_params, len(mb)),
        of_site1=copy_buffers('site2', site1_params, len(mb)),
        site2_kernel=site2_params.kernel(),
        site1_kernel=site1_params.kernel(),
    )
    if mb:  # advance the copies once with the initial (zero) inputs: state at t_1
        advance_site2_copy(site2_params.kernel(), out.of_site2, dt_s)
        advance_site1_copy(site1_params.kernel(), out.of_site1, v_ref, -1, dt_s)
    return out


def hold_status(rec: Recording, cs: Compensation, lk: Links, dt_ns: int) -> None:
    """Compensator status of the zero-order-hold runs, from the link schedule."""
    n_diag = rec.status.shape[1]
    steps = np.arange(n_diag, dtype=np.int64) * rec.diag_every
    for b in np.flatnonzero(cs.hold):
        for d in range(2):
            arrival = lk.arrival[d, b]
            stats = link_statistics(arrival, dt_ns, steps * dt_ns)
            j = lk.newest[d, b, steps + 1]
            jj = np.maximum(j, 0)
            age = np.where(j >= 0, (arrival[jj] - jj * dt_ns) * 1e-9, np.nan)
            for c in (2 * d, 2 * d + 1):
                rec.status[b, :, c, CS_GAIN] = 0.0
                rec.status[b, :, c, CS_DELAY] = age
                rec.status[b, :, c, CS_SAMPLES] = stats['delivered'] - stats['late']
                rec.status[b, :, c, CS_LATE] = stats['late']
                rec.status[b, :, c, CS_INVALID] = 0.0


#: EngineResult fields with the batch as their first axis.
_BATCH_FIELDS = (
    'site1',
    'site2',
    'estimates',
    'coupling12',
    'coupling21',
    'arrival12',
    'arrival21',
    'status',
    'site1_state',
    'site2_state',
    'totals',
    'fuel_cell_rig',
    'battery_rig',
)


def copy_groups(runs: Sequence[RunConfig]) -> list[list[RunConfig]]:
    """The runs in groups whose model copies have the same parameters.

    The runs without a model copy join the first group; one group when no run has a
    ``model_copy`` of its own.
    """
    groups: dict[str, list[RunConfig]] = {}
    plain: list[RunConfig] = []
    for run in runs:
        if run.compensator.kind in MODEL_COPY_KINDS:
            groups.setdefault(run.compensator.copy_key, []).append(run)
        else:
            plain.append(run)
    out = list(groups.values()) or [[]]
    out[0] = plain + out[0]
    return out


def simulate(
    experiment: Experiment,
    runs: Sequence[RunConfig] | None = None,
    *,
    progress: ProgressCallback | None = None,
    segments: int = 20,
) -> EngineResult:
    """Run a batch of runs of an experiment.

    Runs whose model copies differ (``model_copy``) are simulated one group after the
    other (:func:`copy_groups`); the result lists the runs in the order given.

    Parameters
    ----------
    experiment : Experiment
        Validated experiment (cycle, step, parameters).
    runs : sequence of RunConfig, optional
        Runs to batch (default: all runs of the experiment).
    progress : callable, optional
        Called as ``progress(done_steps, n_steps)`` after each segment of the loop (over
        all groups: ``n_steps`` times the number of groups).
    segments : int
        Number of loop segments (granularity of ``progress``).

    Returns
    -------
    EngineResult
        Traces of the batch.
    """
    runs = tuple(experiment.runs if runs is None else runs)
    if not runs:
        raise ParameterError('runs', [], '-', 'at least one run')
    groups = copy_groups(runs)
    if len(groups) == 1:
        return _simulate_group(experiment, runs, progress, segments, 0, 1)
    parts = [
        _simulate_group(experiment, tuple(g), progress, segments, i, len(groups))
        for i, g in enumerate(groups)
    ]
    where = {run.id: (p, i) for p, part in enumerate(parts) for i, run in enumerate(part.runs)}
    picks = [where[run.id] for run in runs]
    merged = {
        name: np.stack([getattr(parts[p], name)[i] for p, i in picks]) for name in _BATCH_FIELDS
    }
    first = parts[0]
    return dataclasses.replace(
        first,
        runs=runs,
        **merged,
        simulation_wall_s=sum(p.simulation_wall_s for p in parts),
        compile_wall_s=sum(p.compile_wall_s for p in parts),
    )


def _simulate_group(
    experiment: Experiment,
    runs: tuple[RunConfig, ...],
    progress: ProgressCallback | None,
    segments: int,
    group: int,
    n_groups: int,
) -> EngineResult:
    batch = len(runs)
    dt = experiment.step_s
    dt_ns = experiment.dt_ns
    site1_params = load_site('site1', experiment.site1, experiment.cycle)
    site2_params = load_site('site2', experiment.site2, experiment.cycle)
    copied = next((r for r in runs if r.compensator.kind in MODEL_COPY_KINDS), None)
    copy1, copy2 = site1_params, site2_params
    if copied is not None and copied.compensator.model_copy:
        copy1 = experiment.copy_params(copied, 'site1')
        copy2 = experiment.copy_params(copied, 'site2')
    p1 = site1_params.kernel()
    p2 = site2_params.kernel()
    v_grid = reference_speed(experiment)
    n_steps = v_grid.size - 1
    v_ref = extended_reference(v_grid)  # t_{n+1} for the model copies
    record_every = round(experiment.recording_period_s / dt)
    diag_every = round(experiment.diagnostics_period_s / dt)
    n_rec = -(-n_steps // record_every)
    n_diag = -(-n_steps // diag_every)

    sites = Sites(
        dt=dt,
        dt_ns=dt_ns,
        v_ref=v_ref,
        state1=site1_params.initial_state(batch),
        state2=site2_params.initial_state(batch),
        out1=np.zeros((batch, NO1)),
        out2=np.zeros((batch, NO2)),
        v_now=np.empty(batch),
        v_next=np.empty(batch),
        rx_speed=np.empty(batch),
        rx_preq=np.empty(batch),
        rx_torque=np.empty(batch),
        rx_power=np.empty(batch),
    )
    lk = links(runs, n_steps, dt_ns)
    cs = compensation(runs, dt, signal_ranges(site1_params, site2_params))
    cp = copies(runs, copy1, copy2, v_ref, dt)
    rec = Recording(
        record_every=record_every,
        site1=np.zeros((batch, n_rec, NO1)),
        site2=np.zeros((batch, n_rec, NO2)),
        estimates=np.zeros((batch, n_rec, N_SIGNALS)),
        diag_every=diag_every,
        status=np.zeros((batch, n_diag, N_SIGNALS, N_STATUS)),
        totals=np.zeros((batch, N_TOTALS)),
    )

    fc_rig = rig_config(experiment.rigs, 'fuel_cell')
    motor_rig = rig_config(experiment.rigs, 'motor')
    battery_rig = rig_config(experiment.rigs, 'battery')
    battery_params = None if battery_rig is None else battery_rig.params
    road_load_rig = rig_config(experiment.rigs, 'road_load')
    rigs = rig_buffers(
        None if fc_rig is None else fc_rig.params,
        batch,
        n_rec,
        motor=None if motor_rig is None else motor_rig.params,
        battery=battery_params,
        road_load=None if road_load_rig is None else road_load_rig.params,
    )
    bounds = np.unique(np.linspace(0, n_steps, max(1, segments) + 1).round().astype(np.int64))
    compile_wall = 0.0
    loop_wall = 0.0
    if not engine_loop.signatures:
        # compile (or load from the cache) on an empty range, timed separately
        start = time.perf_counter()
        engine_loop(p1, p2, 0, 0, sites, lk, cp, cs, rec, rigs)
        compile_wall = time.perf_counter() - start
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        start = time.perf_counter()
        engine_loop(p1, p2, int(k0), int(k1), sites, lk, cp, cs, rec, rigs)
        loop_wall += time.perf_counter() - start
        if progress is not None:
            progress(group * n_steps + int(k1), n_groups * n_steps)
    hold_status(rec, cs, lk, dt_ns)
    return EngineResult(
        runs=runs,
        dt_s=dt,
        dt_ns=dt_ns,
        n_steps=n_steps,
        record_every=record_every,
        diag_every=diag_every,
        v_ref=v_grid,
        site1=rec.site1,
        site2=rec.site2,
        estimates=rec.estimates,
        coupling12=lk.sent[0],
        coupling21=lk.sent[1],
        arrival12=lk.arrival[0],
        arrival21=lk.arrival[1],
        status=rec.status,
        site1_state=sites.state1,
        site2_state=sites.state2,
        totals=rec.totals,
        site1_params=site1_params,
        site2_params=site2_params,
        simulation_wall_s=loop_wall,
        compile_wall_s=compile_wall,
        fuel_cell_rig=rigs.record,
        battery_rig=rigs.battery_record,
        battery_rig_params=battery_params,
    )

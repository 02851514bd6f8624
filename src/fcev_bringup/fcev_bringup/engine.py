"""Offline co-simulation engine: both sites, the link and the compensators in one loop.

The engine couples the site-1 kernel (driver, ECU, fuel cell, battery), the link of each
direction (:mod:`fcev_observer.link`, grid face), one compensator per received signal at
each receiving side (:mod:`fcev_observer.compensators`) and the site-2 kernel (motors,
vehicle) at a fixed step, for a batch of runs that share the model parameters, the cycle
and the step. The whole time loop is one ``numba.njit`` function (:func:`engine_loop`)
that calls the kernels; runs differ by link (delay, jitter, loss, seed) and compensator.

Notes
-----
Step and exchange semantics (``docs/design.md``), for step ``k`` at ``t_k = k dt``:

1. site 1 reads its inputs ``u1_k`` = the estimates of the vehicle speed and the power
   request for ``t_k`` (made at step ``k-1``), computes ``y1_k`` and integrates; site 2
   likewise with the estimates of the torque demand and the source power. Both publish
   their coupling sample stamped ``t_k`` with ``seq = k``.
2. The link of each direction gives sample ``j`` its arrival time ``a_j`` (or loses it).
3. After the step, each compensator receives the samples with ``a_j <= t_k`` (in
   delivery order) and produces the estimate for ``t_{k+1}``, used at step ``k+1``.
   Compensator ``none`` is the zero-order hold of the newest arrived sample, so with no
   delay the sites see each other's outputs of step ``k-1``: the directly coupled loop
   (:mod:`fcev_bringup.direct`) exactly.
4. Before step 0 every received value is 0.

Model-based compensator: each receiving side runs a local copy of the *remote* site's
kernel driven by its own, undelayed outputs, which is what the remote site would compute
with an ideal link, and the observer adds the delayed residual ``x_d(t_s) - x_model(t_s)``
(:func:`fcev_observer.compensators.compensator_estimate`):

* at site 1 a copy of the site-2 kernel (motors and vehicle) driven by site 1's own
  torque demand and source power predicts the vehicle speed and the power request;
* at site 2 a copy of the site-1 kernel (driver, ECU, fuel cell, battery) driven by the
  drive cycle (known to both sites) and site 2's own vehicle speed and power request
  predicts the torque demand and the source power. With the power-following ECU this is
  "source power = the power request, through the fuel cell's rate limit and the battery
  limits", with the real ECU in place of a guess.

The copy at step ``k`` has already been advanced once with the inputs of step ``k-1``;
stepping it with the local outputs ``y_k`` gives its outputs for ``t_{k+1}``, the time the
estimate is for (a copy is advanced once with zero inputs before step 0).

Full-resolution integrals for the physics checks are accumulated in the loop
(:data:`TOTALS`); :func:`balance_errors` evaluates the bus energy balance, the wheel
(work) balance and Faraday's law of every run.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from fcev_observer import compensators as comp
from fcev_observer.link import LOST_NS, Channel, delivery_order, newest_usable
from fcev_site1.site import (
    NO1,
    NS1,
    S1_H2_CONSUMED,
    SITE1_OUTPUTS,
    SITE1_STATE,
    Y1_BAT_POWER,
    Y1_FC_CURRENT,
    Y1_FC_POWER,
    Y1_POWER_REQUEST,
    Y1_SOURCE_POWER,
    Y1_TORQUE_DEMAND,
    Y1_UNSERVED_POWER,
    site1_step,
)
from fcev_site1.site import battery_state_fields
from fcev_site2.site import (
    NO2,
    NS2,
    OUT_POWER_REQUEST,
    OUT_VEHICLE_SPEED,
    SITE2_OUTPUTS,
    SITE2_STATE,
    STATE_AERO_WORK,
    STATE_BRAKE_WORK,
    STATE_DRIVE_WORK,
    STATE_GRADE_WORK,
    STATE_MOTOR_ELECTRICAL_ENERGY,
    STATE_ROLLING_WORK,
    STATE_SPEED,
    site2_step,
)

from .errors import ParameterError

if TYPE_CHECKING:
    from .experiment import Experiment, RunConfig

__all__ = [
    "BAG_TOPICS",
    "COMPENSATED_SIGNALS",
    "COMPENSATOR_STATUS",
    "TOTALS",
    "EngineResult",
    "balance_errors",
    "engine_loop",
    "link_statistics",
    "read_manifest",
    "run_summary",
    "reference_speed",
    "run_experiment",
    "simulate",
    "write_bag",
    "write_manifest",
]

#: Received signals, one compensator each: (receiving site, name).
#: Rows of the compensator buffers are ``4*b + c`` for run ``b`` and signal ``c``.
COMPENSATED_SIGNALS: tuple[tuple[str, str], ...] = (
    ("site2", "torque_demand"),
    ("site2", "source_power"),
    ("site1", "vehicle_speed"),
    ("site1", "power_request"),
)
C_TORQUE, C_SOURCE_POWER, C_SPEED, C_POWER_REQUEST = range(4)

#: Compensator status recorded every diagnostics period, per signal.
COMPENSATOR_STATUS: tuple[str, ...] = ("gain", "delay", "samples", "late", "invalid")
(CS_GAIN, CS_DELAY, CS_SAMPLES, CS_LATE, CS_INVALID) = range(5)
_NCS = len(COMPENSATOR_STATUS)

#: Integrals over the whole run at full resolution (rectangle rule, sum of ``x_k dt``).
TOTALS: tuple[str, ...] = (
    "fc_charge",          # ∫ I_fc dt [C]
    "fc_energy",          # ∫ P_fc dt [J]
    "battery_energy",     # ∫ P_bat dt [J], + discharged
    "requested_energy",   # ∫ p_req dt as used by site 1's ECU [J]
    "source_energy",      # ∫ p_ist dt [J]
    "unserved_energy",    # ∫ (p_req - p_ist) dt [J]
    "requested_abs",      # ∫ |p_req| dt [J]
)
(T_FC_CHARGE, T_FC_ENERGY, T_BAT_ENERGY, T_REQUESTED, T_SOURCE, T_UNSERVED, T_REQUESTED_ABS) = range(7)
_NT = len(TOTALS)

_NCP = 12  # fields of CompensatorKernel
_NS_PER_S = 1_000_000_000


@numba.njit(cache=True)
def _kernel_row(cpar, r):
    """Compensator kernel parameters of buffer row ``r`` (stored as floats)."""
    a = cpar[r]
    return comp.CompensatorKernel(
        int(a[0]), a[1], int(a[2]), a[3], int(a[4]), int(a[5]),
        a[6], a[7], a[8], a[9], int(a[10]), int(a[11]),
    )


@numba.njit(cache=True)
def engine_loop(
    p1, p2, k_start, k_stop, dt, dt_ns, v_ref,
    state1, state2, copy2, copy1, copy_rows,
    y12, y21, arrival12, arrival21, order12, order21, n_order, newest12, newest21, ptr,
    hold, cpar, buf, est, model_based,
    record_every, rec1, rec2, rec_est,
    diag_every, rec_status, totals,
):
    """Advance a batch of coupled runs from step ``k_start`` to ``k_stop`` (exclusive).

    Parameters
    ----------
    p1, p2 : Site1Kernel, Site2Kernel
        Kernel parameters shared by the batch.
    k_start, k_stop : int
        Steps to run.
    dt : float
        Step [s].
    dt_ns : int
        Step [ns].
    v_ref : numpy.ndarray
        Reference speed at ``t_k``, ``k = 0 .. n_steps + 1`` [m/s].
    state1, state2 : numpy.ndarray
        Site states ``(B, NS1)``, ``(B, NS2)``; advanced in place.
    copy2, copy1 : numpy.ndarray
        Model copies for the model-based rows: site-2 kernel state at site 1
        ``(M, NS2)`` and site-1 kernel state at site 2 ``(M, NS1)``.
    copy_rows : numpy.ndarray
        Run index of each model copy, int64 ``(M,)``.
    y12, y21 : numpy.ndarray
        Coupling samples sent at every step, ``(B, n_steps, 2)``: site 1 (torque
        demand, source power) and site 2 (vehicle speed, power request); written.
    arrival12, arrival21 : numpy.ndarray
        Arrival times from the link schedule [ns], int64 ``(B, n_steps)``.
    order12, order21 : numpy.ndarray
        Delivery order (indices of delivered samples by arrival), int64 ``(B, n_steps)``.
    n_order : numpy.ndarray
        Delivered samples per run and direction, int64 ``(B, 2)``.
    newest12, newest21 : numpy.ndarray
        Newest sample usable at each step (``fcev_observer.link.newest_usable``),
        int64 ``(B, n_steps + 1)``, ``-1`` before the first arrival.
    ptr : numpy.ndarray
        Next position in the delivery order per run and direction, int64 ``(B, 2)``.
    hold : numpy.ndarray
        True for the runs with compensator ``none``, bool ``(B,)``: their estimate is
        the zero-order hold of the newest usable sample, read from ``newest12/21``
        (the same value the compensator kernel's ``none`` gives, without the call).
    cpar : numpy.ndarray
        Compensator kernel parameters per buffer row, ``(4B, 12)``.
    buf : CompensatorBuffers
        Compensator state, ``4B`` rows.
    est : numpy.ndarray
        Estimates for the current step per run and signal ``(B, 4)``; updated.
    model_based : numpy.ndarray
        Index of the model copy of each run, ``-1`` if none, int64 ``(B,)``.
    record_every : int
        Steps between recorded outputs.
    rec1, rec2 : numpy.ndarray
        Recorded outputs ``(B, n_rec, NO1)``, ``(B, n_rec, NO2)`` at ``t_k``,
        ``k % record_every == 0``.
    rec_est : numpy.ndarray
        Recorded estimates ``(B, n_rec, 4)`` for ``t_k`` on the recording grid.
    diag_every : int
        Steps between compensator status records.
    rec_status : numpy.ndarray
        Compensator status ``(B, n_diag, 4, 5)`` at ``t_k``, ``k % diag_every == 0``.
    totals : numpy.ndarray
        Run integrals ``(B, 7)``, columns :data:`TOTALS`; accumulated.
    """
    batch = state1.shape[0]
    n_copy = copy_rows.shape[0]
    out1 = np.zeros((batch, NO1))
    out2 = np.zeros((batch, NO2))
    v_now = np.empty(batch)
    v_next = np.empty(batch)
    rx_speed = np.empty(batch)
    rx_preq = np.empty(batch)
    rx_torque = np.empty(batch)
    rx_power = np.empty(batch)
    cout1 = np.zeros((n_copy, NO1))
    cout2 = np.zeros((n_copy, NO2))
    c_torque = np.empty(n_copy)
    c_power = np.empty(n_copy)
    c_speed = np.empty(n_copy)
    c_preq = np.empty(n_copy)
    cv_now = np.empty(n_copy)
    cv_next = np.empty(n_copy)
    n_rec = rec1.shape[1]
    n_diag = rec_status.shape[1]
    for k in range(k_start, k_stop):
        t_ns = k * dt_ns
        for b in range(batch):
            v_now[b] = v_ref[k]
            v_next[b] = v_ref[k + 1]
            rx_torque[b] = est[b, C_TORQUE]
            rx_power[b] = est[b, C_SOURCE_POWER]
            rx_speed[b] = est[b, C_SPEED]
            rx_preq[b] = est[b, C_POWER_REQUEST]
        site1_step(p1, state1, v_now, v_next, rx_speed, rx_preq, dt, out1)
        site2_step(p2, state2, rx_torque, rx_power, dt, out2)
        for b in range(batch):
            y12[b, k, 0] = out1[b, Y1_TORQUE_DEMAND]
            y12[b, k, 1] = out1[b, Y1_SOURCE_POWER]
            y21[b, k, 0] = out2[b, OUT_VEHICLE_SPEED]
            y21[b, k, 1] = out2[b, OUT_POWER_REQUEST]
            p_req = out1[b, Y1_POWER_REQUEST]
            totals[b, T_FC_CHARGE] += out1[b, Y1_FC_CURRENT] * dt
            totals[b, T_FC_ENERGY] += out1[b, Y1_FC_POWER] * dt
            totals[b, T_BAT_ENERGY] += out1[b, Y1_BAT_POWER] * dt
            totals[b, T_REQUESTED] += p_req * dt
            totals[b, T_SOURCE] += out1[b, Y1_SOURCE_POWER] * dt
            totals[b, T_UNSERVED] += out1[b, Y1_UNSERVED_POWER] * dt
            totals[b, T_REQUESTED_ABS] += abs(p_req) * dt
        if k % record_every == 0:
            i = k // record_every
            for b in range(batch):
                for c in range(NO1):
                    rec1[b, i, c] = out1[b, c]
                for c in range(NO2):
                    rec2[b, i, c] = out2[b, c]
        # model copies, advanced with the local outputs of this step
        if n_copy > 0:
            for m in range(n_copy):
                b = copy_rows[m]
                c_torque[m] = out1[b, Y1_TORQUE_DEMAND]
                c_power[m] = out1[b, Y1_SOURCE_POWER]
                c_speed[m] = out2[b, OUT_VEHICLE_SPEED]
                c_preq[m] = out2[b, OUT_POWER_REQUEST]
                cv_now[m] = v_ref[k + 1]
                cv_next[m] = v_ref[k + 2]
            site2_step(p2, copy2, c_torque, c_power, dt, cout2)
            site1_step(p1, copy1, cv_now, cv_next, c_speed, c_preq, dt, cout1)
        # compensators: samples arrived by t_k -> estimates for t_{k+1}
        target = t_ns + dt_ns
        for b in range(batch):
            if hold[b]:
                # compensator "none": zero-order hold of the newest arrived sample
                j = newest12[b, k + 1]
                est[b, C_TORQUE] = y12[b, j, 0] if j >= 0 else 0.0
                est[b, C_SOURCE_POWER] = y12[b, j, 1] if j >= 0 else 0.0
                j = newest21[b, k + 1]
                est[b, C_SPEED] = y21[b, j, 0] if j >= 0 else 0.0
                est[b, C_POWER_REQUEST] = y21[b, j, 1] if j >= 0 else 0.0
                continue
            for d in range(2):
                # deliver the samples of direction d that arrived by t_k, in delivery order
                q = ptr[b, d]
                while q < n_order[b, d]:
                    j = order12[b, q] if d == 0 else order21[b, q]
                    a = arrival12[b, j] if d == 0 else arrival21[b, j]
                    if a > t_ns:
                        break
                    for c in range(2 * d, 2 * d + 2):
                        value = y12[b, j, c] if d == 0 else y21[b, j, c - 2]
                        comp.compensator_receive(_kernel_row(cpar, 4 * b + c), buf, 4 * b + c, value, j * dt_ns, a)
                    q += 1
                ptr[b, d] = q
            m = model_based[b]
            for c in range(4):
                model_now = math.nan
                if m >= 0:
                    if c == C_TORQUE:
                        model_now = cout1[m, Y1_TORQUE_DEMAND]
                    elif c == C_SOURCE_POWER:
                        model_now = cout1[m, Y1_SOURCE_POWER]
                    elif c == C_SPEED:
                        model_now = cout2[m, OUT_VEHICLE_SPEED]
                    else:
                        model_now = cout2[m, OUT_POWER_REQUEST]
                r = 4 * b + c
                est[b, c] = comp.compensator_estimate(_kernel_row(cpar, r), buf, r, target, model_now)
        if (k + 1) % record_every == 0:
            i = (k + 1) // record_every
            if i < n_rec:
                for b in range(batch):
                    for c in range(4):
                        rec_est[b, i, c] = est[b, c]
        if k % diag_every == 0:
            i = k // diag_every
            if i < n_diag:
                for b in range(batch):
                    if hold[b]:
                        continue  # filled from the link schedule after the loop
                    for c in range(4):
                        r = 4 * b + c
                        kind = int(cpar[r, 0])
                        rec_status[b, i, c, CS_GAIN] = buf.state[r, comp.ST_LAMBDA] if kind == comp.KIND_SLIDING else 0.0
                        rec_status[b, i, c, CS_DELAY] = buf.state[r, comp.ST_DELAY_S]
                        rec_status[b, i, c, CS_SAMPLES] = buf.counters[r, comp.CT_SAMPLES]
                        rec_status[b, i, c, CS_LATE] = buf.counters[r, comp.CT_LATE]
                        rec_status[b, i, c, CS_INVALID] = buf.counters[r, comp.CT_INVALID]


def reference_speed(experiment: Experiment) -> np.ndarray:
    """Reference speed of the experiment's cycle (segment) on the step grid [m/s].

    Returns
    -------
    numpy.ndarray
        ``v_ref(t_k)``, ``t_k = k dt`` from the segment start, ``k = 0 .. n_steps``.
    """
    from fcev_site1.cycle import load_cycle  # noqa: PLC0415

    cfg = experiment.cycle
    cycle = load_cycle(cfg.file if cfg.file is not None else cfg.name)
    dt = experiment.step_s
    start = cycle.time_s[0] if cfg.start_s is None else cfg.start_s
    end = cycle.duration_s if cfg.end_s is None else min(cfg.end_s, cycle.duration_s)
    if end - start < dt:
        raise ParameterError("cycle.end_s", cfg.end_s, "s", f"a number > cycle.start_s + step_s (cycle ends at {cycle.duration_s:g} s)")
    if start == 0.0 and end == cycle.duration_s:
        return np.ascontiguousarray(cycle.on_grid(dt)[1], dtype=np.float64)
    n = int(math.floor((end - start) / dt + 1e-9)) + 1
    return np.ascontiguousarray(cycle.speed_at(start + np.arange(n) * dt), dtype=np.float64)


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
        msg = f"run {run_id!r} not in this result; runs: {', '.join(r.id for r in self.runs)}"
        raise KeyError(msg)

    def signal(self, name: str) -> np.ndarray:
        """Recorded output by name (``site1.<output>``, ``site2.<output>``), ``(B, n_rec)``."""
        site, _, bare = name.partition(".")
        if site == "site1" and bare in SITE1_OUTPUTS:
            return self.site1[:, :, SITE1_OUTPUTS.index(bare)]
        if site == "site2" and bare in SITE2_OUTPUTS:
            return self.site2[:, :, SITE2_OUTPUTS.index(bare)]
        known = [f"site1.{n}" for n in SITE1_OUTPUTS] + [f"site2.{n}" for n in SITE2_OUTPUTS]
        msg = f"{name!r} is no output; outputs: {', '.join(known)}"
        raise KeyError(msg)

    def final(self, name: str) -> np.ndarray:
        """Final state column by name (``site1.<state>``, ``site2.<state>``), ``(B,)``."""
        site, _, bare = name.partition(".")
        if site == "site1" and bare in SITE1_STATE:
            return self.site1_state[:, SITE1_STATE.index(bare)]
        if site == "site2" and bare in SITE2_STATE:
            return self.site2_state[:, SITE2_STATE.index(bare)]
        msg = f"{name!r} is no state; states: site1.{', site1.'.join(SITE1_STATE)}, site2.{', site2.'.join(SITE2_STATE)}"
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
        link); ``unserved``: ``|∫(p_req - p_ist) dt| / ∫|p_req| dt`` at site 1; ``wheel``: ``|W_drive - W_brake - W_roll - W_aero -
        W_grade - E_kin| / (W_drive + W_brake)`` (site 2); ``faraday``:
        ``|m_H2 - (1 + f_purge) N M_H2 ∫I dt / (2F)| / m_H2``. Each ``(B,)`` [-].
    """
    s2 = result.site2_state
    source = result.total("fc_energy") + result.total("battery_energy")
    motor = s2[:, STATE_MOTOR_ELECTRICAL_ENERGY]
    bus = np.abs(source - motor) / np.maximum(np.abs(motor), 1e-12)
    unserved = np.abs(result.total("unserved_energy")) / np.maximum(result.total("requested_abs"), 1e-12)
    v = s2[:, STATE_SPEED]
    k2 = result.site2_params.kernel()
    e_kin = 0.5 * k2.mass_kg * k2.rotational_mass_factor * v * v
    lhs = s2[:, STATE_DRIVE_WORK] - s2[:, STATE_BRAKE_WORK]
    rhs = s2[:, STATE_ROLLING_WORK] + s2[:, STATE_AERO_WORK] + s2[:, STATE_GRADE_WORK] + e_kin
    wheel = np.abs(lhs - rhs) / np.maximum(np.abs(s2[:, STATE_DRIVE_WORK]) + np.abs(s2[:, STATE_BRAKE_WORK]), 1e-12)
    h2 = result.site1_state[:, S1_H2_CONSUMED]
    faraday_h2 = result.site1_params.kernel().fuel_cell.h2_kg_per_coulomb * result.total("fc_charge")
    faraday = np.abs(h2 - faraday_h2) / np.maximum(np.abs(h2), 1e-300)
    return {"bus_energy": bus, "unserved": unserved, "wheel": wheel, "faraday": faraday}


def _compensator_rows(runs: Sequence[RunConfig], dt_s: float) -> tuple[np.ndarray, list[Any]]:
    cpar = np.zeros((4 * len(runs), _NCP))
    kernels = []
    for b, run in enumerate(runs):
        for c, (site, signal) in enumerate(COMPENSATED_SIGNALS):
            kernel = run.compensator.observer_config(f"{site}.{signal}").kernel(dt_s)
            cpar[4 * b + c] = np.asarray(tuple(kernel), dtype=np.float64)
            kernels.append(kernel)
    return cpar, kernels


def _buffers(kernels: Sequence[Any]) -> Any:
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
    return buf


ProgressCallback = Callable[[int, int], None]


def link_statistics(arrival_ns: np.ndarray, dt_ns: int, times_ns: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of one direction of the link at given times (``fcev_msgs/LinkStatistics``).

    Parameters
    ----------
    arrival_ns : numpy.ndarray
        Arrival of sample ``j`` (stamp ``j * dt_ns``) [ns], ``LOST_NS`` if lost.
    dt_ns : int
        Sender step [ns].
    times_ns : numpy.ndarray
        Times of the statistics [ns], increasing.

    Returns
    -------
    dict of str to numpy.ndarray
        ``received`` (samples sent by then), ``delivered`` (arrived by then), ``lost``,
        ``gaps`` (sequence numbers missing below the newest delivered one), ``late``
        (delivered after a newer sample), ``delay_last``, ``delay_mean``,
        ``delay_min``, ``delay_max`` (over the samples delivered by then) and
        ``delay_p99`` (nearest-rank 99th percentile of the samples delivered since the
        previous time) [s]; delays are NaN while nothing has arrived.

    Notes
    -----
    A sample is late when it arrives after a sample with a higher sequence number,
    ``a_j > min_{i>j} a_i`` (it is then dropped by the receiver).
    """
    arrival = np.asarray(arrival_ns, dtype=np.int64)
    times = np.asarray(times_ns, dtype=np.int64)
    n = arrival.size
    lost_mask = arrival == LOST_NS
    order = delivery_order(arrival)
    arrived = arrival[order]
    delay_s = (arrived - order * np.int64(dt_ns)) * 1e-9
    count = np.searchsorted(arrived, times, side="right")
    received = np.minimum(n, times // dt_ns + 1)
    lost = np.concatenate(([0], np.cumsum(lost_mask)))[received]
    suffix_min = np.minimum.accumulate(np.where(lost_mask, LOST_NS, arrival)[::-1])[::-1]
    later_min = np.concatenate((suffix_min[1:], [LOST_NS]))
    late_mask = (~lost_mask[order]) & (arrived > later_min[order])
    late = np.concatenate(([0], np.cumsum(late_mask)))[count]
    newest = np.concatenate(([-1], np.maximum.accumulate(order)))[count]
    gaps = newest + 1 - count
    nan = np.full(times.size, np.nan)
    if order.size:
        cum = np.concatenate(([0.0], np.cumsum(delay_s)))
        low = np.concatenate(([np.nan], np.minimum.accumulate(delay_s)))
        high = np.concatenate(([np.nan], np.maximum.accumulate(delay_s)))
        last = np.concatenate(([np.nan], delay_s))
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(count > 0, cum[count] / np.maximum(count, 1), np.nan)
        window = np.searchsorted(times, arrived, side="left")  # statistics time that first includes it
        valid = window < times.size
        sort = np.lexsort((delay_s[valid], window[valid]))
        w_sorted = window[valid][sort]
        d_sorted = delay_s[valid][sort]
        starts = np.searchsorted(w_sorted, np.arange(times.size), side="left")
        stops = np.searchsorted(w_sorted, np.arange(times.size), side="right")
        sizes = stops - starts
        rank = starts + np.ceil(0.99 * sizes).astype(np.int64) - 1
        p99 = np.where(sizes > 0, d_sorted[np.clip(rank, 0, max(d_sorted.size - 1, 0))] if d_sorted.size else np.nan, np.nan)
        stats = {"delay_last": last[count], "delay_mean": mean, "delay_min": low[count],
                 "delay_max": high[count], "delay_p99": p99}
    else:
        stats = {key: nan.copy() for key in ("delay_last", "delay_mean", "delay_min", "delay_max", "delay_p99")}
    return {
        "received": received.astype(np.int64),
        "delivered": count.astype(np.int64),
        "lost": lost.astype(np.int64),
        "gaps": gaps.astype(np.int64),
        "late": late.astype(np.int64),
        **stats,
    }


def _hold_status(rec_status: np.ndarray, hold: np.ndarray, arrival12: np.ndarray, arrival21: np.ndarray,
                 newest12: np.ndarray, newest21: np.ndarray, dt_ns: int, diag_every: int) -> None:
    """Compensator status of the zero-order-hold runs, from the link schedule."""
    n_diag = rec_status.shape[1]
    steps = np.arange(n_diag, dtype=np.int64) * diag_every
    for b in np.flatnonzero(hold):
        for d, (arrival, newest) in enumerate(((arrival12, newest12), (arrival21, newest21))):
            stats = link_statistics(arrival[b], dt_ns, steps * dt_ns)
            j = newest[b, steps + 1]
            age = np.where(j >= 0, (arrival[b, np.maximum(j, 0)] - np.maximum(j, 0) * dt_ns) * 1e-9, np.nan)
            for c in (2 * d, 2 * d + 1):
                rec_status[b, :, c, CS_GAIN] = 0.0
                rec_status[b, :, c, CS_DELAY] = age
                rec_status[b, :, c, CS_SAMPLES] = stats["delivered"] - stats["late"]
                rec_status[b, :, c, CS_LATE] = stats["late"]
                rec_status[b, :, c, CS_INVALID] = 0.0


def simulate(
    experiment: Experiment,
    runs: Sequence[RunConfig] | None = None,
    *,
    progress: ProgressCallback | None = None,
    segments: int = 20,
) -> EngineResult:
    """Run a batch of runs of an experiment.

    Parameters
    ----------
    experiment : Experiment
        Validated experiment (cycle, step, parameters).
    runs : sequence of RunConfig, optional
        Runs to batch (default: all runs of the experiment).
    progress : callable, optional
        Called as ``progress(done_steps, n_steps)`` after each segment of the loop.
    segments : int
        Number of loop segments (granularity of ``progress``).

    Returns
    -------
    EngineResult
        Traces of the batch.
    """
    from .experiment import _load_site  # noqa: PLC0415

    runs = tuple(experiment.runs if runs is None else runs)
    if not runs:
        raise ParameterError("runs", [], "-", "at least one run")
    batch = len(runs)
    dt = experiment.step_s
    dt_ns = experiment.dt_ns
    site1_params = _load_site("site1", experiment.site1, experiment.cycle)
    site2_params = _load_site("site2", experiment.site2, experiment.cycle)
    p1 = site1_params.kernel()
    p2 = site2_params.kernel()
    v_grid = reference_speed(experiment)
    n_steps = v_grid.size - 1
    v_ref = np.concatenate((v_grid, v_grid[-1:]))  # t_{n+1} for the model copies
    record_every = round(experiment.recording_period_s / dt)
    diag_every = round(experiment.diagnostics_period_s / dt)
    n_rec = -(-n_steps // record_every)
    n_diag = -(-n_steps // diag_every)

    arrival12 = np.empty((batch, n_steps), np.int64)
    arrival21 = np.empty((batch, n_steps), np.int64)
    order12 = np.zeros((batch, n_steps), np.int64)
    order21 = np.zeros((batch, n_steps), np.int64)
    n_order = np.zeros((batch, 2), np.int64)
    for b, run in enumerate(runs):
        for arrival, order, col, direction in (
            (arrival12, order12, 0, "site1_to_site2"),
            (arrival21, order21, 1, "site2_to_site1"),
        ):
            arrival[b] = Channel(run.links[direction]).schedule(n_steps, dt_ns)
            delivered = delivery_order(arrival[b])
            order[b, : delivered.size] = delivered
            n_order[b, col] = delivered.size

    cpar, kernels = _compensator_rows(runs, dt)
    buf = _buffers(kernels)
    ptr = np.zeros((batch, 2), np.int64)
    est = np.zeros((batch, 4))
    hold = np.asarray([run.compensator.kind == "none" for run in runs], dtype=np.bool_)
    newest12 = np.empty((batch, n_steps + 1), np.int64)
    newest21 = np.empty((batch, n_steps + 1), np.int64)
    for b in range(batch):
        newest12[b] = newest_usable(arrival12[b], n_steps + 1, dt_ns)
        newest21[b] = newest_usable(arrival21[b], n_steps + 1, dt_ns)
    mb = [b for b, run in enumerate(runs) if run.compensator.kind == "model_based"]
    model_based = np.full(batch, -1, np.int64)
    model_based[mb] = np.arange(len(mb))
    copy_rows = np.asarray(mb, dtype=np.int64)
    copy2 = site2_params.initial_state(max(1, len(mb)))[: len(mb)].copy()
    copy1 = site1_params.initial_state(max(1, len(mb)))[: len(mb)].copy()
    if mb:  # advance the copies once with the initial (zero) inputs: state at t_1
        zeros = np.zeros(len(mb))
        site2_step(p2, copy2, zeros, zeros, dt, np.zeros((len(mb), NO2)))
        site1_step(p1, copy1, np.full(len(mb), v_ref[0]), np.full(len(mb), v_ref[1]), zeros, zeros, dt,
                   np.zeros((len(mb), NO1)))

    state1 = site1_params.initial_state(batch)
    state2 = site2_params.initial_state(batch)
    y12 = np.zeros((batch, n_steps, 2))
    y21 = np.zeros((batch, n_steps, 2))
    rec1 = np.zeros((batch, n_rec, NO1))
    rec2 = np.zeros((batch, n_rec, NO2))
    rec_est = np.zeros((batch, n_rec, 4))
    rec_status = np.zeros((batch, n_diag, 4, _NCS))
    totals = np.zeros((batch, _NT))

    args_static = (y12, y21, arrival12, arrival21, order12, order21, n_order, newest12, newest21, ptr,
                   hold, cpar, buf, est,
                   model_based, record_every, rec1, rec2, rec_est, diag_every, rec_status, totals)
    bounds = np.unique(np.linspace(0, n_steps, max(1, segments) + 1).round().astype(np.int64))
    compile_wall = 0.0
    loop_wall = 0.0
    first = True
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        if first and not engine_loop.signatures:
            # compile (or load from the cache) on an empty range, timed separately
            start = time.perf_counter()
            engine_loop(p1, p2, 0, 0, dt, dt_ns, v_ref, state1, state2, copy2, copy1, copy_rows, *args_static)
            compile_wall = time.perf_counter() - start
        first = False
        start = time.perf_counter()
        engine_loop(p1, p2, int(k0), int(k1), dt, dt_ns, v_ref, state1, state2, copy2, copy1, copy_rows,
                    *args_static)
        loop_wall += time.perf_counter() - start
        if progress is not None:
            progress(int(k1), n_steps)
    _hold_status(rec_status, hold, arrival12, arrival21, newest12, newest21, dt_ns, diag_every)
    return EngineResult(
        runs=runs, dt_s=dt, dt_ns=dt_ns, n_steps=n_steps, record_every=record_every, diag_every=diag_every,
        v_ref=v_grid, site1=rec1, site2=rec2, estimates=rec_est, coupling12=y12, coupling21=y21,
        arrival12=arrival12, arrival21=arrival21, status=rec_status, site1_state=state1, site2_state=state2,
        totals=totals, site1_params=site1_params, site2_params=site2_params,
        simulation_wall_s=loop_wall, compile_wall_s=compile_wall,
    )


# ----------------------------------------------------------------------------- bags
#: Topics of a bag and their message types (docs/design.md, "Bag layout").
BAG_TOPICS: tuple[tuple[str, str], ...] = (
    ("/site1/coupling/out", "fcev_msgs/msg/Site1Coupling"),
    ("/site2/coupling/in", "fcev_msgs/msg/Site1Coupling"),
    ("/site2/coupling/estimate", "fcev_msgs/msg/Site1Coupling"),
    ("/site2/coupling/out", "fcev_msgs/msg/Site2Coupling"),
    ("/site1/coupling/in", "fcev_msgs/msg/Site2Coupling"),
    ("/site1/coupling/estimate", "fcev_msgs/msg/Site2Coupling"),
    ("/site1/fuel_cell/state", "fcev_msgs/msg/FuelCellState"),
    ("/site1/battery/state", "sensor_msgs/msg/BatteryState"),
    ("/site1/battery/power", "fcev_msgs/msg/BatteryPower"),
    ("/site1/driver/state", "fcev_msgs/msg/DriverState"),
    ("/site2/motor/state", "fcev_msgs/msg/MotorState"),
    ("/site2/vehicle/state", "fcev_msgs/msg/VehicleState"),
    ("/link/statistics", "fcev_msgs/msg/LinkStatistics"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
)

_BATTERY_CONSTANTS = {
    "present": True,
    "location": "site1",
}


class _Layouts:
    """Type store and fixed CDR layouts, built once per process."""

    _instance: _Layouts | None = None

    def __init__(self) -> None:
        from .bagwriter import FixedLayout, fcev_typestore  # noqa: PLC0415

        self.typestore = fcev_typestore()
        ts = self.typestore
        self.site1_coupling = FixedLayout(ts, "fcev_msgs/msg/Site1Coupling")
        self.site2_coupling = FixedLayout(ts, "fcev_msgs/msg/Site2Coupling")
        self.fuel_cell = FixedLayout(ts, "fcev_msgs/msg/FuelCellState")
        self.battery = FixedLayout(ts, "sensor_msgs/msg/BatteryState", _BATTERY_CONSTANTS)
        self.battery_power = FixedLayout(ts, "fcev_msgs/msg/BatteryPower")
        self.driver = FixedLayout(ts, "fcev_msgs/msg/DriverState")
        self.motor = FixedLayout(ts, "fcev_msgs/msg/MotorState")
        self.vehicle = FixedLayout(ts, "fcev_msgs/msg/VehicleState")
        # both direction names have 14 characters: one layout serves both (patched per row)
        self.link = FixedLayout(ts, "fcev_msgs/msg/LinkStatistics", {"direction": "site1_to_site2"})

    @classmethod
    def get(cls) -> _Layouts:
        if cls._instance is None:
            cls._instance = cls()
        return cls._instance


def _coupling_in(layout: Any, stamps_every: int, dt_ns: int, values: np.ndarray, arrival: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relayed samples whose stamps fall on the recording grid, at their arrival.

    Samples lost or arriving after the last step (the end of the run) are not in the bag.
    """
    j = np.arange(0, values.shape[0], stamps_every, dtype=np.int64)
    a = arrival[j]
    keep = a <= (values.shape[0] - 1) * dt_ns
    j, a = j[keep], a[keep]
    order = np.argsort(a, kind="stable")
    j, a = j[order], a[order]
    names = layout.fields
    cols = [n for n in names if n not in ("header.stamp.sec", "header.stamp.nanosec", "seq")]
    data = {"header.stamp": j * dt_ns, "seq": j.astype(np.uint64)}
    for c, name in enumerate(cols):
        data[name] = values[j, c]
    return a, layout.serialize(j.size, data)


def _diagnostics(ts: Any, run: RunConfig, times_ns: np.ndarray, stats: Sequence[dict[str, np.ndarray]],
                 status: np.ndarray) -> list[bytes]:
    """``diagnostic_msgs/DiagnosticArray`` messages: link and observer health."""
    types = ts.types
    array_t = types["diagnostic_msgs/msg/DiagnosticArray"]
    status_t = types["diagnostic_msgs/msg/DiagnosticStatus"]
    kv_t = types["diagnostic_msgs/msg/KeyValue"]
    header_t = types["std_msgs/msg/Header"]
    time_t = types["builtin_interfaces/msg/Time"]
    kind = run.compensator.kind
    out: list[bytes] = []
    prev_lost = [0, 0]
    prev_delivered = [0, 0]
    for i, t in enumerate(times_ns.tolist()):
        statuses = []
        for d, direction in enumerate(("site1_to_site2", "site2_to_site1")):
            st = stats[d]
            lost = int(st["lost"][i])
            delivered = int(st["delivered"][i])
            new_lost = lost - prev_lost[d]
            new_delivered = delivered - prev_delivered[d]
            prev_lost[d], prev_delivered[d] = lost, delivered
            delay = float(st["delay_mean"][i])
            if i > 0 and new_delivered == 0:
                level, message = 1, "no sample delivered in the last period"
            elif new_lost > 0:
                level, message = 1, f"{new_lost} sample(s) lost in the last period"
            else:
                level, message = 0, f"mean delay {delay:.3f} s" if math.isfinite(delay) else "waiting for samples"
            values = [
                kv_t(key="delay_last_s", value=f"{float(st['delay_last'][i]):.6f}"),
                kv_t(key="delay_mean_s", value=f"{delay:.6f}"),
                kv_t(key="delivered", value=str(delivered)),
                kv_t(key="lost", value=str(lost)),
                kv_t(key="gaps", value=str(int(st["gaps"][i]))),
                kv_t(key="late", value=str(int(st["late"][i]))),
            ]
            statuses.append(status_t(level=level, name=f"fcev/link/{direction}", message=message,
                                     hardware_id="fcev_offline_engine", values=values))
        for site, cols in (("site2", (C_TORQUE, C_SOURCE_POWER)), ("site1", (C_SPEED, C_POWER_REQUEST))):
            gain = float(status[i, cols[0], CS_GAIN])
            delay = float(status[i, cols[0], CS_DELAY])
            product = gain * delay if math.isfinite(delay) else float("nan")
            stable = kind != "sliding" or not math.isfinite(product) or 0.0 < product < math.pi / 2
            level = 0 if stable else 1
            message = (f"{kind}, gain {gain:.4g} 1/s, delay {delay:.3f} s" if kind == "sliding"
                       else f"{kind}, delay {delay:.3f} s")
            if not stable:
                message += ": gain*delay outside (0, pi/2)"
            values = [
                kv_t(key="compensator", value=kind),
                kv_t(key="signals", value=",".join(COMPENSATED_SIGNALS[c][1] for c in cols)),
                kv_t(key="gain_per_s", value=f"{gain:.6g}"),
                kv_t(key="delay_s", value=f"{delay:.6f}"),
                kv_t(key="gain_delay_product", value=f"{product:.6g}"),
                kv_t(key="stable", value="true" if stable else "false"),
                kv_t(key="samples", value=str(int(status[i, cols[0], CS_SAMPLES]))),
                kv_t(key="late", value=str(int(status[i, cols[0], CS_LATE]))),
                kv_t(key="invalid", value=str(int(status[i, cols[0], CS_INVALID]))),
            ]
            statuses.append(status_t(level=level, name=f"fcev/observer/{site}", message=message,
                                     hardware_id="fcev_offline_engine", values=values))
        msg = array_t(header=header_t(stamp=time_t(sec=t // _NS_PER_S, nanosec=t % _NS_PER_S), frame_id=""),
                      status=statuses)
        out.append(bytes(ts.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray")))
    return out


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
    from .bagwriter import BagWriter  # noqa: PLC0415

    lay = _Layouts.get()
    run = result.runs[index]
    dt_ns = result.dt_ns
    every = result.record_every
    t_rec = result.record_times_ns
    seq = (np.arange(result.n_records, dtype=np.uint64) * np.uint64(every))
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
        "fcev.engine": "offline",
        "fcev.run_id": run.id,
        "fcev.compensator": run.compensator.kind,
        "fcev.step_s": repr(result.dt_s),
    }
    with BagWriter(Path(path), lay.typestore, custom_data=custom) as bag:
        for topic, msgtype in BAG_TOPICS:
            bag.add_topic(topic, msgtype)
        stamp = {"header.stamp": t_rec, "seq": seq}
        bag.write_fixed("/site1/coupling/out", t_rec, lay.site1_coupling.serialize(n, {
            **stamp, "torque_demand": col1["torque_demand"], "source_power": col1["source_power"]}))
        tick()
        bag.write_fixed("/site2/coupling/in", *_coupling_in(lay.site1_coupling, every, dt_ns,
                                                             result.coupling12[index], result.arrival12[index]))
        tick()
        est_stamp = {"header.stamp": t_rec[1:], "seq": seq[1:]}
        bag.write_fixed("/site2/coupling/estimate", t_rec[1:] - dt_ns, lay.site1_coupling.serialize(n - 1, {
            **est_stamp, "torque_demand": est[1:, C_TORQUE], "source_power": est[1:, C_SOURCE_POWER]}))
        tick()
        bag.write_fixed("/site2/coupling/out", t_rec, lay.site2_coupling.serialize(n, {
            **stamp, "vehicle_speed": col2["vehicle_speed"], "power_request": col2["power_request"]}))
        tick()
        bag.write_fixed("/site1/coupling/in", *_coupling_in(lay.site2_coupling, every, dt_ns,
                                                             result.coupling21[index], result.arrival21[index]))
        tick()
        bag.write_fixed("/site1/coupling/estimate", t_rec[1:] - dt_ns, lay.site2_coupling.serialize(n - 1, {
            **est_stamp, "vehicle_speed": est[1:, C_SPEED], "power_request": est[1:, C_POWER_REQUEST]}))
        tick()
        header = {"header.stamp": t_rec}
        bag.write_fixed("/site1/fuel_cell/state", t_rec, lay.fuel_cell.serialize(n, {
            **header, "stack_voltage": col1["fc_voltage"], "current": col1["fc_current"],
            "power": col1["fc_power"], "power_command": col1["fc_power_command"],
            "h2_mass_flow": col1["h2_mass_flow"], "h2_consumed": col1["h2_consumed"],
            "efficiency": col1["fc_efficiency"]}))
        tick()
        battery = battery_state_fields(result.site1_params, col1)
        bag.write_fixed("/site1/battery/state", t_rec, lay.battery.serialize(n, {
            **header, **{k: np.broadcast_to(v, (n,)) for k, v in battery.items()}}))
        tick()
        bag.write_fixed("/site1/battery/power", t_rec, lay.battery_power.serialize(n, {
            **header, "power": col1["bat_power"], "current": col1["bat_current"], "temperature": col1["bat_temperature"]}))
        tick()
        bag.write_fixed("/site1/driver/state", t_rec, lay.driver.serialize(n, {
            **header, "reference_speed": col1["reference_speed"], "torque_demand": col1["torque_demand"],
            "feedback_speed": col1["feedback_speed"]}))
        tick()
        bag.write_fixed("/site2/motor/state", t_rec, lay.motor.serialize(n, {
            **header, "torque": col2["motor_torque"], "speed": col2["motor_speed"],
            "electrical_power": col2["motor_electrical_power"], "efficiency": col2["motor_efficiency"],
            "supply_power": col2["supply_power"], "bus_energy_error": col2["bus_energy_error"]}))
        tick()
        bag.write_fixed("/site2/vehicle/state", t_rec, lay.vehicle.serialize(n, {
            **header, "speed": col2["vehicle_speed"], "acceleration": col2["acceleration"],
            "distance": col2["distance"], "brake_force": col2["brake_force"]}))
        tick()
        stats = [link_statistics(result.arrival12[index], dt_ns, t_diag),
                 link_statistics(result.arrival21[index], dt_ns, t_diag)]
        rows = []
        for d, direction in enumerate(("site1_to_site2", "site2_to_site1")):
            st = stats[d]
            payload = lay.link.serialize(n_diag, {
                "header.stamp": t_diag, "received": st["received"], "delivered": st["delivered"],
                "lost": st["lost"], "invalid": 0, "gaps": st["gaps"], "late": st["late"],
                "delay_last": st["delay_last"], "delay_mean": st["delay_mean"], "delay_min": st["delay_min"],
                "delay_max": st["delay_max"], "delay_p99": st["delay_p99"]})
            offset = lay.link.template.tobytes().find(b"site1_to_site2")
            payload[:, offset : offset + len(direction)] = np.frombuffer(direction.encode(), dtype=np.uint8)
            rows.append(payload)
        link_rows = np.stack(rows, axis=1).reshape(2 * n_diag, -1)
        bag.write_fixed("/link/statistics", np.repeat(t_diag, 2), link_rows)
        tick()
        bag.write_serialized("/diagnostics", t_diag,
                             _diagnostics(lay.typestore, run, t_diag, stats, result.status[index]))
        tick()


# ------------------------------------------------------------------------ experiments
#: Events passed to the progress callback of :func:`run_experiment`.
EVENTS = ("simulate", "bag", "done")

Progress = Callable[[str, str, int, int], None]


def run_summary(result: EngineResult, index: int) -> dict[str, Any]:
    """Headline numbers of one run (the manifest entry's ``summary``).

    Returns
    -------
    dict
        ``distance_m`` [m], ``h2_consumed_g`` [g], ``fc_energy_kj``, ``battery_energy_kj``
        [kJ], ``final_soc`` [-], ``simulated_s`` [s] and the relative ``balance`` errors of
        :func:`balance_errors`.
    """
    errors = balance_errors(result)
    return {
        "distance_m": float(result.final("site2.distance")[index]),
        "h2_consumed_g": float(result.final("site1.h2_consumed")[index] * 1e3),
        "fc_energy_kj": float(result.total("fc_energy")[index] / 1e3),
        "battery_energy_kj": float(result.total("battery_energy")[index] / 1e3),
        "final_soc": float(result.final("site1.soc")[index]),
        "simulated_s": result.n_steps * result.dt_s,
        "balance": {key: float(value[index]) for key, value in errors.items()},
    }


def _manifest_entry(experiment: Experiment, run: RunConfig, wall_time_s: float,
                    summary: dict[str, Any] | None = None) -> dict[str, Any]:
    entry = {
        "id": run.id,
        "delay_s": run.delay_s,
        "compensator": run.compensator.kind,
        "lambda": run.compensator.lambda_per_s,
        "seed": run.seed,
        "bag": f"bags/{run.id}",
        "wall_time_s": round(float(wall_time_s), 6),
        "config": experiment.resolved(run),
    }
    if summary is not None:
        entry["summary"] = summary
    return entry


def _summary_rows(entries: Sequence[dict[str, Any]], out: Path) -> list[tuple[str, ...]]:
    """Rows of the command line's summary table."""
    _ = out
    rows = []
    for e in entries:
        s = e.get("summary", {})

        def num(key: str, scale: float = 1.0, fmt: str = "{:.3f}", s: dict[str, Any] = s) -> str:
            return fmt.format(s[key] * scale) if key in s else "-"

        rows.append((
            e["id"], f"{e['delay_s']['site1_to_site2']:g}", f"{e['delay_s']['site2_to_site1']:g}",
            e["compensator"], f"{e['lambda']:g}", num("distance_m", 1e-3), num("h2_consumed_g", fmt="{:.2f}"),
            num("final_soc", fmt="{:.4f}"), f"{e['wall_time_s']:.2f}",
        ))
    return rows


def write_manifest(out_dir: str | os.PathLike[str], entries: Sequence[dict[str, Any]]) -> Path:
    """Write ``<out>/manifest.json`` atomically (temporary file, then rename).

    Parameters
    ----------
    out_dir : path-like
        Results directory.
    entries : sequence of dict
        Run entries (see ``docs/design.md``, "Bag layout").

    Returns
    -------
    pathlib.Path
        Path of the manifest.
    """
    import json  # noqa: PLC0415

    path = Path(out_dir) / "manifest.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"runs": list(entries)}, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_manifest(out_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Run entries of ``<out>/manifest.json`` (empty if there is none)."""
    import json  # noqa: PLC0415

    path = Path(out_dir) / "manifest.json"
    if not path.is_file():
        return []
    return list(json.loads(path.read_text(encoding="utf-8")).get("runs", []))


def _batch_runs(experiment: Experiment, runs: Sequence[RunConfig], out_dir: Path,
                emit: Callable[[tuple[Any, ...]], None]) -> None:
    """Simulate a batch and write its bags; ``emit`` receives the progress events."""
    ids = [run.id for run in runs]

    def sim_progress(done: int, total: int) -> None:
        for run_id in ids:
            emit(("simulate", run_id, done, total))

    result = simulate(experiment, runs, progress=sim_progress)
    share = result.simulation_wall_s / len(runs)
    for index, run in enumerate(result.runs):
        start = time.perf_counter()
        write_bag(result, index, out_dir / "bags" / run.id,
                  progress=lambda done, total, rid=run.id: emit(("bag", rid, done, total)))
        wall = share + time.perf_counter() - start
        emit(("done", run.id, _manifest_entry(experiment, run, wall, run_summary(result, index)),
              result.compile_wall_s))


_QUEUE: Any = None


def _init_worker(queue: Any) -> None:
    global _QUEUE  # noqa: PLW0603
    _QUEUE = queue


def _worker(experiment: Experiment, run_ids: Sequence[str], out_dir: str) -> None:
    _batch_runs(experiment, [experiment.run(r) for r in run_ids], Path(out_dir), _QUEUE.put)


def _split(runs: Sequence[RunConfig], jobs: int) -> list[list[RunConfig]]:
    """Spread the runs over ``jobs`` batches, mixing cheap (hold) and costly runs."""
    ranked = sorted(runs, key=lambda r: r.compensator.kind == "none")
    batches: list[list[RunConfig]] = [[] for _ in range(min(jobs, len(runs)))]
    for i, run in enumerate(ranked):
        batches[i % len(batches)].append(run)
    return [b for b in batches if b]


def run_experiment(
    experiment: Experiment,
    out_dir: str | os.PathLike[str],
    *,
    jobs: int = 1,
    resume: bool = False,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Run every run of an experiment and write ``<out>/manifest.json`` and the bags.

    Parameters
    ----------
    experiment : Experiment
        Validated experiment.
    out_dir : path-like
        Results directory (``manifest.json``, ``bags/<id>/``, ``report/``).
    jobs : int
        Worker processes; the runs are split into ``jobs`` batches.
    resume : bool
        Keep the runs of an existing manifest whose resolved configuration is unchanged
        and run the others; without it an existing manifest is an error.
    progress : callable, optional
        ``progress(event, run_id, done, total)`` with ``event`` in :data:`EVENTS`; for
        ``done``, ``done`` is the manifest entry and ``total`` the compile time [s].

    Returns
    -------
    list of dict
        The manifest entries, in experiment order.

    Raises
    ------
    ExperimentError
        ``out_dir`` holds a manifest and ``resume`` is false.
    KeyboardInterrupt
        Re-raised after the finished runs are kept, a consistent manifest is written
        and the bag directories of unfinished runs are removed.

    Notes
    -----
    The manifest is rewritten atomically after every finished run, so it always lists
    exactly the complete bags. ``wall_time_s`` of a run is its share of its batch's time
    loop plus the time to write its bag.
    """
    import multiprocessing  # noqa: PLC0415
    import shutil  # noqa: PLC0415
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: PLC0415

    from .errors import ExperimentError  # noqa: PLC0415

    out = Path(out_dir)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError("jobs", jobs, "-", "an integer >= 1")
    previous = read_manifest(out) if out.exists() else []
    if (out / "manifest.json").exists() and not resume:
        msg = f"{out / 'manifest.json'} exists: use another --out directory or --resume"
        raise ExperimentError(msg)
    order = {run.id: i for i, run in enumerate(experiment.runs)}
    entries: dict[str, dict[str, Any]] = {}
    for entry in previous:
        run_id = entry.get("id")
        if run_id in order and (out / entry.get("bag", "")).is_dir() \
                and entry.get("config") == _jsonable(experiment.resolved(experiment.run(run_id))):
            entries[run_id] = entry
    todo = [run for run in experiment.runs if run.id not in entries]
    (out / "bags").mkdir(parents=True, exist_ok=True)
    (out / "report").mkdir(exist_ok=True)
    for run in todo:
        shutil.rmtree(out / "bags" / run.id, ignore_errors=True)
    write_manifest(out, sorted(entries.values(), key=lambda e: order[e["id"]]))

    def handle(event: tuple[Any, ...]) -> None:
        kind, run_id, done, total = event
        if kind == "done":
            entries[run_id] = done
            write_manifest(out, sorted(entries.values(), key=lambda e: order[e["id"]]))
        if progress is not None:
            progress(kind, run_id, done, total)

    try:
        if not todo:
            return sorted(entries.values(), key=lambda e: order[e["id"]])
        batches = _split(todo, jobs)
        if len(batches) == 1:
            _batch_runs(experiment, batches[0], out, handle)
        else:
            ctx = multiprocessing.get_context("fork")
            queue = ctx.Queue()
            with ProcessPoolExecutor(len(batches), mp_context=ctx, initializer=_init_worker,
                                     initargs=(queue,)) as pool:
                futures = {pool.submit(_worker, experiment, [r.id for r in b], str(out)) for b in batches}
                try:
                    pending = set(futures)
                    while pending:
                        _drain(queue, handle)
                        _, pending = wait(pending, timeout=0.05, return_when=FIRST_COMPLETED)
                    _drain(queue, handle)
                    for future in futures:
                        future.result()
                except BaseException:
                    _drain(queue, handle)
                    pool.shutdown(wait=True, cancel_futures=True)
                    _drain(queue, handle)
                    raise
    finally:
        for run in experiment.runs:
            if run.id not in entries:
                shutil.rmtree(out / "bags" / run.id, ignore_errors=True)
        write_manifest(out, sorted(entries.values(), key=lambda e: order[e["id"]]))
    return sorted(entries.values(), key=lambda e: order[e["id"]])


def _drain(queue: Any, handle: Callable[[tuple[Any, ...]], None]) -> None:
    import queue as queue_module  # noqa: PLC0415

    while True:
        try:
            event = queue.get_nowait()
        except queue_module.Empty:
            return
        except (EOFError, OSError):
            return
        handle(event)


def _jsonable(value: Any) -> Any:
    import json  # noqa: PLC0415

    return json.loads(json.dumps(value, allow_nan=True))

"""The engine's compiled time loop and the buffers it works on, one NamedTuple per concern.

:func:`engine_loop` advances a batch of ``B`` coupled runs by whole steps. Its arrays are
bundled by concern, like :class:`fcev_observer.compensators.CompensatorBuffers`:

* :class:`Sites`: the step grid and both sites' states, outputs and inputs;
* :class:`Links`: both directions of the link stacked on axis 0 (``0``: site 1 to
  site 2, ``1``: site 2 to site 1), the samples sent and their schedule;
* :class:`Copies`: the model copies of the ``model_based`` runs
  (:mod:`fcev_observer.model_copy`);
* :class:`Compensation`: one compensator per received signal;
* :class:`Recording`: what is kept for the bags and the physics checks.

Each block of a step is an njit function of its own (:func:`step_sites`,
:func:`send_samples`, :func:`accumulate_totals`, :func:`record_outputs`,
:func:`step_copies`, :func:`compensate`, :func:`record_estimates`,
:func:`record_status`), callable and testable alone. The semantics of a step are in
:mod:`fcev_bringup.engine`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from fcev_observer import compensators as comp
from fcev_observer.model_copy import CopyBuffers, advance_site1_copy, advance_site2_copy
from fcev_site1.site import (
    Y1_BAT_POWER,
    Y1_FC_CURRENT,
    Y1_FC_POWER,
    Y1_POWER_REQUEST,
    Y1_SOURCE_POWER,
    Y1_TORQUE_DEMAND,
    Y1_UNSERVED_POWER,
    site1_step,
)
from fcev_site2.site import OUT_POWER_REQUEST, OUT_VEHICLE_SPEED, site2_step

__all__ = [
    "COMPENSATED_SIGNALS",
    "COMPENSATOR_STATUS",
    "N_KERNEL_PARAMS",
    "TOTALS",
    "Compensation",
    "Copies",
    "Links",
    "Recording",
    "Sites",
    "accumulate_totals",
    "compensate",
    "engine_loop",
    "kernel_row",
    "record_estimates",
    "record_outputs",
    "record_status",
    "send_samples",
    "step_copies",
    "step_sites",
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
N_SIGNALS = len(COMPENSATED_SIGNALS)

#: Compensator status recorded every diagnostics period, per signal.
COMPENSATOR_STATUS: tuple[str, ...] = ("gain", "delay", "samples", "late", "invalid")
(CS_GAIN, CS_DELAY, CS_SAMPLES, CS_LATE, CS_INVALID) = range(5)
N_STATUS = len(COMPENSATOR_STATUS)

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
(T_FC_CHARGE, T_FC_ENERGY, T_BAT_ENERGY, T_REQUESTED, T_SOURCE, T_UNSERVED,
 T_REQUESTED_ABS) = range(7)
N_TOTALS = len(TOTALS)

#: Columns of a row of compensator kernel parameters (:func:`kernel_row`).
N_KERNEL_PARAMS = len(comp.CompensatorKernel._fields)


class Sites(NamedTuple):
    """Step grid and both sites of a batch of ``B`` runs.

    Attributes
    ----------
    dt : float
        Step [s].
    dt_ns : int
        Step [ns].
    v_ref : numpy.ndarray
        Reference speed at ``t_k``, ``k = 0 .. n_steps + 1`` [m/s] (the last value held).
    state1, state2 : numpy.ndarray
        Site states ``(B, NS1)``, ``(B, NS2)``; advanced in place.
    out1, out2 : numpy.ndarray
        Outputs of the current step ``(B, NO1)``, ``(B, NO2)``.
    v_now, v_next : numpy.ndarray
        Site 1's reference speed inputs ``(B,)`` [m/s].
    rx_speed, rx_preq, rx_torque, rx_power : numpy.ndarray
        The received (estimated) signals the sites use ``(B,)``.
    """

    dt: float
    dt_ns: int
    v_ref: np.ndarray
    state1: np.ndarray
    state2: np.ndarray
    out1: np.ndarray
    out2: np.ndarray
    v_now: np.ndarray
    v_next: np.ndarray
    rx_speed: np.ndarray
    rx_preq: np.ndarray
    rx_torque: np.ndarray
    rx_power: np.ndarray


class Links(NamedTuple):
    """Both link directions, stacked on axis 0 (``d = 0``: site 1 to site 2, ``1``: back).

    Attributes
    ----------
    sent : numpy.ndarray
        Coupling samples sent at every step ``(2, B, n_steps, 2)``: site 1's (torque
        demand, source power) and site 2's (vehicle speed, power request); written.
    arrival : numpy.ndarray
        Arrival times from the link schedule [ns], int64 ``(2, B, n_steps)``.
    order : numpy.ndarray
        Delivery order (indices of the delivered samples by arrival), int64
        ``(2, B, n_steps)``.
    n_order : numpy.ndarray
        Delivered samples per direction and run, int64 ``(2, B)``.
    newest : numpy.ndarray
        Newest sample usable at each step (``fcev_observer.link.newest_usable``), int64
        ``(2, B, n_steps + 1)``, ``-1`` before the first arrival.
    ptr : numpy.ndarray
        Next position in the delivery order per direction and run, int64 ``(2, B)``.
    """

    sent: np.ndarray
    arrival: np.ndarray
    order: np.ndarray
    n_order: np.ndarray
    newest: np.ndarray
    ptr: np.ndarray


class Copies(NamedTuple):
    """Model copies of the ``M`` runs with compensator ``model_based``.

    Attributes
    ----------
    run : numpy.ndarray
        Batch row of each copy, int64 ``(M,)``.
    index : numpy.ndarray
        Copy of each run, ``-1`` if none, int64 ``(B,)``.
    of_site2 : CopyBuffers
        Copies of the site-2 kernel at site 1 (predict speed and power request).
    of_site1 : CopyBuffers
        Copies of the site-1 kernel at site 2 (predict torque demand and source power).
    """

    run: np.ndarray
    index: np.ndarray
    of_site2: CopyBuffers
    of_site1: CopyBuffers


class Compensation(NamedTuple):
    """One compensator per received signal and run; buffer row ``4*b + c``.

    Attributes
    ----------
    hold : numpy.ndarray
        True for the runs with compensator ``none``, bool ``(B,)``: their estimate is
        the zero-order hold of the newest usable sample, read from ``Links.newest`` (the
        value the compensator kernel's ``none`` gives, without the call).
    params : numpy.ndarray
        Compensator kernel parameters per buffer row, ``(4B, N_KERNEL_PARAMS)``.
    buffers : CompensatorBuffers
        Compensator state, ``4B`` rows.
    estimate : numpy.ndarray
        Estimates for the current step per run and signal ``(B, 4)``; updated.
    """

    hold: np.ndarray
    params: np.ndarray
    buffers: comp.CompensatorBuffers
    estimate: np.ndarray


class Recording(NamedTuple):
    """What a batch keeps: outputs, estimates and status on their grids, and integrals.

    Attributes
    ----------
    record_every : int
        Steps between recorded outputs.
    site1, site2 : numpy.ndarray
        Recorded outputs ``(B, n_rec, NO1)``, ``(B, n_rec, NO2)`` at ``t_k``,
        ``k % record_every == 0``.
    estimates : numpy.ndarray
        Recorded estimates ``(B, n_rec, 4)`` for ``t_k`` on the recording grid.
    diag_every : int
        Steps between compensator status records.
    status : numpy.ndarray
        Compensator status ``(B, n_diag, 4, 5)`` at ``t_k``, ``k % diag_every == 0``,
        columns :data:`COMPENSATOR_STATUS`.
    totals : numpy.ndarray
        Run integrals ``(B, 7)``, columns :data:`TOTALS`; accumulated.
    """

    record_every: int
    site1: np.ndarray
    site2: np.ndarray
    estimates: np.ndarray
    diag_every: int
    status: np.ndarray
    totals: np.ndarray


@numba.njit(cache=True)
def kernel_row(params, r):
    """Compensator kernel parameters of buffer row ``r`` (stored as floats).

    The row holds the fields of ``CompensatorKernel`` in order; a field added to the
    kernel without a column here fails to compile rather than being left out.
    """
    a = params[r]
    return comp.CompensatorKernel(
        int(a[0]), a[1], int(a[2]), a[3], int(a[4]), int(a[5]),
        a[6], a[7], a[8], a[9], int(a[10]), int(a[11]),
    )


@numba.njit(cache=True, inline="always")
def step_sites(p1, p2, k, s, est):
    """Step both sites at step ``k`` with the estimates ``est`` ``(B, 4)`` as their inputs."""
    for b in range(s.state1.shape[0]):
        s.v_now[b] = s.v_ref[k]
        s.v_next[b] = s.v_ref[k + 1]
        s.rx_torque[b] = est[b, C_TORQUE]
        s.rx_power[b] = est[b, C_SOURCE_POWER]
        s.rx_speed[b] = est[b, C_SPEED]
        s.rx_preq[b] = est[b, C_POWER_REQUEST]
    site1_step(p1, s.state1, s.v_now, s.v_next, s.rx_speed, s.rx_preq, s.dt, s.out1)
    site2_step(p2, s.state2, s.rx_torque, s.rx_power, s.dt, s.out2)


@numba.njit(cache=True, inline="always")
def send_samples(k, s, links):
    """Both sites' coupling samples of step ``k`` into ``links.sent``."""
    for b in range(s.out1.shape[0]):
        links.sent[0, b, k, 0] = s.out1[b, Y1_TORQUE_DEMAND]
        links.sent[0, b, k, 1] = s.out1[b, Y1_SOURCE_POWER]
        links.sent[1, b, k, 0] = s.out2[b, OUT_VEHICLE_SPEED]
        links.sent[1, b, k, 1] = s.out2[b, OUT_POWER_REQUEST]


@numba.njit(cache=True, inline="always")
def accumulate_totals(s, totals):
    """Add this step's integrands times ``dt`` to the run integrals (:data:`TOTALS`)."""
    dt = s.dt
    for b in range(s.out1.shape[0]):
        p_req = s.out1[b, Y1_POWER_REQUEST]
        totals[b, T_FC_CHARGE] += s.out1[b, Y1_FC_CURRENT] * dt
        totals[b, T_FC_ENERGY] += s.out1[b, Y1_FC_POWER] * dt
        totals[b, T_BAT_ENERGY] += s.out1[b, Y1_BAT_POWER] * dt
        totals[b, T_REQUESTED] += p_req * dt
        totals[b, T_SOURCE] += s.out1[b, Y1_SOURCE_POWER] * dt
        totals[b, T_UNSERVED] += s.out1[b, Y1_UNSERVED_POWER] * dt
        totals[b, T_REQUESTED_ABS] += abs(p_req) * dt


@numba.njit(cache=True, inline="always")
def record_outputs(k, s, rec):
    """Keep the outputs of step ``k`` if it is on the recording grid."""
    if k % rec.record_every != 0:
        return
    i = k // rec.record_every
    for b in range(s.out1.shape[0]):
        for c in range(s.out1.shape[1]):
            rec.site1[b, i, c] = s.out1[b, c]
        for c in range(s.out2.shape[1]):
            rec.site2[b, i, c] = s.out2[b, c]


@numba.njit(cache=True, inline="always")
def step_copies(p1, p2, k, s, copies):
    """Advance the model copies with the local outputs of step ``k`` (outputs for ``t_{k+1}``)."""
    n_copy = copies.run.shape[0]
    if n_copy == 0:
        return
    for m in range(n_copy):
        b = copies.run[m]
        copies.of_site2.u1[m] = s.out1[b, Y1_TORQUE_DEMAND]
        copies.of_site2.u2[m] = s.out1[b, Y1_SOURCE_POWER]
        copies.of_site1.u1[m] = s.out2[b, OUT_VEHICLE_SPEED]
        copies.of_site1.u2[m] = s.out2[b, OUT_POWER_REQUEST]
    advance_site2_copy(p2, copies.of_site2, s.dt)
    advance_site1_copy(p1, copies.of_site1, s.v_ref, k, s.dt)


@numba.njit(cache=True, inline="always")
def _model_now(copies, m, c):
    """Model copy ``m``'s prediction of signal ``c`` for the next step (NaN without a copy)."""
    if m < 0:
        return math.nan
    if c == C_TORQUE:
        return copies.of_site1.out[m, Y1_TORQUE_DEMAND]
    if c == C_SOURCE_POWER:
        return copies.of_site1.out[m, Y1_SOURCE_POWER]
    if c == C_SPEED:
        return copies.of_site2.out[m, OUT_VEHICLE_SPEED]
    return copies.of_site2.out[m, OUT_POWER_REQUEST]


@numba.njit(cache=True, inline="always")
def compensate(k, dt_ns, links, copies, cs):
    """Hand over the samples arrived by ``t_k``; estimates for ``t_{k+1}`` into ``cs.estimate``."""
    t_ns = k * dt_ns
    target = t_ns + dt_ns
    est = cs.estimate
    for b in range(est.shape[0]):
        if cs.hold[b]:
            # compensator "none": zero-order hold of the newest arrived sample
            for d in range(2):
                j = links.newest[d, b, k + 1]
                est[b, 2 * d] = links.sent[d, b, j, 0] if j >= 0 else 0.0
                est[b, 2 * d + 1] = links.sent[d, b, j, 1] if j >= 0 else 0.0
            continue
        for d in range(2):
            # deliver the samples of direction d that arrived by t_k, in delivery order
            q = links.ptr[d, b]
            while q < links.n_order[d, b]:
                j = links.order[d, b, q]
                a = links.arrival[d, b, j]
                if a > t_ns:
                    break
                for c in range(2 * d, 2 * d + 2):
                    r = N_SIGNALS * b + c
                    comp.compensator_receive(kernel_row(cs.params, r), cs.buffers, r,
                                             links.sent[d, b, j, c - 2 * d], j * dt_ns, a)
                q += 1
            links.ptr[d, b] = q
        m = copies.index[b]
        for c in range(N_SIGNALS):
            r = N_SIGNALS * b + c
            est[b, c] = comp.compensator_estimate(kernel_row(cs.params, r), cs.buffers, r, target,
                                                  _model_now(copies, m, c))


@numba.njit(cache=True, inline="always")
def record_estimates(k, est, rec):
    """Keep the estimates for ``t_{k+1}`` if that time is on the recording grid."""
    if (k + 1) % rec.record_every != 0:
        return
    i = (k + 1) // rec.record_every
    if i >= rec.estimates.shape[1]:
        return
    for b in range(est.shape[0]):
        for c in range(N_SIGNALS):
            rec.estimates[b, i, c] = est[b, c]


@numba.njit(cache=True, inline="always")
def record_status(k, cs, rec):
    """Keep the compensator status at step ``k`` if it is on the diagnostics grid.

    The runs with compensator ``none`` are filled from the link schedule after the loop.
    """
    if k % rec.diag_every != 0:
        return
    i = k // rec.diag_every
    if i >= rec.status.shape[1]:
        return
    buf = cs.buffers
    for b in range(cs.hold.shape[0]):
        if cs.hold[b]:
            continue
        for c in range(N_SIGNALS):
            r = N_SIGNALS * b + c
            kind = int(cs.params[r, 0])
            st = rec.status[b, i, c]
            st[CS_GAIN] = buf.state[r, comp.ST_LAMBDA] if kind == comp.KIND_SLIDING else 0.0
            st[CS_DELAY] = buf.state[r, comp.ST_DELAY_S]
            st[CS_SAMPLES] = buf.counters[r, comp.CT_SAMPLES]
            st[CS_LATE] = buf.counters[r, comp.CT_LATE]
            st[CS_INVALID] = buf.counters[r, comp.CT_INVALID]


@numba.njit(cache=True)
def engine_loop(p1, p2, k_start, k_stop, sites, links, copies, cs, rec):
    """Advance a batch of coupled runs from step ``k_start`` to ``k_stop`` (exclusive).

    Parameters
    ----------
    p1, p2 : Site1Kernel, Site2Kernel
        Kernel parameters shared by the batch.
    k_start, k_stop : int
        Steps to run.
    sites : Sites
        Step grid and site states; advanced.
    links : Links
        Link schedule; the samples sent and the delivery pointers are written.
    copies : Copies
        Model copies; advanced.
    cs : Compensation
        Compensators and the estimates; updated.
    rec : Recording
        Recorded outputs, estimates, status and integrals; written.
    """
    for k in range(k_start, k_stop):
        step_sites(p1, p2, k, sites, cs.estimate)
        send_samples(k, sites, links)
        accumulate_totals(sites, rec.totals)
        record_outputs(k, sites, rec)
        step_copies(p1, p2, k, sites, copies)
        compensate(k, sites.dt_ns, links, copies, cs)
        record_estimates(k, cs.estimate, rec)
        record_status(k, cs, rec)

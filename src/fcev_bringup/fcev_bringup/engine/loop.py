# SPDX-License-Identifier: Apache-2.0
"""The engine's compiled time loop and the buffers it works on, one NamedTuple per concern.

:func:`engine_loop` advances a batch of ``B`` coupled runs by whole steps. Its arrays are
bundled by concern, like :class:`fcev_observer.compensators.CompensatorBuffers`:

* :class:`Sites`: the step grid and both sites' states, outputs and inputs;
* :class:`Links`: both directions of the link stacked on axis 0 (``0``: site 1 to
  site 2, ``1``: site 2 to site 1), the samples sent and their schedule;
* :class:`Copies`: the model copies of the ``model_based`` runs
  (:mod:`fcev_observer.model_copy`);
* :class:`Compensation`: one compensator per received signal;
* :class:`Recording`: what is kept for the bags and the physics checks;
* :class:`Rigs`: the components that are rigs (``docs/design.md``, "Rig seam"): the rig
  physics of :mod:`fcev_rig.model` (noise off) and the measurement each site step uses.

Each bundle is built and checked on its own (:mod:`fcev_bringup.engine.simulate`:
``links``, ``compensation``, ``copies``); the loop reads their arrays once per call and
runs the steps, whose semantics are in :mod:`fcev_bringup.engine`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

from fcev_common.contract import DIRECTIONS
from fcev_observer import compensators as comp
from fcev_observer.model_copy import CopyBuffers, advance_site1_copy, advance_site2_copy
from fcev_rig.battery import (
    BATTERY_RIG_OUTPUTS,
    BatteryRigKernel,
    BatteryRigParams,
    battery_rig_step,
)
from fcev_rig.model import RIG_OUTPUTS, RigKernel, RigParams, rig_step
from fcev_rig.motor import MOTOR_RIG_OUTPUTS, MotorRigKernel, MotorRigParams, motor_rig_step
from fcev_rig.road_load import (
    ROAD_LOAD_RIG_OUTPUTS,
    RoadLoadRigKernel,
    RoadLoadRigParams,
    road_load_rig_step,
)
from fcev_site1.site import (
    Y1_BAT_POWER,
    Y1_FC_CURRENT,
    Y1_FC_POWER,
    Y1_FC_POWER_SETPOINT,
    Y1_POWER_REQUEST,
    Y1_SOURCE_POWER,
    Y1_TORQUE_DEMAND,
    Y1_UNSERVED_POWER,
    site1_battery_rig_step,
    site1_rig_step,
    site1_step,
)
from fcev_site2.site import (
    OUT_POWER_REQUEST,
    OUT_VEHICLE_SPEED,
    site2_rig_step,
    site2_road_load_step,
    site2_step,
)

__all__ = [
    'COMPENSATED_SIGNALS',
    'COMPENSATOR_STATUS',
    'N_KERNEL_PARAMS',
    'TOTALS',
    'Compensation',
    'Copies',
    'Links',
    'Recording',
    'Rigs',
    'Sites',
    'engine_loop',
    'kernel_row',
    'rig_buffers',
]

#: Received signals, one compensator each: (receiving site, name), direction by direction
#: (site 2 receives torque demand and source power, site 1 vehicle speed and power request).
#: Rows of the compensator buffers are ``4*b + c`` for run ``b`` and signal ``c``.
COMPENSATED_SIGNALS: tuple[tuple[str, str], ...] = tuple(
    (d.receiver, name) for d in DIRECTIONS for name in d.fields
)
C_TORQUE, C_SOURCE_POWER, C_SPEED, C_POWER_REQUEST = range(4)
N_SIGNALS = len(COMPENSATED_SIGNALS)

#: Compensator status recorded every diagnostics period, per signal.
COMPENSATOR_STATUS: tuple[str, ...] = ('gain', 'delay', 'samples', 'late', 'invalid')
(CS_GAIN, CS_DELAY, CS_SAMPLES, CS_LATE, CS_INVALID) = range(5)
N_STATUS = len(COMPENSATOR_STATUS)

#: Integrals over the whole run at full resolution (rectangle rule, sum of ``x_k dt``).
TOTALS: tuple[str, ...] = (
    'fc_charge',  # ∫ I_fc dt [C]
    'fc_energy',  # ∫ P_fc dt [J]
    'battery_energy',  # ∫ P_bat dt [J], + discharged
    'requested_energy',  # ∫ p_req dt as used by site 1's ECU [J]
    'source_energy',  # ∫ p_ist dt [J]
    'unserved_energy',  # ∫ (p_req - p_ist) dt [J]
    'requested_abs',  # ∫ |p_req| dt [J]
)
(T_FC_CHARGE, T_FC_ENERGY, T_BAT_ENERGY, T_REQUESTED, T_SOURCE, T_UNSERVED, T_REQUESTED_ABS) = (
    range(7)
)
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
    site2_kernel, site1_kernel : Site2Kernel, Site1Kernel
        Parameters of the copies (the sites' own, or a mismatch of the experiment's).
    """

    run: np.ndarray
    index: np.ndarray
    of_site2: CopyBuffers
    of_site1: CopyBuffers
    site2_kernel: Any
    site1_kernel: Any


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


class Rigs(NamedTuple):
    """The components of a batch that are rigs (all runs alike).

    Attributes
    ----------
    fuel_cell : bool
        Site 1's fuel cell is a rig: site 1 steps :func:`fcev_site1.site.site1_rig_step`
        with the rig's measurement of the previous step, and the rig steps after it with
        this step's set-point (the lock-step exchange: command lag 0, measurement lag 1).
    kernel : RigKernel
        The fuel cell rig's kernel parameters (its own stack and actuator).
    state : numpy.ndarray
        Rig state ``(B, len(RIG_STATE))``; advanced.
    command : numpy.ndarray
        Set-point sent this step ``(B,)`` [W].
    out : numpy.ndarray
        Rig outputs of this step ``(B, len(RIG_OUTPUTS))``.
    measured : numpy.ndarray
        Measurement the next site step uses ``(B, len(RIG_OUTPUTS))`` (zeros before the
        first, as the site's measurement gate holds).
    record : numpy.ndarray
        Rig outputs on the recording grid ``(B, n_rec, len(RIG_OUTPUTS))`` (the
        measurement topic); zero rows without a rig.
    motor : bool
        Site 2's motors are a rig: site 2 steps :func:`fcev_site2.site.site2_rig_step`
        with the rig's measurement of the previous step, and the rig steps after it with
        this step's command (torque set-point, shaft speed), the same exchange.
    motor_kernel : MotorRigKernel
        The motor rig's kernel parameters (its own motors and actuator).
    motor_state, motor_command, motor_out, motor_measured : numpy.ndarray
        As ``state``, ``command`` (here ``(B, 2)``), ``out`` and ``measured`` for the
        motor rig (``fcev_rig.motor.MOTOR_RIG_OUTPUTS`` columns).
    battery : bool
        Site 1's battery pack is a rig (a battery cycler): site 1 steps
        :func:`fcev_site1.site.site1_battery_rig_step` (with the fuel cell's measurement
        too when that is a rig) with the cycler's measurement of the previous step, and
        the rig steps after it with this step's power set-point, the same exchange.
    battery_kernel : BatteryRigKernel
        The battery rig's kernel parameters (its own pack, power loop and chamber).
    battery_state, battery_command, battery_out, battery_measured, battery_record
        As ``state``, ``command``, ``out``, ``measured`` and ``record`` for the battery
        rig (``fcev_rig.battery.BATTERY_RIG_OUTPUTS`` columns).
    road_load : bool
        Site 2's road load is a rig (a chassis dynamometer): site 2 steps
        :func:`fcev_site2.site.site2_road_load_step` with the rig's speed of the previous
        step (and the motor rig's measurement, if the motors are a rig too), and the rig
        steps after it with this step's wheel torque, the same exchange.
    road_load_kernel : RoadLoadRigKernel
        The dynamometer's kernel parameters (its own vehicle and actuator).
    road_load_state, road_load_command, road_load_out, road_load_measured : numpy.ndarray
        As ``state``, ``command`` (``(B,)`` [N*m]), ``out`` and ``measured`` for the
        dynamometer (``fcev_rig.road_load.ROAD_LOAD_RIG_OUTPUTS`` columns).
    """

    fuel_cell: bool
    kernel: RigKernel
    state: np.ndarray
    command: np.ndarray
    out: np.ndarray
    measured: np.ndarray
    record: np.ndarray
    motor: bool
    motor_kernel: MotorRigKernel
    motor_state: np.ndarray
    motor_command: np.ndarray
    motor_out: np.ndarray
    motor_measured: np.ndarray
    battery: bool
    battery_kernel: BatteryRigKernel
    battery_state: np.ndarray
    battery_command: np.ndarray
    battery_out: np.ndarray
    battery_measured: np.ndarray
    battery_record: np.ndarray
    road_load: bool
    road_load_kernel: RoadLoadRigKernel
    road_load_state: np.ndarray
    road_load_command: np.ndarray
    road_load_out: np.ndarray
    road_load_measured: np.ndarray


def rig_buffers(
    fuel_cell: RigParams | None,
    batch: int,
    n_rec: int,
    motor: MotorRigParams | None = None,
    battery: BatteryRigParams | None = None,
    road_load: RoadLoadRigParams | None = None,
) -> Rigs:
    """:class:`Rigs` of a batch: ``fuel_cell``, ``motor``, ``battery`` and ``road_load``
    the rigs' parameters, ``None`` for the model."""
    battery_params = BatteryRigParams() if battery is None else battery
    n_battery_out = len(BATTERY_RIG_OUTPUTS)
    n_battery_rec = 0 if battery is None else n_rec
    active = fuel_cell is not None
    params = fuel_cell if active else RigParams()
    n_out = len(RIG_OUTPUTS)
    motor_params = MotorRigParams() if motor is None else motor
    n_motor_out = len(MOTOR_RIG_OUTPUTS)
    road_params = RoadLoadRigParams() if road_load is None else road_load
    n_road_out = len(ROAD_LOAD_RIG_OUTPUTS)
    return Rigs(
        fuel_cell=active,
        kernel=params.kernel(),
        state=params.initial_state(batch),
        command=np.zeros(batch),
        out=np.zeros((batch, n_out)),
        measured=np.zeros((batch, n_out)),
        record=np.zeros((batch, n_rec if active else 0, n_out)),
        motor=motor is not None,
        motor_kernel=motor_params.kernel(),
        motor_state=motor_params.initial_state(batch),
        motor_command=motor_params.initial_command(batch),
        motor_out=np.zeros((batch, n_motor_out)),
        motor_measured=np.zeros((batch, n_motor_out)),
        battery=battery is not None,
        battery_kernel=battery_params.kernel(),
        battery_state=battery_params.initial_state(batch),
        battery_command=battery_params.initial_command(batch),
        battery_out=np.zeros((batch, n_battery_out)),
        battery_measured=np.zeros((batch, n_battery_out)),
        battery_record=np.zeros((batch, n_battery_rec, n_battery_out)),
        road_load=road_load is not None,
        road_load_kernel=road_params.kernel(),
        road_load_state=road_params.initial_state(batch),
        road_load_command=road_params.initial_command(batch),
        road_load_out=np.zeros((batch, n_road_out)),
        road_load_measured=np.zeros((batch, n_road_out)),
    )


@numba.njit(cache=True)
def kernel_row(params, r):
    """Compensator kernel parameters of buffer row ``r`` (stored as floats).

    The row holds the fields of ``CompensatorKernel`` in order; a field added to the
    kernel without a column here fails to compile rather than being left out.
    """
    a = params[r]
    return comp.CompensatorKernel(
        int(a[0]),
        a[1],
        int(a[2]),
        a[3],
        int(a[4]),
        int(a[5]),
        a[6],
        a[7],
        a[8],
        a[9],
        int(a[10]),
        int(a[11]),
        a[12],
        a[13],
        a[14],
    )


@numba.njit(cache=True)
def engine_loop(p1, p2, k_start, k_stop, sites, links, copies, cs, rec, rigs):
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
    rigs : Rigs
        Components that are rigs; advanced.

    Notes
    -----
    The arrays are read out of the tuples once per call: every array handed to a
    compiled call is reference-counted, so the step code works on local names and calls
    only the kernels (sites, model copies, compensators).
    """
    dt, dt_ns, v_ref = sites.dt, sites.dt_ns, sites.v_ref
    state1, state2, out1, out2 = sites.state1, sites.state2, sites.out1, sites.out2
    v_now, v_next = sites.v_now, sites.v_next
    rx_speed, rx_preq = sites.rx_speed, sites.rx_preq
    rx_torque, rx_power = sites.rx_torque, sites.rx_power
    sent, arrival, order, n_order = links.sent, links.arrival, links.order, links.n_order
    newest, ptr = links.newest, links.ptr
    copy_run, copy_index = copies.run, copies.index
    of_site2, of_site1 = copies.of_site2, copies.of_site1
    c2_u1, c2_u2, c2_out = of_site2.u1, of_site2.u2, of_site2.out
    c1_u1, c1_u2, c1_out = of_site1.u1, of_site1.u2, of_site1.out
    hold, params, buf, est = cs.hold, cs.params, cs.buffers, cs.estimate
    record_every, rec1, rec2, rec_est = rec.record_every, rec.site1, rec.site2, rec.estimates
    diag_every, status, totals = rec.diag_every, rec.status, rec.totals
    fc_rig, fc_state, fc_command = rigs.fuel_cell, rigs.state, rigs.command
    fc_out, fc_measured, fc_record = rigs.out, rigs.measured, rigs.record
    m_rig, m_state, m_command = rigs.motor, rigs.motor_state, rigs.motor_command
    m_out, m_measured = rigs.motor_out, rigs.motor_measured
    r_rig, r_state, r_command = rigs.road_load, rigs.road_load_state, rigs.road_load_command
    r_out, r_measured = rigs.road_load_out, rigs.road_load_measured
    bat_rig, bat_state, bat_command = rigs.battery, rigs.battery_state, rigs.battery_command
    bat_out, bat_measured, bat_record = rigs.battery_out, rigs.battery_measured, rigs.battery_record
    batch = state1.shape[0]
    n_copy = copy_run.shape[0]
    n_rec = rec1.shape[1]
    n_diag = status.shape[1]
    for k in range(k_start, k_stop):
        t_ns = k * dt_ns
        # both sites step with the estimates for t_k
        for b in range(batch):
            v_now[b] = v_ref[k]
            v_next[b] = v_ref[k + 1]
            rx_torque[b] = est[b, C_TORQUE]
            rx_power[b] = est[b, C_SOURCE_POWER]
            rx_speed[b] = est[b, C_SPEED]
            rx_preq[b] = est[b, C_POWER_REQUEST]
        if bat_rig:
            site1_battery_rig_step(
                p1,
                state1,
                v_now,
                v_next,
                rx_speed,
                rx_preq,
                fc_rig,
                fc_measured,
                bat_measured,
                bat_command,
                dt,
                out1,
            )
            # the rig steps with this step's power set-point; its measurement is used next
            # step, as sent in sensor_msgs/BatteryState (float32 fields)
            battery_rig_step(rigs.battery_kernel, bat_state, bat_command, dt, bat_out)
            for b in range(batch):
                for c in range(bat_out.shape[1]):
                    bat_measured[b, c] = np.float32(bat_out[b, c])
            if k % record_every == 0:
                i = k // record_every
                for b in range(batch):
                    for c in range(bat_out.shape[1]):
                        bat_record[b, i, c] = bat_out[b, c]
        elif fc_rig:
            site1_rig_step(p1, state1, v_now, v_next, rx_speed, rx_preq, fc_measured, dt, out1)
        else:
            site1_step(p1, state1, v_now, v_next, rx_speed, rx_preq, dt, out1)
        if fc_rig:
            # the rig steps with this step's set-point; its measurement is used next step
            for b in range(batch):
                fc_command[b] = out1[b, Y1_FC_POWER_SETPOINT]
            rig_step(rigs.kernel, fc_state, fc_command, dt, fc_out)
            for b in range(batch):
                for c in range(fc_out.shape[1]):
                    fc_measured[b, c] = fc_out[b, c]
            if k % record_every == 0:
                i = k // record_every
                for b in range(batch):
                    for c in range(fc_out.shape[1]):
                        fc_record[b, i, c] = fc_out[b, c]
        if r_rig:
            site2_road_load_step(
                p2,
                state2,
                rx_torque,
                rx_power,
                r_measured,
                dt,
                out2,
                r_command,
                m_rig,
                m_measured,
                m_command,
            )
            # the rigs step with this step's commands; their measurements are used next step
            if m_rig:
                motor_rig_step(rigs.motor_kernel, m_state, m_command, dt, m_out)
                for b in range(batch):
                    for c in range(m_out.shape[1]):
                        m_measured[b, c] = m_out[b, c]
            road_load_rig_step(rigs.road_load_kernel, r_state, r_command, dt, r_out)
            for b in range(batch):
                r_measured[b, 0] = r_out[b, 0]
        elif m_rig:
            site2_rig_step(p2, state2, rx_torque, rx_power, m_measured, dt, out2, m_command)
            # the rig steps with this step's command; its measurement is used next step
            motor_rig_step(rigs.motor_kernel, m_state, m_command, dt, m_out)
            for b in range(batch):
                for c in range(m_out.shape[1]):
                    m_measured[b, c] = m_out[b, c]
        else:
            site2_step(p2, state2, rx_torque, rx_power, dt, out2)
        # the samples they send, and the run integrals
        for b in range(batch):
            sent[0, b, k, 0] = out1[b, Y1_TORQUE_DEMAND]
            sent[0, b, k, 1] = out1[b, Y1_SOURCE_POWER]
            sent[1, b, k, 0] = out2[b, OUT_VEHICLE_SPEED]
            sent[1, b, k, 1] = out2[b, OUT_POWER_REQUEST]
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
                for c in range(out1.shape[1]):
                    rec1[b, i, c] = out1[b, c]
                for c in range(out2.shape[1]):
                    rec2[b, i, c] = out2[b, c]
        # model copies, advanced with the local outputs of this step (outputs for t_{k+1})
        if n_copy > 0:
            for m in range(n_copy):
                b = copy_run[m]
                c2_u1[m] = out1[b, Y1_TORQUE_DEMAND]
                c2_u2[m] = out1[b, Y1_SOURCE_POWER]
                c1_u1[m] = out2[b, OUT_VEHICLE_SPEED]
                c1_u2[m] = out2[b, OUT_POWER_REQUEST]
            advance_site2_copy(copies.site2_kernel, of_site2, dt)
            advance_site1_copy(copies.site1_kernel, of_site1, v_ref, k, dt)
        # compensators: samples arrived by t_k -> estimates for t_{k+1}
        target = t_ns + dt_ns
        for b in range(batch):
            if hold[b]:
                # compensator "none": zero-order hold of the newest arrived sample
                for d in range(2):
                    j = newest[d, b, k + 1]
                    est[b, 2 * d] = sent[d, b, j, 0] if j >= 0 else 0.0
                    est[b, 2 * d + 1] = sent[d, b, j, 1] if j >= 0 else 0.0
                continue
            for d in range(2):
                # deliver the samples of direction d that arrived by t_k, in delivery order
                q = ptr[d, b]
                while q < n_order[d, b]:
                    j = order[d, b, q]
                    a = arrival[d, b, j]
                    if a > t_ns:
                        break
                    for c in range(2 * d, 2 * d + 2):
                        r = N_SIGNALS * b + c
                        value = sent[d, b, j, c - 2 * d]
                        comp.compensator_receive(kernel_row(params, r), buf, r, value, j * dt_ns, a)
                    q += 1
                ptr[d, b] = q
            m = copy_index[b]
            for c in range(N_SIGNALS):
                model_now = math.nan
                if m >= 0:
                    if c == C_TORQUE:
                        model_now = c1_out[m, Y1_TORQUE_DEMAND]
                    elif c == C_SOURCE_POWER:
                        model_now = c1_out[m, Y1_SOURCE_POWER]
                    elif c == C_SPEED:
                        model_now = c2_out[m, OUT_VEHICLE_SPEED]
                    else:
                        model_now = c2_out[m, OUT_POWER_REQUEST]
                r = N_SIGNALS * b + c
                est[b, c] = comp.compensator_estimate(
                    kernel_row(params, r), buf, r, target, model_now
                )
        if (k + 1) % record_every == 0:
            i = (k + 1) // record_every
            if i < n_rec:
                for b in range(batch):
                    for c in range(N_SIGNALS):
                        rec_est[b, i, c] = est[b, c]
        if k % diag_every == 0:
            i = k // diag_every
            if i < n_diag:
                for b in range(batch):
                    if hold[b]:
                        continue  # filled from the link schedule after the loop
                    for c in range(N_SIGNALS):
                        r = N_SIGNALS * b + c
                        kind = int(params[r, 0])
                        sliding = kind == comp.KIND_SLIDING
                        status[b, i, c, CS_GAIN] = buf.state[r, comp.ST_LAMBDA] if sliding else 0.0
                        status[b, i, c, CS_DELAY] = buf.state[r, comp.ST_DELAY_S]
                        status[b, i, c, CS_SAMPLES] = buf.counters[r, comp.CT_SAMPLES]
                        status[b, i, c, CS_LATE] = buf.counters[r, comp.CT_LATE]
                        status[b, i, c, CS_INVALID] = buf.counters[r, comp.CT_INVALID]

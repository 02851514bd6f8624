# SPDX-License-Identifier: Apache-2.0
"""Site-2 step kernel: four in-wheel e-motors driving the longitudinal vehicle model.

One call advances a batch of independent runs by one step ``dt``, following the
step semantics of ``docs/design.md``: the outputs ``y_k`` are computed from the
state ``x_k`` and the received coupling inputs ``u_k`` (torque demand and source
power from site 1), then the state is integrated to ``x_{k+1}``.

Notes
-----
Torque split and brake blending (total quantities, ``n`` identical motors):

* motoring demand ``T_dem >= 0``: ``T = min(T_dem, n T_lim(w))``;
* braking demand ``T_dem < 0``: the motors generate
  ``T_gen = min(|T_dem|, n T_lim(w) s(v))`` with the low-speed fade ``s(v)``
  (:func:`fcev_site2.vehicle.regen_fade`), further reduced so that the fed-back
  electrical power ``T_gen w η`` does not exceed ``regen_power_max_w``; the
  friction brakes take the rest of the demanded wheel force,
  ``F_brake = (|T_dem| - T_gen) i / (η_t r)``, up to ``friction_max_force_n``.
  The wheel force the demand asks for is thus the same however it is split.

``power_request`` (p_req) is the motors' electrical power, + drawn from the DC bus.
The received source power (p_ist) does not limit the motors: it is reported as
``supply_power`` and the mismatch is integrated in ``bus_energy_error``.

State integrals (all [J] except speed and distance) use the discrete update, so
``drive_work - brake_work = rolling_work + aero_work + grade_work + ½ m δ v²``
holds to rounding error (see :mod:`fcev_site2.vehicle`). The motor shaft and
electrical energies are rectangle-rule sums ``Σ P_k dt``; ``bus_energy_error`` in the
outputs of step ``k`` is the integral up to ``t_k`` (before step ``k``).

Motors as a rig (docs/design.md, "Rig seam"): :func:`site2_rig_step` keeps the torque
split and the vehicle and takes the rig's measured torque, speed and electrical power
where the motor model's would enter. The road load as a rig (a chassis dynamometer):
:func:`site2_road_load_step` sets the vehicle's speed to the measured one at the start
of each step, sends the wheel torque of the step to the dynamometer and runs the rest
as the model does, with the motor model or the motor rig's measurement. The steps share
the torque split (:func:`_split`) and the vehicle (:func:`_vehicle_step`), inlined into
each of them (``inline='always'``): as calls, each taking the whole kernel tuple, they
made the step of a batch of 16 runs 1.5 times slower (37 against 24 ns per run-step).

The step kernels and their per-run helpers allocate nothing and return no array, so they
are compiled without the numba runtime's reference counting (``_nrt=False``): with it,
every call increfs and decrefs each array argument (docs/performance.md, "Offline
engine").
"""

from __future__ import annotations

import math

import numba

from fcev_common.kernels import store_row
from fcev_site2.motor import kernel_efficiency, motor_torque_limit, motors_power
from fcev_site2.vehicle import drive_force, regen_fade, road_load_forces, speed_update

__all__ = [
    'measured_efficiency',
    'site2_step',
    'site2_rig_step',
    'site2_road_load_step',
    'SITE2_STATE',
    'SITE2_OUTPUTS',
    'NS2',
    'NO2',
    'STATE_SPEED',
    'STATE_DISTANCE',
    'STATE_BUS_ENERGY_ERROR',
    'STATE_DRIVE_WORK',
    'STATE_BRAKE_WORK',
    'STATE_ROLLING_WORK',
    'STATE_AERO_WORK',
    'STATE_GRADE_WORK',
    'STATE_MOTOR_MECHANICAL_ENERGY',
    'STATE_MOTOR_ELECTRICAL_ENERGY',
    'STATE_SUPPLY_ENERGY',
    'OUT_VEHICLE_SPEED',
    'OUT_POWER_REQUEST',
    'OUT_MOTOR_TORQUE',
    'OUT_MOTOR_SPEED',
    'OUT_MOTOR_ELECTRICAL_POWER',
    'OUT_MOTOR_EFFICIENCY',
    'OUT_ACCELERATION',
    'OUT_DISTANCE',
    'OUT_BRAKE_FORCE',
    'OUT_SUPPLY_POWER',
    'OUT_BUS_ENERGY_ERROR',
    'OUT_TORQUE_DEMAND',
    'OUT_MOTOR_TORQUE_LIMIT',
    'OUT_DRIVE_FORCE',
    'OUT_MOTOR_MECHANICAL_POWER',
]

#: State columns: speed [m/s], distance [m], then cumulative energies [J].
SITE2_STATE: tuple[str, ...] = (
    'speed',  # vehicle speed v [m/s]
    'distance',  # distance driven [m]
    'bus_energy_error',  # ∫ (electrical_power - supply_power) dt [J]
    'drive_work',  # ∫ F_drive v dt, motor work after the transmission [J]
    'brake_work',  # ∫ F_brake v dt, friction brakes [J]
    'rolling_work',  # ∫ F_roll v dt [J]
    'aero_work',  # ∫ F_aero v dt [J]
    'grade_work',  # ∫ F_grade v dt [J]
    'motor_mechanical_energy',  # ∫ T w dt at the motor shafts [J]
    'motor_electrical_energy',  # ∫ P_e dt, + drawn from the bus [J]
    'supply_energy',  # ∫ supply_power dt [J]
)
(
    STATE_SPEED,
    STATE_DISTANCE,
    STATE_BUS_ENERGY_ERROR,
    STATE_DRIVE_WORK,
    STATE_BRAKE_WORK,
    STATE_ROLLING_WORK,
    STATE_AERO_WORK,
    STATE_GRADE_WORK,
    STATE_MOTOR_MECHANICAL_ENERGY,
    STATE_MOTOR_ELECTRICAL_ENERGY,
    STATE_SUPPLY_ENERGY,
) = range(len(SITE2_STATE))
NS2 = len(SITE2_STATE)

#: Output columns of one step.
SITE2_OUTPUTS: tuple[str, ...] = (
    'vehicle_speed',  # v_act [m/s]
    'power_request',  # p_req = motor electrical power [W], + from the bus
    'motor_torque',  # total shaft torque of the motors [N·m], + motoring
    'motor_speed',  # shaft speed [rad/s]
    'motor_electrical_power',  # [W], + drawn from the bus
    'motor_efficiency',  # operating-point efficiency [-]
    'acceleration',  # (v_{k+1} - v_k) / dt [m/s²]
    'distance',  # distance driven up to t_k [m]
    'brake_force',  # friction brake force at the wheels [N], >= 0
    'supply_power',  # received source power p_ist [W]
    'bus_energy_error',  # ∫ (electrical - supply power) dt up to t_k [J]
    'torque_demand',  # received total torque demand T_soll [N·m]
    'motor_torque_limit',  # total envelope torque at the current speed [N·m]
    'drive_force',  # motor force at the wheels after the transmission [N]
    'motor_mechanical_power',  # total shaft power T w [W]
)
(
    OUT_VEHICLE_SPEED,
    OUT_POWER_REQUEST,
    OUT_MOTOR_TORQUE,
    OUT_MOTOR_SPEED,
    OUT_MOTOR_ELECTRICAL_POWER,
    OUT_MOTOR_EFFICIENCY,
    OUT_ACCELERATION,
    OUT_DISTANCE,
    OUT_BRAKE_FORCE,
    OUT_SUPPLY_POWER,
    OUT_BUS_ENERGY_ERROR,
    OUT_TORQUE_DEMAND,
    OUT_MOTOR_TORQUE_LIMIT,
    OUT_DRIVE_FORCE,
    OUT_MOTOR_MECHANICAL_POWER,
) = range(len(SITE2_OUTPUTS))
NO2 = len(SITE2_OUTPUTS)


@numba.njit(cache=True, _nrt=False)
def _regen_torque(p, torque_wanted_nm, speed_rad_s):
    """Total generating torque magnitude within the electrical regeneration limit [N·m].

    The fed-back power of one motor is ``T w - P_loss(T, w)`` (unclipped efficiency),
    so the torque at the limit ``P_1 = regen_power_max_w / n`` is the smaller root of
    ``k_c T² - w T + (P_1 + k_i w + k_w w³ + C_0) = 0``. Where the efficiency is
    clipped, it is constant in T and the limit is ``P_1 / (w η)``.
    """
    if speed_rad_s <= 0.0 or torque_wanted_nm <= 0.0:
        return 0.0
    n = p.n_motors
    w = speed_rad_s
    t_wanted = torque_wanted_nm / n
    p_1 = p.regen_power_max_w / n
    eta = kernel_efficiency(p, -t_wanted, w)
    if t_wanted * w * eta <= p_1:
        return torque_wanted_nm
    c = p_1 + p.k_iron * w + p.k_windage * w * w * w + p.constant_loss_w
    disc = w * w - 4.0 * p.k_copper * c
    t = t_wanted
    if disc >= 0.0:
        t = 2.0 * c / (w + math.sqrt(disc))
    eta = kernel_efficiency(p, -t, w)
    if abs(t * w * eta - p_1) > 1e-9 * p_1:
        t = p_1 / (w * eta)
    return min(t, t_wanted) * n


@numba.njit(cache=True, _nrt=False, inline='always')
def _split(p, v, t_dem):
    """Torque split of the demand ``t_dem`` [N·m] at the speed ``v`` [m/s]: the motors'
    total torque (within the envelope and the regeneration limit), the friction brake
    force [N], the envelope torque [N·m] and the shaft speed [rad/s]."""
    gear = p.transmission_ratio / p.tyre_radius_m  # motor speed per vehicle speed [rad/m]
    w = v * gear
    t_lim = p.n_motors * motor_torque_limit(
        w, p.motor_max_torque_nm, p.motor_peak_power_w, p.motor_max_speed_rad_s
    )
    f_brake = 0.0
    if t_dem >= 0.0:
        torque = min(t_dem, t_lim)
    else:
        wanted = min(-t_dem, t_lim * regen_fade(v, p.regen_min_speed_m_s))
        t_gen = _regen_torque(p, wanted, w)
        torque = -t_gen
        f_brake = min((-t_dem - t_gen) * gear / p.transmission_efficiency, p.friction_max_force_n)
    return torque, f_brake, t_lim, w


@numba.njit(cache=True, _nrt=False, inline='always')
def _vehicle_step(p, state, b, t_dem, t_lim, f_brake, motor, p_supply, dt, out):
    """Vehicle of run ``b`` driven by the motors' ``motor`` = (total torque [N·m], shaft
    speed [rad/s], efficiency [-], shaft power [W], electrical power [W]), model or rig:
    the outputs of the step and the state ``x_k -> x_{k+1}``."""
    m_eff = p.mass_kg * p.rotational_mass_factor
    torque, w, eta, p_mech, p_elec = motor
    v = state[b, STATE_SPEED]
    f_drive = drive_force(torque, p.transmission_ratio, p.transmission_efficiency, p.tyre_radius_m)
    f_roll, f_aero, f_grade = road_load_forces(
        v,
        p.mass_kg,
        p.gravity_m_s2,
        p.rolling_resistance,
        p.air_density_kg_m3,
        p.drag_coefficient,
        p.frontal_area_m2,
        p.road_grade_rad,
    )
    f_net = f_drive - f_brake - f_roll - f_aero - f_grade
    v_next, tau = speed_update(v, f_net, m_eff, dt)

    store_row(
        out,
        b,
        (  # SITE2_OUTPUTS
            v,
            p_elec,
            torque,
            w,
            p_elec,
            eta,
            (v_next - v) / dt,
            state[b, STATE_DISTANCE],
            f_brake,
            p_supply,
            state[b, STATE_BUS_ENERGY_ERROR],
            t_dem,
            t_lim,
            f_drive,
            p_mech,
        ),
    )

    travel = 0.5 * (v + v_next) * tau
    state[b, STATE_SPEED] = v_next
    state[b, STATE_DISTANCE] += travel
    state[b, STATE_BUS_ENERGY_ERROR] += (p_elec - p_supply) * dt
    state[b, STATE_DRIVE_WORK] += f_drive * travel
    state[b, STATE_BRAKE_WORK] += f_brake * travel
    state[b, STATE_ROLLING_WORK] += f_roll * travel
    state[b, STATE_AERO_WORK] += f_aero * travel
    state[b, STATE_GRADE_WORK] += f_grade * travel
    state[b, STATE_MOTOR_MECHANICAL_ENERGY] += p_mech * dt
    state[b, STATE_MOTOR_ELECTRICAL_ENERGY] += p_elec * dt
    state[b, STATE_SUPPLY_ENERGY] += p_supply * dt


@numba.njit(cache=True, _nrt=False)
def site2_step(p, state, rx_torque_demand, rx_source_power, dt, out):
    """Advance site 2 (motors and vehicle) by one step for a batch of runs.

    Parameters
    ----------
    p : Site2Kernel
        Kernel parameters from :meth:`fcev_site2.params.Site2Params.kernel`.
    state : numpy.ndarray
        State ``x_k``, shape ``(batch, NS2)``, columns :data:`SITE2_STATE`;
        overwritten with ``x_{k+1}``.
    rx_torque_demand : numpy.ndarray
        Received total torque demand T_soll [N·m], shape ``(batch,)``; + motoring,
        - braking.
    rx_source_power : numpy.ndarray
        Received source power p_ist [W], shape ``(batch,)``.
    dt : float
        Step [s], > 0.
    out : numpy.ndarray
        Outputs ``y_k``, shape ``(batch, NO2)``, columns :data:`SITE2_OUTPUTS`; written.
    """
    for b in range(state.shape[0]):
        t_dem = rx_torque_demand[b]
        torque, f_brake, t_lim, w = _split(p, state[b, STATE_SPEED], t_dem)
        eta, p_mech, p_elec = motors_power(p, torque, w)
        motor = (torque, w, eta, p_mech, p_elec)
        _vehicle_step(p, state, b, t_dem, t_lim, f_brake, motor, rx_source_power[b], dt, out)


@numba.njit(cache=True, _nrt=False)
def measured_efficiency(mechanical_power_w, electrical_power_w):
    """Efficiency of measured powers [-]: ``P_m / P_e`` motoring, ``P_e / P_m``
    generating (both of one sign), clipped to ``[0, 1]``; 0 where the shaft power is
    zero or the signs differ (losses only)."""
    if mechanical_power_w > 0.0 and electrical_power_w > 0.0:
        return min(mechanical_power_w / electrical_power_w, 1.0)
    if mechanical_power_w < 0.0 and electrical_power_w < 0.0:
        return min(electrical_power_w / mechanical_power_w, 1.0)
    return 0.0


@numba.njit(cache=True, _nrt=False)
def site2_rig_step(p, state, rx_torque_demand, rx_source_power, measured, dt, out, command):
    """:func:`site2_step` with the motors as a rig: their measurement replaces the model.

    The torque split is the model's; its motor torque is the set-point sent to the rig,
    with the shaft speed of the vehicle model for the dynamometer (``command``). The
    vehicle is driven by the measured torque, the shaft power is measured torque times
    measured speed, and the electrical power drawn from the bus (``power_request``,
    ``motor_electrical_power``, the bus energy balance) is the measured one. The friction
    brakes take the rest of the demand as for the model (from the set-point).

    Parameters
    ----------
    p, state, rx_torque_demand, rx_source_power, dt, out
        As for :func:`site2_step`.
    measured : numpy.ndarray
        Measured motors ``(batch, 3)`` in the order of
        ``fcev_common.rig_seam.COMPONENTS['motor'].fields``: total torque [N·m], shaft
        speed [rad/s], electrical power [W, + from the bus].
    command : numpy.ndarray
        Receives the command ``(batch, 2)``: total torque set-point [N·m], shaft speed
        the dynamometer is to hold [rad/s].
    """
    for b in range(state.shape[0]):
        t_dem = rx_torque_demand[b]
        torque, f_brake, t_lim, w = _split(p, state[b, STATE_SPEED], t_dem)
        command[b, 0] = torque
        command[b, 1] = w
        t_meas, w_meas, p_elec = measured[b, 0], measured[b, 1], measured[b, 2]
        p_mech = t_meas * w_meas
        motor = (t_meas, w_meas, measured_efficiency(p_mech, p_elec), p_mech, p_elec)
        _vehicle_step(p, state, b, t_dem, t_lim, f_brake, motor, rx_source_power[b], dt, out)


@numba.njit(cache=True, _nrt=False)
def site2_road_load_step(
    p,
    state,
    rx_torque_demand,
    rx_source_power,
    measured_speed,
    dt,
    out,
    wheel_command,
    motor_rig,
    measured,
    command,
):
    """:func:`site2_step` with the road load as a rig: the dynamometer's speed is the car's.

    At the start of the step the vehicle's speed is the measured one (a negative reading,
    sensor noise at standstill, counts as 0): the torque split, the motors' shaft speed,
    the vehicle speed the site sends to site 1 and the road load of its vehicle state
    (acceleration, distance and work over the step, the model's with its own parameters)
    start from it. The wheel torque of the step, ``(F_drive - F_brake) r`` (the motors'
    force after the transmission minus the friction brakes, times the tyre radius), is
    the command to the dynamometer. The motors are the model, or with ``motor_rig`` the
    motor rig's measurement as in :func:`site2_rig_step`, whose shaft speed set-point is
    then the measured vehicle speed's.

    Parameters
    ----------
    p, state, rx_torque_demand, rx_source_power, dt, out
        As for :func:`site2_step`.
    measured_speed : numpy.ndarray
        Measured vehicle speed ``(batch, 1)`` [m/s] (the fields of
        ``fcev_common.rig_seam.COMPONENTS['road_load']``).
    wheel_command : numpy.ndarray
        Receives the wheel torque ``(batch,)`` [N*m], + driving.
    motor_rig : bool
        The motors are a rig too.
    measured, command : numpy.ndarray
        With ``motor_rig``: the motors' measurement and command, as for
        :func:`site2_rig_step`; else not used.
    """
    for b in range(state.shape[0]):
        v = max(measured_speed[b, 0], 0.0)
        state[b, STATE_SPEED] = v
        t_dem = rx_torque_demand[b]
        torque, f_brake, t_lim, w = _split(p, v, t_dem)
        if motor_rig:
            command[b, 0] = torque
            command[b, 1] = w
            t_meas, w_meas, p_elec = measured[b, 0], measured[b, 1], measured[b, 2]
            p_mech = t_meas * w_meas
            motor = (t_meas, w_meas, measured_efficiency(p_mech, p_elec), p_mech, p_elec)
        else:
            eta, p_mech, p_elec = motors_power(p, torque, w)
            motor = (torque, w, eta, p_mech, p_elec)
        f_drive = drive_force(
            motor[0], p.transmission_ratio, p.transmission_efficiency, p.tyre_radius_m
        )
        wheel_command[b] = (f_drive - f_brake) * p.tyre_radius_m
        _vehicle_step(p, state, b, t_dem, t_lim, f_brake, motor, rx_source_power[b], dt, out)

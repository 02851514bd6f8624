# SPDX-License-Identifier: Apache-2.0
"""Longitudinal vehicle dynamics and brake blending of site 2.

Notes
-----
Longitudinal dynamics (docs/models.md, Vehicle):

    m δ dv/dt = F_drive - F_brake - m g f cos(α) [v > 0] - ½ ρ C_d A v² - m g sin(α),
    v >= 0,

with the rotational mass factor δ. The drive force at the wheels from the total
motor torque ``T`` through the transmission (ratio ``i``, efficiency ``η_t``) is

    F_drive = T i η_t / r        motoring (T >= 0)
    F_drive = T i / (η_t r)      generating (T < 0; the wheel torque reaches the
                                 motors reduced by η_t).

At standstill there is no rolling resistance and no aerodynamic drag, and the car
neither rolls backwards nor is pushed backwards by its brakes: if the remaining
force ``F_drive - F_brake - m g sin(α)`` is not positive the car is held at rest.

Discretisation: explicit Euler on the speed, ``v_{k+1} = v_k + a_k dt`` with
``a_k = F_net(x_k, u_k) / (m δ)``. If that would make the speed negative the car
stops within the step: ``v_{k+1} = 0`` after the moving time ``τ = v_k / |a_k|``
(``τ = dt`` otherwise). Distance and the work of every force use the mean speed
of the step, ``W += F (v_k + v_{k+1})/2 τ``, which is the exact work of the
constant force ``F`` over the piecewise-linear speed, so the discrete energy
balance ``ΔE_kin = Σ W`` holds to rounding error.
"""

from __future__ import annotations

import math

import numba

__all__ = [
    'drive_force',
    'road_load_forces',
    'kinetic_energy',
    'regen_fade',
    'speed_update',
]


@numba.njit(cache=True)
def drive_force(motor_torque_nm, transmission_ratio, transmission_efficiency, tyre_radius_m):
    """Drive force at the wheels from the total motor torque [N].

    Parameters
    ----------
    motor_torque_nm : float
        Total motor shaft torque [N·m]; + motoring, - generating.
    transmission_ratio : float
        Motor speed / wheel speed [-].
    transmission_efficiency : float
        Transmission efficiency [-].
    tyre_radius_m : float
        Dynamic tyre radius [m].

    Returns
    -------
    drive_force_n : float
        ``T i η_t / r`` motoring, ``T i / (η_t r)`` generating [N].
    """
    if motor_torque_nm >= 0.0:
        return motor_torque_nm * transmission_ratio * transmission_efficiency / tyre_radius_m
    return motor_torque_nm * transmission_ratio / (transmission_efficiency * tyre_radius_m)


@numba.njit(cache=True)
def road_load_forces(
    speed_m_s,
    mass_kg,
    gravity_m_s2,
    rolling_resistance,
    air_density_kg_m3,
    drag_coefficient,
    frontal_area_m2,
    road_grade_rad,
):
    """Rolling, aerodynamic and grade resistance [N].

    Parameters
    ----------
    speed_m_s : float
        Vehicle speed [m/s], >= 0.
    mass_kg : float
        Vehicle mass [kg].
    gravity_m_s2 : float
        Gravitational acceleration [m/s²].
    rolling_resistance : float
        Rolling resistance coefficient f [-].
    air_density_kg_m3 : float
        Air density [kg/m³].
    drag_coefficient : float
        Aerodynamic drag coefficient C_d [-].
    frontal_area_m2 : float
        Frontal area A [m²].
    road_grade_rad : float
        Road grade angle α [rad]; + uphill.

    Returns
    -------
    rolling_n : float
        ``m g f cos(α)`` when moving, 0 at standstill [N].
    aero_n : float
        ``½ ρ C_d A v²`` [N].
    grade_n : float
        ``m g sin(α)`` [N].
    """
    rolling = 0.0
    if speed_m_s > 0.0:
        rolling = mass_kg * gravity_m_s2 * rolling_resistance * math.cos(road_grade_rad)
    aero = 0.5 * air_density_kg_m3 * drag_coefficient * frontal_area_m2 * speed_m_s * speed_m_s
    grade = mass_kg * gravity_m_s2 * math.sin(road_grade_rad)
    return rolling, aero, grade


@numba.njit(cache=True)
def kinetic_energy(speed_m_s, mass_kg, rotational_mass_factor):
    """Kinetic energy including the rotating masses, ``½ m δ v²`` [J].

    Parameters
    ----------
    speed_m_s : float
        Vehicle speed [m/s].
    mass_kg : float
        Vehicle mass [kg].
    rotational_mass_factor : float
        Rotational mass factor δ [-].

    Returns
    -------
    kinetic_energy_j : float
        Kinetic energy [J].
    """
    return 0.5 * mass_kg * rotational_mass_factor * speed_m_s * speed_m_s


@numba.njit(cache=True)
def regen_fade(speed_m_s, min_speed_m_s):
    """Share of the regenerative torque available at low speed [-].

    Parameters
    ----------
    speed_m_s : float
        Vehicle speed [m/s].
    min_speed_m_s : float
        Speed above which regeneration is fully available [m/s].

    Returns
    -------
    share : float
        Smoothstep ``x² (3 - 2x)`` of ``x = v / v_min`` clipped to [0, 1]:
        0 at standstill, 1 at and above ``v_min``, continuous slope [-].
    """
    if min_speed_m_s <= 0.0:
        return 1.0
    x = min(max(speed_m_s / min_speed_m_s, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@numba.njit(cache=True)
def speed_update(speed_m_s, net_force_n, effective_mass_kg, dt_s):
    """One explicit Euler step of the speed with the no-rolling-back rule.

    Parameters
    ----------
    speed_m_s : float
        Speed at the start of the step [m/s], >= 0.
    net_force_n : float
        Net longitudinal force [N].
    effective_mass_kg : float
        ``m δ`` [kg].
    dt_s : float
        Step [s].

    Returns
    -------
    next_speed_m_s : float
        Speed at the end of the step [m/s], >= 0.
    moving_time_s : float
        Time the force acts on the moving car within the step [s]: ``dt`` normally,
        ``v/|a|`` when the car stops within the step, 0 when held at rest.
    """
    if speed_m_s <= 0.0 and net_force_n <= 0.0:
        return 0.0, 0.0
    accel = net_force_n / effective_mass_kg
    v_next = speed_m_s + accel * dt_s
    if v_next < 0.0:
        return 0.0, speed_m_s / (-accel)
    return v_next, dt_s

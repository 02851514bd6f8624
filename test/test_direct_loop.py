# SPDX-License-Identifier: Apache-2.0
"""Directly coupled reference loop ("0 ms"): physics of both sites over WLTC class 3b.

The loop steps site 1 (driver, ECU, fuel cell, battery) and site 2 (motors, vehicle)
with the Jacobi exchange of docs/design.md at 10 ms. Every assertion is a physical
fact: the car follows the cycle inside the WLTP speed band, the DC bus and the
wheels close their energy balances, hydrogen follows Faraday's law, the ECU keeps
the fuel cell inside its bounds and rate limit, and the battery SOC stays in the
documented band.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from fcev_bringup.direct import run_direct
from fcev_site1.cycle import wltc_class3b
from fcev_site1.site import load_site1_params
from fcev_site2.params import load_site2_params

DT_S = 0.01
BAND_KMH = 2.0  # WLTP speed tolerance: ±2 km/h ...
BAND_S = 1.0  # ... and ±1 s
#: SOC band over WLTC class 3b, default preset. The ECU holds SOC at 0.6, but the
#: cycle's mean motor demand (about 8.5 kW) exceeds the 6 kW rated fuel cell, so the
#: battery supplies the rest and SOC falls to about 0.44; the band is target -0.25/+0.05.
SOC_BAND = (0.35, 0.65)

# Published constants (F, M_H2, LHV), independent of the code's own.
_spec = importlib.util.spec_from_file_location(
    'published_constants', Path(__file__).with_name('published_constants.py')
)
PUBLISHED = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(PUBLISHED)
FARADAY_C_PER_MOL = PUBLISHED.FARADAY_C_PER_MOL
H2_MOLAR_MASS_KG_PER_MOL = PUBLISHED.H2_MOLAR_MASS_KG_PER_MOL
H2_LHV_J_PER_KG = PUBLISHED.H2_LHV_J_PER_KG


@pytest.fixture(scope='module')
def cycle():
    return wltc_class3b()


def _run(cycle, preset):
    p1 = load_site1_params(preset=preset)
    p2 = load_site2_params(preset=preset)
    return p1, p2, run_direct(p1, p2, cycle, dt_s=DT_S, record_every=1)


@pytest.fixture(scope='module')
def default_run(cycle):
    return _run(cycle, 'default')


@pytest.fixture(scope='module')
def literal_run(cycle):
    return _run(cycle, 'paper_literal')


def _band_share(run):
    """Share of the samples inside [min v_ref(t±1 s) - 2 km/h, max v_ref(t±1 s) + 2 km/h]."""
    v_ref = run.v_ref[:-1]
    width = 2 * int(round(BAND_S / DT_S)) + 1
    low = minimum_filter1d(v_ref, width, mode='nearest') - BAND_KMH / 3.6
    high = maximum_filter1d(v_ref, width, mode='nearest') + BAND_KMH / 3.6
    v = run.signal('vehicle_speed')[:, 0]
    return float(np.mean((v >= low) & (v <= high)))


def _headline(run, cycle):
    return {
        'hydrogen_g': float(run.final('site1.h2_consumed')[0] * 1e3),
        'fc_energy_kj': float(run.signal('fc_power')[:, 0].sum() * DT_S / 1e3),
        'battery_energy_kj': float(run.signal('bat_power')[:, 0].sum() * DT_S / 1e3),
        'final_soc': float(run.final('site1.soc')[0]),
        'distance_km': float(run.final('site2.distance')[0] / 1e3),
        'cycle_distance_km': cycle.distance_m() / 1e3,
        'band_share': _band_share(run),
    }


def test_default_follows_wltc_within_the_wltp_band(default_run, cycle, record_property):
    _, _, run = default_run
    share = _band_share(run)
    record_property('band_share', share)
    print(f'\ndefault preset: {100 * share:.3f} % of WLTC inside the ±2 km/h, ±1 s band')
    assert share >= 0.99


def test_default_drives_the_cycle_distance(default_run, cycle):
    _, _, run = default_run
    assert_allclose(run.final('site2.distance')[0], cycle.distance_m(), rtol=5e-3)  # 23.27 km


def _faraday_h2_kg(fc, current_a):
    """(1 + f_purge) N M_H2 ∫ I dt / (2 F) with the published constants [kg]."""
    charge_c = np.sum(current_a) * DT_S
    return (
        (1 + fc.purge_fraction)
        * fc.n_cells
        * charge_c
        * H2_MOLAR_MASS_KG_PER_MOL
        / (2 * FARADAY_C_PER_MOL)
    )


def test_default_headline_numbers_are_physical_facts(default_run, cycle, record_property):
    """Distance, hydrogen, energy and SOC of the headline, each rebuilt independently."""
    p1, _, run = default_run
    numbers = _headline(run, cycle)
    for key, value in numbers.items():
        record_property(key, value)
    print(
        '\ndefault preset on WLTC class 3b: '
        + ', '.join(f'{k} = {v:.4g}' for k, v in numbers.items())
    )
    # distance: the integral of the recorded speed (trapezoid over each 10 ms step, the
    # vehicle's own rule) ...
    v = run.signal('vehicle_speed')[:, 0]
    v_next = np.append(v[1:], run.site2_state[0, 0])
    assert_allclose(numbers['distance_km'] * 1e3, np.sum(0.5 * (v + v_next)) * DT_S, rtol=1e-8)
    # ... and the cycle's distance up to the driver's tracking error ∫|v - v_ref| dt,
    # itself below 0.1 % of the distance (7.6 m of 23.27 km)
    v_ref = run.v_ref
    cycle_m = np.sum(0.5 * (v_ref[1:] + v_ref[:-1])) * DT_S
    tracking_m = np.sum(np.abs(v - v_ref[:-1])) * DT_S
    assert abs(numbers['distance_km'] * 1e3 - cycle_m) <= tracking_m < 1e-3 * cycle_m
    # hydrogen: Faraday's law on the integrated stack current, published F and M_H2
    fc = p1.fuel_cell
    assert_allclose(
        numbers['hydrogen_g'], 1e3 * _faraday_h2_kg(fc, run.signal('fc_current')[:, 0]), rtol=1e-9
    )
    # energy: the sources delivered what the motors drew one step earlier (Jacobi
    # exchange), less the unserved power: ∑_{k>=1} (P_fc + P_bat + P_unserved)_k = ∑_{k<n-1} P_el,k
    motor = run.signal('motor_electrical_power')[:, 0]
    unserved_kj = run.signal('unserved_power')[1:, 0].sum() * DT_S / 1e3
    source_kj = numbers['fc_energy_kj'] + numbers['battery_energy_kj']
    first_kj = (run.signal('fc_power')[0, 0] + run.signal('bat_power')[0, 0]) * DT_S / 1e3
    assert_allclose(
        source_kj - first_kj + unserved_kj,
        motor[:-1].sum() * DT_S / 1e3,
        rtol=0,
        atol=1e-9 * np.abs(motor).sum() * DT_S / 1e3,
    )
    # stack efficiency on the published LHV is that of a PEM system (56 %), and the
    # SPEC's rounded LHV the fuel cell reports with is within 0.05 % of it
    eff = numbers['fc_energy_kj'] * 1e3 / (numbers['hydrogen_g'] * 1e-3 * H2_LHV_J_PER_KG)
    assert 0.45 < eff < 0.65
    assert abs(fc.h2_lower_heating_value_j_per_kg / H2_LHV_J_PER_KG - 1) < 5e-4
    # SOC: coulomb counting of the recorded current with the capacity law of the pack,
    # Q(T) = N_p Q_cell (1 + alpha (T - T_ref))
    bat = p1.battery
    temp_k = run.signal('bat_temperature')[:, 0]
    capacity_c = (
        3600
        * bat.n_parallel
        * bat.cell_capacity_ah
        * (1 + bat.capacity_temperature_coefficient_per_k * (temp_k - bat.reference_temperature_k))
    )
    soc_end = run.signal('soc')[0, 0] - np.sum(run.signal('bat_current')[:, 0] * DT_S / capacity_c)
    assert_allclose(numbers['final_soc'], soc_end, rtol=0, atol=1e-12)


def test_paper_literal_cannot_follow_wltc(literal_run, default_run, cycle, record_property):
    """The study's 4 x 2.5 kW peak motors cannot give a 1600 kg car WLTC's ~49 kW: a shortfall."""
    _, p2, run = literal_run
    numbers = _headline(run, cycle)
    shortfall_km = numbers['cycle_distance_km'] - numbers['distance_km']
    for key, value in numbers.items():
        record_property(f'paper_literal_{key}', value)
    record_property('paper_literal_shortfall_km', shortfall_km)
    print(
        f'\npaper_literal: distance {numbers["distance_km"]:.3f} of '
        f'{numbers["cycle_distance_km"]:.3f} km '
        f'(shortfall {shortfall_km:.3f} km, '
        f'{100 * shortfall_km / numbers["cycle_distance_km"]:.1f} %), '
        f'{100 * (1 - numbers["band_share"]):.1f} % of the cycle outside the WLTP band'
    )
    assert shortfall_km > 0.1 * numbers['cycle_distance_km']
    assert numbers['band_share'] < 0.9
    # the motors are the limit: the demand (saturated by the driver) sits on the
    # envelope for long stretches, so does the torque; shaft power <= 4 x 2.5 kW
    demand = run.signal('site2.torque_demand')[:, 0]
    limit = run.signal('motor_torque_limit')[:, 0]
    torque = run.signal('motor_torque')[:, 0]
    saturated = (demand > 0) & (demand >= limit - 1e-9)
    record_property('paper_literal_saturated_share', float(saturated.mean()))
    assert saturated.mean() > 0.3  # about 72 %
    assert_allclose(torque[saturated], limit[saturated], rtol=1e-12)
    p_mech = run.signal('motor_mechanical_power')[:, 0]
    assert p_mech.max() <= p2.motor.n_motors * p2.motor.peak_power_w * (1 + 1e-9)


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
def test_dc_bus_energy_balance(preset, default_run, literal_run):
    """∫ (P_fc + P_bat) dt = ∫ P_motor,el dt within 0.1 % (one-step exchange lag included)."""
    _, _, run = default_run if preset == 'default' else literal_run
    source_j = (run.signal('fc_power')[:, 0] + run.signal('bat_power')[:, 0]).sum() * DT_S
    motor_j = run.signal('motor_electrical_power')[:, 0].sum() * DT_S
    assert_allclose(source_j, motor_j, rtol=1e-3)
    assert_allclose(run.final('site2.motor_electrical_energy')[0], motor_j, rtol=1e-9)
    # site 2's own account of the supply it was told about closes the same way
    assert abs(run.final('site2.bus_energy_error')[0]) < 1e-3 * abs(motor_j)


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
def test_wheel_energy_balance(preset, default_run, literal_run):
    """Motor work after the transmission - brake work = road-load work + ΔE_kin within 0.5 %.

    Rebuilt from the recorded outputs with the SPEC road-load equations (not from the
    kernel's integrals), then checked against the kernel's integrals.
    """
    _, p2, run = default_run if preset == 'default' else literal_run
    veh = p2.vehicle
    v = run.signal('vehicle_speed')[:, 0]
    v_next = np.append(v[1:], run.site2_state[0, 0])
    v_mid = 0.5 * (v + v_next)
    torque = run.signal('motor_torque')[:, 0]
    eta_t, i, r = veh.transmission_efficiency, veh.transmission_ratio, veh.tyre_radius_m
    f_motor = np.where(torque >= 0, torque * i * eta_t / r, torque * i / (eta_t * r))
    f_roll = veh.mass_kg * veh.gravity_m_s2 * veh.rolling_resistance * (v > 0)
    f_aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v**2
    f_brake = run.signal('brake_force')[:, 0]
    motor_j = np.sum(f_motor * v_mid) * DT_S
    brake_j = np.sum(f_brake * v_mid) * DT_S
    road_j = np.sum((f_roll + f_aero) * v_mid) * DT_S
    kin_j = 0.5 * veh.mass_kg * veh.rotational_mass_factor * v_next[-1] ** 2
    assert motor_j > 0 and road_j > 0
    assert_allclose(motor_j - brake_j, road_j + kin_j, rtol=5e-3)
    # the kernel's own integrals close to rounding error
    fin = run.final
    left = fin('site2.drive_work')[0] - fin('site2.brake_work')[0]
    right = (
        fin('site2.rolling_work')[0]
        + fin('site2.aero_work')[0]
        + fin('site2.grade_work')[0]
        + kin_j
    )
    assert_allclose(left, right, rtol=1e-9)
    assert_allclose(fin('site2.drive_work')[0], motor_j, rtol=5e-3)


def test_hydrogen_follows_faraday(default_run):
    """m_H2 = (1 + f_purge) N ∫ I dt M_H2 / (2 F), published F and M_H2, to rounding error."""
    p1, _, run = default_run
    fc = p1.fuel_cell
    current = run.signal('fc_current')[:, 0]
    assert_allclose(run.final('site1.h2_consumed')[0], _faraday_h2_kg(fc, current), rtol=1e-9)
    # the same law step by step: the recorded mass flow of every step
    flow = (
        (1 + fc.purge_fraction)
        * fc.n_cells
        * current
        * H2_MOLAR_MASS_KG_PER_MOL
        / (2 * FARADAY_C_PER_MOL)
    )
    assert_allclose(run.signal('h2_mass_flow')[:, 0], flow, rtol=1e-12, atol=0)
    # the reported stack efficiency is U I / (m_dot LHV), LHV = 1.2e5 kJ/kg (SPEC)
    power = run.signal('fc_power')[:, 0]
    on = current > 0
    assert_allclose(
        run.signal('fc_efficiency')[on, 0],
        power[on] / (flow[on] * PUBLISHED.H2_LHV_SPEC_J_PER_KG),
        rtol=1e-9,
    )
    # stack efficiency on the published LHV is that of a PEM system, 40-70 %
    eff = power.sum() * DT_S / (run.final('site1.h2_consumed')[0] * H2_LHV_J_PER_KG)
    assert 0.4 < eff < 0.7


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
def test_ecu_keeps_fuel_cell_in_bounds_and_rate_limit(preset, default_run, literal_run):
    p1, _, run = default_run if preset == 'default' else literal_run
    fc = p1.fuel_cell
    p_fc = run.signal('fc_power')[:, 0]
    assert p_fc.min() >= fc.min_power_w * (1 - 1e-9)
    assert p_fc.max() <= fc.rated_power_w * (1 + 1e-9)
    rate = np.abs(np.diff(p_fc)) / DT_S
    assert rate.max() <= fc.power_rate_limit_w_per_s * (1 + 1e-6)
    # power following: the fuel cell reaches its rated power on the high-speed parts
    if preset == 'default':
        assert p_fc.max() > 0.99 * fc.rated_power_w


def test_soc_stays_in_the_documented_band(default_run):
    _, _, run = default_run
    soc = run.signal('soc')[:, 0]
    print(
        f'\nSOC over WLTC: min {soc.min():.4f}, max {soc.max():.4f}, '
        f'final {run.final("site1.soc")[0]:.4f}'
    )
    assert SOC_BAND[0] <= soc.min() and soc.max() <= SOC_BAND[1]


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
def test_no_unserved_power(preset, default_run, literal_run):
    _, _, run = default_run if preset == 'default' else literal_run
    unserved = run.signal('unserved_power')[:, 0]
    assert np.abs(unserved).max() < 1.0  # [W]
    # the battery never leaves its current limits (pack: -45 A charge, 500 A discharge)
    current = run.signal('bat_current')[:, 0]
    assert current.min() >= -45.0 - 1e-9 and current.max() <= 500.0 + 1e-9


def test_jacobi_exchange_one_step_lag(default_run):
    """Site 1 sees site 2's speed of the previous step, site 2 site 1's torque of the previous
    step."""
    _, _, run = default_run
    assert_allclose(
        run.signal('feedback_speed')[1:, 0], run.signal('vehicle_speed')[:-1, 0], rtol=0, atol=0
    )
    assert_allclose(
        run.signal('site2.torque_demand')[1:, 0],
        run.signal('site1.torque_demand')[:-1, 0],
        rtol=0,
        atol=0,
    )
    assert_allclose(
        run.signal('supply_power')[1:, 0], run.signal('source_power')[:-1, 0], rtol=0, atol=0
    )
    assert (
        run.signal('feedback_speed')[0, 0] == 0.0 and run.signal('site2.torque_demand')[0, 0] == 0.0
    )


def test_batch_rows_match_a_single_run(cycle, default_run):
    p1, p2, single = default_run
    v_ref = single.v_ref[:6001]  # first 60 s
    run = run_direct(p1, p2, v_ref, dt_s=DT_S, batch=3, record_every=10)
    assert_allclose(run.site2[:, 1, :], run.site2[:, 0, :], rtol=0, atol=0)
    assert_allclose(run.site2[:, 2, 1], single.site2[:6000:10, 0, 1], rtol=0, atol=0)
    assert run.time_s[1] == pytest.approx(0.1) and run.site1.shape == (600, 3, len(run.site1_names))

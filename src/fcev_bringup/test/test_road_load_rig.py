# SPDX-License-Identifier: Apache-2.0
"""The offline engine with site 2's road load as a rig: a chassis dynamometer
(docs/design.md, "Rig seam").

The engine's dynamometer is the model of ``fcev_rig.road_load`` stepped with site 2's wheel
torque of each step, its speed used by the site one step later. An ideal dynamometer with
the site's own vehicle drives exactly as the model does; one with a lag drives nearly so;
one emulating a car 10 % heavier takes more wheel energy, by what the energy balance of
the car it emulates predicts (wheel work = kinetic energy + road-load work along the
measured speeds); with the motors as a rig too, the dynamometer's speed is the one the
motor bench holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcev_bringup.engine.simulate import balance_errors, simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.rigs import rig_config
from fcev_site2.params import VehicleParams
from fcev_site2.site import SITE2_OUTPUTS

IDEAL = {'lag_s': 0.0, 'rate_limit_nm_per_s': 1.0e9}
LAG = {'lag_s': 0.02, 'rate_limit_nm_per_s': 20000.0}
HEAVY = {'mass_kg': 1760.0}  # the site's 1600 kg + 10 %
#: The road load as a model, as an ideal rig, as a rig with lag, as an ideal rig of a car
#: 10 % heavier, and both the motors and the road load as rigs with lag.
SPECS = {
    'model': {},
    'ideal': {'road_load': {'actuator': IDEAL}},
    'lag': {'road_load': {'actuator': LAG}},
    'heavy': {'road_load': {'actuator': IDEAL, 'vehicle': HEAVY}},
    'both': {'road_load': {'actuator': LAG}, 'motor': {}},
}


def _experiment(rigs):
    data = {
        'name': 'road_load_rig',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 629.0},
        'step_s': 0.01,
        'recording_period_s': 0.01,
        'link': {'delay_s': 0.0},
        'compensation': [{'compensator': 'none'}],
    }
    if rigs:
        data['rigs'] = rigs
    return parse_experiment(data)


@pytest.fixture(scope='module')
def runs():
    return {name: simulate(_experiment(rigs)) for name, rigs in SPECS.items()}


def _column(result, name):
    return result.site2[0, :, SITE2_OUTPUTS.index(name)]


def _wheel_balance(result, vehicle):
    """(wheel work, kinetic energy + road-load work) [J] of the emulated car ``vehicle``
    (VehicleParams) along the measured speeds, step by step: the wheel force of step
    ``k`` acts over the travel from ``v_k`` to ``v_{k+1}`` (the dynamometer's speeds the
    site used at steps ``k`` and ``k + 1``)."""
    force = _column(result, 'drive_force') - _column(result, 'brake_force')
    v = _column(result, 'vehicle_speed')
    travel = 0.5 * (v[:-1] + v[1:]) * result.dt_s
    # the car never stops within a step on this segment (it would move for less than dt)
    assert not np.any((v[:-1] > 0.0) & (v[1:] == 0.0))
    k = vehicle.kernel()
    moving = v[:-1] > 0.0
    rolling = moving * k.mass_kg * k.gravity_m_s2 * k.rolling_resistance
    aero = 0.5 * k.air_density_kg_m3 * k.drag_coefficient * k.frontal_area_m2 * v[:-1] ** 2
    grade = k.mass_kg * k.gravity_m_s2 * np.sin(k.road_grade_rad)
    kinetic = 0.5 * k.mass_kg * k.rotational_mass_factor * (v[-1] ** 2 - v[0] ** 2)
    return (force[:-1] * travel).sum(), kinetic + ((rolling + aero + grade) * travel).sum()


def test_the_rigs_section_takes_the_dynamometers_own_parameters_naming_the_key():
    rig = rig_config(_experiment({'road_load': {'vehicle': HEAVY}}).rigs, 'road_load')
    assert rig.params.vehicle.mass_kg == 1760.0
    assert rig.site_parameters()['road_load.source'] == 'rig'
    with pytest.raises(ValueError, match=r'rigs\.road_load\.vehicle\.mass_kg'):
        _experiment({'road_load': {'vehicle': {'mass_kg': 0.0}}})
    with pytest.raises(ValueError, match=r'rigs\.road_load\.motor'):
        _experiment({'road_load': {'motor': {}}})
    # one site, one timeout and age limit for all its rigs
    with pytest.raises(ValueError, match=r'rigs\.road_load\.timeout_s.*rigs\.motor\.timeout_s'):
        _experiment({'motor': {'timeout_s': 0.5}, 'road_load': {'timeout_s': 1.0}})
    both = _experiment({'motor': {'timeout_s': 1.0}, 'road_load': {'timeout_s': 1.0}}).rigs
    assert [r.timeout_s for r in both] == [1.0, 1.0]


def test_an_ideal_dynamometer_with_the_sites_vehicle_drives_exactly_as_the_model(runs):
    model, ideal = runs['model'], runs['ideal']
    np.testing.assert_array_equal(ideal.site2, model.site2)
    np.testing.assert_array_equal(ideal.site1, model.site1)
    assert np.max(_column(ideal, 'vehicle_speed')) > 12.0


def test_a_lagging_dynamometer_drives_the_car_as_the_model_does_to_within_a_percent(runs):
    model, lag = runs['model'], runs['lag']
    v_model, v_lag = _column(model, 'vehicle_speed'), _column(lag, 'vehicle_speed')
    assert 0.0 < np.max(np.abs(v_lag - v_model)) < 0.01 * np.max(v_model)
    w_model = _wheel_balance(model, VehicleParams())[0]
    assert _wheel_balance(lag, VehicleParams())[0] == pytest.approx(w_model, rel=1e-2)


@pytest.mark.parametrize('which', ['ideal', 'lag', 'heavy', 'both'])
def test_both_bus_balances_hold_with_a_dynamometer(runs, which):
    errors = balance_errors(runs[which])
    assert errors['bus_energy'][0] < 5e-3 and errors['unserved'][0] < 1e-9


@pytest.mark.parametrize(
    'which,vehicle',
    [('ideal', VehicleParams()), ('heavy', VehicleParams(**HEAVY))],
    ids=['site-car', 'heavier-car'],
)
def test_the_wheel_work_is_the_emulated_cars_kinetic_energy_plus_road_load_work(
    runs, which, vehicle
):
    wheel, balance = _wheel_balance(runs[which], vehicle)
    assert wheel > 1.0e5
    assert wheel == pytest.approx(balance, rel=1e-9)


def test_ten_percent_more_mass_takes_the_wheel_energy_the_energy_balance_predicts(runs):
    ideal, heavy = runs['ideal'], runs['heavy']
    w_ideal, _ = _wheel_balance(ideal, VehicleParams())
    w_heavy, _ = _wheel_balance(heavy, VehicleParams(**HEAVY))
    # the driver follows the same speed trace: the inertia and the rolling resistance
    # (both proportional to the mass) take 10 % more, the drag the same
    v = _column(ideal, 'vehicle_speed')
    travel = 0.5 * (v[:-1] + v[1:]) * ideal.dt_s
    k = VehicleParams().kernel()
    kinetic = 0.5 * k.mass_kg * k.rotational_mass_factor * (v[-1] ** 2 - v[0] ** 2)
    rolling = (k.mass_kg * k.gravity_m_s2 * k.rolling_resistance * (v[:-1] > 0.0) * travel).sum()
    predicted = 0.1 * (kinetic + rolling) / w_ideal
    measured = w_heavy / w_ideal - 1.0
    assert 0.05 < measured == pytest.approx(predicted, rel=0.05)


def test_with_the_motors_as_a_rig_the_dynamometers_speed_is_the_one_the_motors_hold(runs):
    both = runs['both']
    gear = 1.0 / VehicleParams().tyre_radius_m
    # the motor bench held, at step k, the speed the dynamometer measured for step k
    np.testing.assert_array_equal(
        _column(both, 'motor_speed')[1:], _column(both, 'vehicle_speed')[:-1] * gear
    )
    v_model = _column(runs['model'], 'vehicle_speed')
    assert np.max(np.abs(_column(both, 'vehicle_speed') - v_model)) < 0.01 * np.max(v_model)

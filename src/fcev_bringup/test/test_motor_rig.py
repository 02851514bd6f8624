# SPDX-License-Identifier: Apache-2.0
"""The offline engine with site 2's in-wheel motors as a rig (docs/design.md, "Rig seam").

The engine's motor rig is the model of ``fcev_rig.motor`` stepped with site 2's command of
each step (torque set-point, the vehicle's shaft speed), its measurement used by the site
one step later; the power request and both sites' bus balances are the measured power; and
a bench 5 % less efficient at its rated point draws more electrical energy over the same
drive, by what its efficiency map predicts at the measured operating points.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcev_bringup.engine.simulate import balance_errors, simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.rigs import rig_config
from fcev_site2.motor import motors_power
from fcev_site2.params import MotorParams, Site2Params
from fcev_site2.site import (
    SITE2_OUTPUTS,
    STATE_MOTOR_ELECTRICAL_ENERGY,
    STATE_MOTOR_MECHANICAL_ENERGY,
)

IDEAL = {'actuator': {'lag_s': 0.0, 'rate_limit_nm_per_s': 1.0e9}}
LAG = {'lag_s': 0.02, 'rate_limit_nm_per_s': 5000.0}
WORSE = {'rated_efficiency': 0.874}  # 0.92 - 5 %
#: The motors as a model, as an ideal rig, as a rig with lag, as a less efficient rig.
SPECS = {
    'model': None,
    'ideal': IDEAL,
    'rig': {'actuator': LAG},
    'worse': {'actuator': LAG, 'motor': WORSE},
}


def _experiment(rig=None):
    data = {
        'name': 'motor_rig',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 629.0},
        'step_s': 0.01,
        'recording_period_s': 0.01,
        'link': {'delay_s': 0.0},
        'compensation': [{'compensator': 'none'}],
    }
    if rig is not None:
        data['rigs'] = {'motor': rig}
    return parse_experiment(data)


@pytest.fixture(scope='module')
def runs():
    return {name: simulate(_experiment(spec)) for name, spec in SPECS.items()}


def _column(result, name):
    return result.site2[0, :, SITE2_OUTPUTS.index(name)]


def _model_power(motor, torque, speed):
    """Electrical power of ``motor`` (MotorParams) for total torques at shaft speeds [W]."""
    p = Site2Params(motor=motor).kernel()
    return np.array([motors_power(p, t, w)[2] for t, w in zip(torque, speed)])


def test_the_rigs_section_takes_the_motor_rigs_own_parameters_naming_the_key():
    rig = rig_config(_experiment({'motor': WORSE}).rigs, 'motor')
    assert rig.params.motor.rated_efficiency == 0.874
    assert rig.site_parameters()['motor.source'] == 'rig'
    with pytest.raises(ValueError, match=r'rigs\.motor\.actuator\.rate_limit_nm_per_s'):
        _experiment({'actuator': {'rate_limit_nm_per_s': -1.0}})
    with pytest.raises(ValueError, match=r'rigs\.motor\.fuel_cell'):
        _experiment({'fuel_cell': {}})


def test_the_site_uses_the_ideal_rigs_measurement_of_the_previous_step(runs):
    result = runs['ideal']
    torque, speed = _column(result, 'motor_torque'), _column(result, 'motor_speed')
    power = _column(result, 'motor_electrical_power')
    assert (torque[0], speed[0], power[0]) == (0.0, 0.0, 0.0)  # nothing measured at step 0
    # the dynamometer held the shaft speed the vehicle had one step earlier
    gear = 1.0 / Site2Params().vehicle.tyre_radius_m
    np.testing.assert_array_equal(speed[1:], _column(result, 'vehicle_speed')[:-1] * gear)
    # and the rig's motors (the site's) drew what the site's model draws at that point
    np.testing.assert_array_equal(power, _model_power(MotorParams(), torque, speed))
    assert np.max(power) > 20e3 and np.min(power) < -1e3  # motoring and regenerating


@pytest.mark.parametrize('which', ['model', 'ideal', 'rig', 'worse'])
def test_the_power_request_and_both_bus_balances_are_the_measured_power(runs, which):
    result = runs[which]
    np.testing.assert_array_equal(
        _column(result, 'power_request'), _column(result, 'motor_electrical_power')
    )
    drawn = result.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY]
    assert drawn == pytest.approx(_column(result, 'motor_electrical_power').sum() * 0.01)
    errors = balance_errors(result)
    assert errors['bus_energy'][0] < 5e-3 and errors['unserved'][0] < 1e-9


def test_a_lagging_rig_drives_the_car_as_the_model_does_to_within_a_percent(runs):
    model, rig = runs['model'], runs['rig']
    v_model, v_rig = _column(model, 'vehicle_speed'), _column(rig, 'vehicle_speed')
    assert np.max(np.abs(v_rig - v_model)) < 0.01 * np.max(v_model)
    e_model = model.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY]
    e_rig = rig.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY]
    assert e_rig == pytest.approx(e_model, rel=5e-3)


def test_five_percent_less_motor_efficiency_draws_what_the_efficiency_map_predicts(runs):
    rig, worse = runs['rig'], runs['worse']
    # the same drive: torque and speed do not depend on the motors' losses
    for name in ('motor_torque', 'motor_speed', 'vehicle_speed'):
        np.testing.assert_array_equal(_column(worse, name), _column(rig, name))
    torque, speed = _column(rig, 'motor_torque'), _column(rig, 'motor_speed')
    dt = rig.dt_s
    e_rig = rig.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY]
    e_worse = worse.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY]
    predicted = (_model_power(MotorParams(**WORSE), torque, speed).sum() * dt - e_rig) / e_rig
    measured = e_worse / e_rig - 1.0
    assert 0.05 < measured == pytest.approx(predicted, rel=1e-9)
    # rough check: the rated-point loss grows by (1/0.874 - 1) / (1/0.92 - 1) - 1 = 66 %;
    # the clipped efficiencies (eta_min at low power) take part of it away
    e_mech = rig.site2_state[0, STATE_MOTOR_MECHANICAL_ENERGY]
    rough = ((1 / 0.874 - 1) / (1 / 0.92 - 1) - 1) * (e_rig - e_mech) / e_rig
    assert 0.6 * rough < measured < rough
    # site 1's sources deliver it: the fuel cell and the battery, more than for the rig
    source_rig = rig.total('source_energy')[0]
    source_worse = worse.total('source_energy')[0]
    assert source_worse - source_rig == pytest.approx(e_worse - e_rig, rel=5e-3)

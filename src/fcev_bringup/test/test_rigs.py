# SPDX-License-Identifier: Apache-2.0
"""Experiment files name rigs, and the offline engine runs the rig physics in its loop.

The engine's fuel cell rig is the model of ``fcev_rig`` stepped with the site's set-point
of each step, its measurement used by the site one step later (the lock-step exchange of
docs/design.md, "Rig seam"); the site's bus balances with the measured power; and a bench
with 10 % more ohmic resistance burns more hydrogen for the same energy, by what the
polarisation curve predicts.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcev_bringup.engine.simulate import balance_errors, simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.rigs import rig_config
from fcev_rig.model import RIG_OUTPUTS, RigParams, rig_step
from fcev_site1.fuel_cell import steady_state_current_a
from fcev_site1.site import SITE1_OUTPUTS

FC_COLUMNS = (
    'fc_voltage',
    'fc_current',
    'fc_power',
    'h2_mass_flow',
    'h2_consumed',
    'fc_efficiency',
)
WORSE_STACK = {'ohmic_resistance_ohm': 0.00033, 'peak_power_w': 6300.0}


def _experiment(rig=None, step_recording=True):
    data = {
        'name': 'rigs',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 629.0},
        'step_s': 0.01,
        'link': {'delay_s': 0.0},
        'compensation': [{'compensator': 'none'}],
    }
    if step_recording:
        data['recording_period_s'] = 0.01
    if rig is not None:
        data['rigs'] = {'fuel_cell': rig}
    return parse_experiment(data)


LAG = {'lag_s': 0.1, 'rate_limit_w_per_s': 5000.0}
#: The fuel cell as a model, as a rig with the model's stack, as a rig with 10 % more R.
SPECS = {
    'model': None,
    'rig': {'actuator': LAG},
    'worse': {'actuator': LAG, 'fuel_cell': WORSE_STACK},
}


@pytest.fixture(scope='module')
def runs():
    return {name: simulate(_experiment(spec)) for name, spec in SPECS.items()}


def _columns(result, names):
    return np.stack([result.site1[0, :, SITE1_OUTPUTS.index(n)] for n in names], axis=-1)


def test_the_rigs_section_is_validated_naming_the_key():
    with pytest.raises(ValueError, match=r'rigs\.fuel_cell\.actuator\.lag_s'):
        _experiment({'actuator': {'lag_s': -1.0}})
    with pytest.raises(ValueError, match=r'rigs\.gearbox'):
        parse_experiment({'rigs': {'gearbox': {}}})
    with pytest.raises(ValueError, match=r'rigs\.fuel_cell\.timeout_s'):
        _experiment({'timeout_s': 0.01, 'max_age_s': 0.05})
    rig = rig_config(_experiment({'fuel_cell': WORSE_STACK}).rigs, 'fuel_cell')
    assert rig.params.fuel_cell.ohmic_resistance_ohm == 0.00033
    assert rig.site_parameters() == {
        'fuel_cell.source': 'rig',
        'rig.timeout_s': 0.5,
        'rig.max_age_s': 0.05,
    }


def test_without_rigs_the_engine_records_no_rig(runs):
    assert runs['model'].fuel_cell_rig.shape == (1, 0, len(RIG_OUTPUTS))


@pytest.mark.parametrize('which', ['rig', 'worse'])
def test_the_site_uses_the_rigs_measurement_of_the_previous_step(runs, which):
    result = runs[which]
    rig = result.fuel_cell_rig[0]
    used = _columns(result, FC_COLUMNS)
    assert np.array_equal(used[0], np.zeros(len(FC_COLUMNS)))  # nothing measured before step 0
    assert np.array_equal(used[1:], rig[:-1])


@pytest.mark.parametrize('which', ['rig', 'worse'])
def test_the_rig_answers_the_sites_set_points_with_the_rig_model(runs, which):
    result = runs[which]
    params = rig_config(_experiment(SPECS[which]).rigs, 'fuel_cell').params
    setpoints = _columns(result, ('fc_power_setpoint',))[:, 0]
    kernel, state = params.kernel(), params.initial_state(1)
    out = np.zeros((1, len(RIG_OUTPUTS)))
    replay = np.empty((setpoints.size, len(RIG_OUTPUTS)))
    for k, c in enumerate(setpoints):
        rig_step(kernel, state, np.array([c]), result.dt_s, out)
        replay[k] = out[0]
    assert np.array_equal(replay, result.fuel_cell_rig[0])


@pytest.mark.parametrize('which', ['model', 'rig', 'worse'])
def test_the_bus_balances_with_the_measured_power(runs, which):
    result = runs[which]
    fc, bat, source, req = _columns(
        result, ('fc_power', 'bat_power', 'source_power', 'power_request')
    ).T
    np.testing.assert_array_equal(source, fc + bat)
    assert np.max(np.abs(req - source)) < 1e-6  # the battery serves the rest, unserved 0
    assert balance_errors(result)['bus_energy'][0] < 5e-3


def test_ten_percent_more_resistance_burns_the_hydrogen_the_polarisation_curve_predicts(runs):
    rig, worse = runs['rig'], runs['worse']
    e_rig, e_worse = rig.total('fc_energy')[0], worse.total('fc_energy')[0]
    h2_rig = rig.fuel_cell_rig[0, -1, RIG_OUTPUTS.index('h2_consumed')]
    h2_worse = worse.fuel_cell_rig[0, -1, RIG_OUTPUTS.index('h2_consumed')]
    # power-following: the energy is what the ECU asked, the same to within 0.5 %
    assert abs(e_worse / e_rig - 1.0) < 5e-3
    # prediction: steady-state current at each measured power, R + R_a up by 0.03 mohm
    p = rig.fuel_cell_rig[0, :, RIG_OUTPUTS.index('power')]
    base = RigParams().fuel_cell
    i_old = [
        steady_state_current_a(x, base.n_cells, base.open_circuit_voltage_v, 0.0009) for x in p
    ]
    i_new = [
        steady_state_current_a(x, base.n_cells, base.open_circuit_voltage_v, 0.00093) for x in p
    ]
    predicted = sum(i_new) / sum(i_old) - 1.0
    measured = h2_worse / h2_rig - 1.0
    assert predicted > 0.005 and measured > 0.0
    assert measured == pytest.approx(predicted, rel=0.25)

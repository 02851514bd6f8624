# SPDX-License-Identifier: Apache-2.0
"""The offline engine with site 1's battery pack as a rig (a battery cycler; docs/design.md,
"Rig seam").

The engine's battery rig is the model of ``fcev_rig.battery`` stepped with site 1's power
set-point of each step (what the bus needs from the pack: power request minus fuel cell
power), its measurement used by the site one step later: the site's battery outputs are
the measured ones, its bus balance holds with the measured power and its ECU takes the
measured SOC. A pack with 10 % more internal resistance loses what I^2 R predicts at the
measured currents, and the SOC the cycler reports is the coulomb count of its current.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcev_bringup.engine.simulate import simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.rigs import rig_config
from fcev_rig.battery import BATTERY_RIG_OUTPUTS
from fcev_rig.model import RIG_OUTPUTS
from fcev_site1.battery import BatteryParams, cell_open_circuit_voltage
from fcev_site1.site import SITE1_OUTPUTS, Site1Params

DT = 0.01
IDEAL = {'lag_s': 0.0, 'rate_limit_w_per_s': 1.0e9}
WORSE = {'cell_resistance_ohm': 0.011}  # 0.01 + 10 %
#: The pack as a model, as an ideal rig, as a rig with the cycler's default power loop
#: (20 ms, 1 MW/s), as such a rig with 10 % more resistance, as an ideal rig half empty.
SPECS = {
    'model': None,
    'ideal': {'actuator': IDEAL},
    'rig': {},
    'worse': {'battery': WORSE},
    'low': {'actuator': IDEAL, 'battery': {'initial_soc': 0.5}},
}
VOLT, AMP, SOC, TEMP = (
    BATTERY_RIG_OUTPUTS.index(f) for f in ('voltage', 'current', 'percentage', 'temperature')
)


def _experiment(rig=None):
    data = {
        'name': 'battery_rig',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 629.0},
        'step_s': DT,
        'recording_period_s': DT,
        'link': {'delay_s': 0.0},
        'compensation': [{'compensator': 'none'}],
    }
    if rig is not None:
        data['rigs'] = {'battery': rig}
    return parse_experiment(data)


@pytest.fixture(scope='module')
def runs():
    return {name: simulate(_experiment(spec)) for name, spec in SPECS.items()}


def _column(result, name):
    return result.site1[0, :, SITE1_OUTPUTS.index(name)]


def _ohmic(result, pack):
    """(loss from the measured voltage drop, I^2 R at the measured currents) [J]."""
    rig = result.battery_rig[0]
    k = pack.kernel()
    ocv = np.array([k.n_series * cell_open_circuit_voltage(k, s) for s in rig[:, SOC]])
    current = -rig[:, AMP]  # + discharging
    measured = np.sum((ocv - rig[:, VOLT]) * current) * DT
    return measured, np.sum(current**2 * pack.pack_resistance_ohm) * DT


def test_the_rigs_section_takes_the_battery_rigs_own_parameters_naming_the_key():
    rig = rig_config(_experiment({'battery': WORSE}).rigs, 'battery')
    assert rig.params.battery.cell_resistance_ohm == 0.011
    assert rig.site_parameters()['battery.source'] == 'rig'
    with pytest.raises(ValueError, match=r'rigs\.battery\.actuator\.rate_limit_w_per_s'):
        _experiment({'actuator': {'rate_limit_w_per_s': -1.0}})
    with pytest.raises(ValueError, match=r'rigs\.battery\.battery\.initial_soc'):
        _experiment({'battery': {'initial_soc': 1.5}})
    with pytest.raises(ValueError, match=r'rigs\.battery\.motor'):
        _experiment({'motor': {}})


def test_the_site_uses_the_rigs_measurement_of_the_previous_step_as_sent(runs):
    result = runs['rig']
    # sensor_msgs/BatteryState carries float32: the site uses the rounded values
    rig = result.battery_rig[0].astype(np.float32).astype(np.float64)
    assert not np.array_equal(rig, result.battery_rig[0])
    assert _column(result, 'bat_voltage')[0] == 0.0  # none yet at step 0
    assert _column(result, 'soc')[0] == BatteryParams().initial_soc  # held
    np.testing.assert_array_equal(_column(result, 'bat_voltage')[1:], rig[:-1, VOLT])
    np.testing.assert_array_equal(_column(result, 'bat_current')[1:], -rig[:-1, AMP])
    np.testing.assert_array_equal(_column(result, 'soc')[1:], rig[:-1, SOC])
    np.testing.assert_array_equal(_column(result, 'bat_temperature')[1:], rig[:-1, TEMP] + 273.15)


@pytest.mark.parametrize('name', ['ideal', 'rig', 'worse'])
def test_the_bus_balance_holds_with_the_measured_battery_power(runs, name):
    result = runs[name]
    p_bat = _column(result, 'bat_power')
    assert np.array_equal(p_bat, _column(result, 'bat_voltage') * _column(result, 'bat_current'))
    source = _column(result, 'fc_power') + p_bat
    assert np.array_equal(_column(result, 'source_power'), source)
    # what the bus lacks is the cycler's lag behind its set-point, a fraction of what it served
    requested = np.sum(np.abs(_column(result, 'power_request'))) * DT
    unserved = np.sum(_column(result, 'unserved_power')) * DT
    assert abs(unserved) <= 5e-3 * requested
    assert np.sum(p_bat) * DT > 1.0e5  # the pack served a good part of the drive


def test_an_ideal_rig_with_the_sites_pack_serves_the_drive_as_the_model_does(runs):
    model, ideal = runs['model'], runs['ideal']
    e_model = np.sum(_column(model, 'bat_power')) * DT
    e_ideal = np.sum(_column(ideal, 'bat_power')) * DT
    # one step later than the model, no lag: the same energy to 0.5 %, the same final SOC
    assert e_ideal == pytest.approx(e_model, rel=5e-3)
    assert ideal.battery_rig[0, -1, SOC] == pytest.approx(_column(model, 'soc')[-1], abs=2e-5)


def test_the_ecu_takes_the_measured_soc(runs):
    result = runs['low']
    ecu = Site1Params().kernel().ecu
    soc = result.battery_rig[0, :-1, SOC].astype(np.float32).astype(np.float64)  # as sent
    assert soc[0] == 0.5  # the bench's pack, not the site's 0.6
    p_req = _column(result, 'power_request')[1:]
    target = p_req + ecu.soc_gain_w * (ecu.soc_target - soc)
    expected = np.clip(target, ecu.fc_min_power_w, ecu.fc_rated_power_w)
    expected[p_req < 0.0] = ecu.fc_min_power_w
    np.testing.assert_array_equal(_column(result, 'fc_power_command')[1:], expected)
    # below its target the fuel cell works harder than with the site's own pack
    fc_low = np.sum(_column(result, 'fc_power')) * DT
    fc_ideal = np.sum(_column(runs['ideal'], 'fc_power')) * DT
    assert fc_low > 1.05 * fc_ideal


@pytest.mark.parametrize(
    ('name', 'pack'),
    [('rig', BatteryParams()), ('worse', BatteryParams(**WORSE))],
    ids=['site_pack', 'ten_percent_more_r'],
)
def test_the_ohmic_loss_is_what_i2r_predicts_at_the_measured_currents(runs, name, pack):
    measured, predicted = _ohmic(runs[name], pack)
    assert measured == pytest.approx(predicted, rel=1e-9)
    assert measured > 100.0  # [J]


def test_ten_percent_more_resistance_loses_about_ten_percent_more(runs):
    base, _ = _ohmic(runs['rig'], BatteryParams())
    worse, _ = _ohmic(runs['worse'], BatteryParams(**WORSE))
    # at the same power the current rises with the voltage sag: a little more than 10 %
    ratio = worse / base
    currents = runs['worse'].battery_rig[0, :, AMP], runs['rig'].battery_rig[0, :, AMP]
    assert ratio == pytest.approx(1.1 * np.sum(currents[0] ** 2) / np.sum(currents[1] ** 2))
    assert 1.10 <= ratio <= 1.11
    # both packs deliver the same energy to the bus (power following), the worse one draws
    # more charge for it: its SOC ends lower
    e = [np.sum(_column(runs[n], 'bat_power')) * DT for n in ('rig', 'worse')]
    assert e[1] == pytest.approx(e[0], rel=1e-4)
    assert runs['worse'].battery_rig[0, -1, SOC] < runs['rig'].battery_rig[0, -1, SOC]


@pytest.mark.parametrize('name', ['rig', 'worse'])
def test_the_soc_change_is_the_charge_drawn_over_the_capacity(runs, name):
    pack = BatteryParams(**(WORSE if name == 'worse' else {}))
    rig = runs[name].battery_rig[0]
    capacity_as = pack.pack_capacity_ah(rig[:, TEMP] + 273.15) * 3600.0
    predicted = np.sum(-rig[:-1, AMP] * DT / capacity_as[:-1])
    assert rig[0, SOC] - rig[-1, SOC] == pytest.approx(predicted, rel=1e-9)
    # and the charge itself, at the 46 A h of the pack near 25 C (the cells warm a little)
    charge = np.sum(-rig[:-1, AMP]) * DT
    assert rig[0, SOC] - rig[-1, SOC] == pytest.approx(charge / (46.0 * 3600.0), rel=1e-3)


def test_with_the_fuel_cell_a_rig_too_the_bus_balances_with_both_measurements():
    data = {
        'name': 'battery_and_fuel_cell_rigs',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 609.0},
        'step_s': DT,
        'recording_period_s': DT,
        'link': {'delay_s': 0.0},
        'compensation': [{'compensator': 'none'}],
        'rigs': {'fuel_cell': {}, 'battery': {}},
    }
    both = simulate(parse_experiment(data))
    fc = both.fuel_cell_rig[0]
    rig = both.battery_rig[0].astype(np.float32).astype(np.float64)
    # each rig's measurement of the previous step (the pack's as float32, as sent)
    np.testing.assert_array_equal(
        _column(both, 'fc_power')[1:], fc[:-1, RIG_OUTPUTS.index('power')]
    )
    np.testing.assert_array_equal(_column(both, 'bat_voltage')[1:], rig[:-1, VOLT])
    source = _column(both, 'fc_power') + _column(both, 'bat_power')
    assert np.array_equal(_column(both, 'source_power'), source)
    requested = np.sum(np.abs(_column(both, 'power_request'))) * DT
    assert abs(np.sum(_column(both, 'unserved_power')) * DT) <= 5e-3 * requested

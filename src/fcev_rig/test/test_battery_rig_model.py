# SPDX-License-Identifier: Apache-2.0
"""The battery rig model (a battery cycler): its power follows the analytic rate-limited
lag, with the site's pack it delivers what site 1's battery model delivers for the same
power, its voltage drop is I*R of the bench's own pack, its SOC is the coulomb count of its
current, it reports in the sign convention of ``sensor_msgs/BatteryState`` and its sensor
is seeded and quantised."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_rig.battery import (
    BATTERY_RIG_OUTPUTS,
    BatteryActuatorParams,
    BatteryRigParams,
    BatterySensor,
    BatterySensorParams,
    battery_measurement_fields,
    battery_rig_step,
)
from fcev_site1.battery import BatteryParams, battery_core, cell_open_circuit_voltage

DT = 0.01
IDEAL = BatteryActuatorParams(lag_s=0.0, rate_limit_w_per_s=1.0e9)
VOLT, AMP, SOC, TEMP = (
    BATTERY_RIG_OUTPUTS.index(f) for f in ('voltage', 'current', 'percentage', 'temperature')
)


def _run(params, commands):
    """Outputs of the rig for each power set-point [W], one step each, and the final state."""
    kernel, state = params.kernel(), params.initial_state(1)
    out = np.zeros((1, len(BATTERY_RIG_OUTPUTS)))
    rows = []
    for command in commands:
        battery_rig_step(kernel, state, np.array([command]), DT, out)
        rows.append(out[0].copy())
    return np.asarray(rows), state[0]


#: Power set-points [W], discharging and charging, within the pack's limits.
POWERS = [20000.0, 5000.0, -8000.0, 45000.0, -12000.0, 0.0]


def test_an_ideal_rig_with_the_sites_pack_delivers_what_the_site_model_does():
    params = BatteryRigParams(actuator=IDEAL)
    got, _ = _run(params, POWERS)
    k = BatteryParams().kernel()
    soc, temp = 0.6, 298.15
    for power, row in zip(POWERS, got):
        u, i, p, _ocv, soc_next, temp_next = battery_core(k, soc, temp, power, 298.15, DT)
        assert tuple(row) == (u, -i, soc, temp - 273.15)  # BatteryState: - discharging
        assert p == pytest.approx(power, rel=1e-12)
        soc, temp = soc_next, temp_next


def test_a_discharging_pack_reports_a_negative_current_and_the_discharging_status():
    got, _ = _run(BatteryRigParams(actuator=IDEAL), [20000.0, -8000.0])
    assert got[0, AMP] < 0.0 < got[1, AMP]
    fields = battery_measurement_fields(BatteryParams(), *got.T)
    assert list(fields['power_supply_status']) == [2, 1]  # DISCHARGING, CHARGING
    np.testing.assert_allclose(fields['charge'], got[:, SOC] * fields['capacity'], rtol=1e-15)
    assert fields['design_capacity'] == pytest.approx(46.0)


@pytest.mark.parametrize('lag_s', [0.02, 0.1], ids=['20ms', '100ms'])
def test_the_power_follows_the_first_order_lag_of_the_command(lag_s):
    params = BatteryRigParams(actuator=BatteryActuatorParams(lag_s=lag_s, rate_limit_w_per_s=1e9))
    got, _ = _run(params, [30000.0] * 50)
    t = np.arange(1, 51) * DT
    delivered = -got[:, VOLT] * got[:, AMP]
    np.testing.assert_allclose(delivered, 30000.0 * (1.0 - np.exp(-t / lag_s)), rtol=1e-9)


def test_the_power_ramps_at_the_rate_limit():
    params = BatteryRigParams(actuator=BatteryActuatorParams(lag_s=0.0, rate_limit_w_per_s=1e5))
    got, _ = _run(params, [25000.0] * 40)
    # 1 kW per 10 ms step, up to the set-point
    expected = np.minimum(1000.0 * np.arange(1, 41), 25000.0)
    np.testing.assert_allclose(-got[:, VOLT] * got[:, AMP], expected, rtol=1e-9)


@pytest.mark.parametrize('factor', [1.0, 1.1], ids=['site_pack', 'ten_percent_more_r'])
def test_the_voltage_drop_is_the_current_times_the_benchs_own_resistance(factor):
    pack = BatteryParams(cell_resistance_ohm=0.01 * factor)
    got, _ = _run(BatteryRigParams(actuator=IDEAL, battery=pack), POWERS)
    k = pack.kernel()
    ocv = np.array([k.n_series * cell_open_circuit_voltage(k, s) for s in got[:, SOC]])
    current = -got[:, AMP]  # + discharging
    np.testing.assert_allclose(ocv - got[:, VOLT], current * pack.pack_resistance_ohm, atol=1e-9)
    assert pack.pack_resistance_ohm == pytest.approx(0.05 * factor, rel=1e-12)


def test_the_soc_is_the_coulomb_count_of_the_current():
    pack = BatteryParams()
    got, final = _run(BatteryRigParams(actuator=IDEAL, battery=pack), [40000.0] * 300)
    charge_as = np.sum(-got[:, AMP] * DT)  # + discharged [A*s]
    capacity_as = pack.pack_capacity_ah(got[:, TEMP] + 273.15) * 3600.0
    predicted = np.sum(-got[:, AMP] * DT / capacity_as)
    assert got[0, SOC] - final[1] == pytest.approx(predicted, rel=1e-12)
    # at 25 C to within the temperature's effect on the capacity: dSOC = Q / C
    assert got[0, SOC] - final[1] == pytest.approx(charge_as / (46.0 * 3600.0), rel=1e-3)


def test_the_pack_keeps_to_its_soc_window_and_current_limits():
    low = BatteryParams(initial_soc=0.05)
    got, _ = _run(BatteryRigParams(actuator=IDEAL, battery=low), [20000.0, -8000.0])
    assert got[0, AMP] == 0.0 and got[1, AMP] > 0.0  # empty: charges only
    got, _ = _run(BatteryRigParams(actuator=IDEAL), [1.0e6])
    assert -got[0, AMP] == pytest.approx(500.0)  # max_discharge_current_a


def test_the_sensor_is_seeded_noisy_and_quantised():
    true = np.array([335.123456, -52.3456, 0.6, 25.0])
    params = BatterySensorParams(
        voltage_noise_v=0.05, current_noise_a=0.2, voltage_quantum_v=0.01, current_quantum_a=0.1
    )
    a = [BatterySensor(params).measure(true) for _ in range(2)]
    assert a[0] == a[1]
    u, i, soc, temp = a[0]
    assert round(u / 0.01) * 0.01 == u and round(i / 0.1) * 0.1 == i
    assert abs(u - true[0]) < 0.5 and abs(i - true[1]) < 2.0 and (soc, temp) == (0.6, 25.0)
    assert BatterySensor(BatterySensorParams()).measure(true) == tuple(true)


def test_a_battery_rig_parameter_out_of_range_names_the_parameter():
    with pytest.raises(ValueError, match='actuator.rate_limit_w_per_s'):
        BatteryRigParams.from_flat({'actuator.rate_limit_w_per_s': 0.0})
    with pytest.raises(ValueError, match='cell_resistance_ohm'):
        BatteryRigParams.from_flat({'battery': {'cell_resistance_ohm': -1.0}})
    with pytest.raises(ValueError, match='chamber.ambient_temperature_k'):
        BatteryRigParams.from_flat({'chamber': {'ambient_temperature_k': 50.0}})
    with pytest.raises(KeyError, match='actuator.rate_limit_nm_per_s'):
        BatteryRigParams.from_flat({'actuator.rate_limit_nm_per_s': 1.0})

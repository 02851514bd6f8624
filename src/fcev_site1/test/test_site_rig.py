# SPDX-License-Identifier: Apache-2.0
"""The site-1 kernel with the fuel cell or the battery pack as a rig: a measurement enters
exactly where the model's output would, and the bus balances with the measured power."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_site1 import site as s1
from fcev_site1.battery import ZERO_CELSIUS_K, battery_core
from fcev_site1.ecu import ecu_core
from fcev_site1.fuel_cell import fuel_cell_core

DT = 0.01


def _inputs(k):
    v = 5.0 + 0.1 * k
    return np.array([v]), np.array([v + 0.1]), np.array([v - 0.2]), np.array([3000.0 + 40 * k])


def test_the_models_own_outputs_as_a_measurement_reproduce_the_fused_step_bit_for_bit():
    params = s1.Site1Params()
    p = params.kernel()
    fused, seam = params.initial_state(1), params.initial_state(1)
    out_f, out_s = np.zeros((1, s1.NO1)), np.zeros((1, s1.NO1))
    for k in range(300):
        v_now, v_next, speed, p_req = _inputs(k)
        _, setpoint = ecu_core(p.ecu, seam[0, s1.S1_FC_SETPOINT], p_req[0], seam[0, s1.S1_SOC], DT)
        h2 = seam[0, s1.S1_H2_CONSUMED]
        u, i, pw, mdot, eff, rc_next, _ = fuel_cell_core(
            p.fuel_cell, seam[0, s1.S1_FC_RC_VOLTAGE], h2, setpoint, DT
        )
        measured = np.array([[u, i, pw, mdot, h2, eff]])
        s1.site1_step(p, fused, v_now, v_next, speed, p_req, DT, out_f)
        s1.site1_rig_step(p, seam, v_now, v_next, speed, p_req, measured, DT, out_s)
        assert np.array_equal(out_f, out_s), k
        seam[0, s1.S1_FC_RC_VOLTAGE] = rc_next  # the rig, not the site, runs the stack
        seam[0, s1.S1_H2_CONSUMED] = fused[0, s1.S1_H2_CONSUMED]
    assert np.array_equal(fused, seam)


@pytest.mark.parametrize('safe', [False, True], ids=['normal', 'safe-state'])
def test_the_battery_serves_what_the_measured_fuel_cell_power_leaves(safe):
    params = s1.Site1Params()
    p = params.kernel()
    state = params.initial_state(1)
    out = np.zeros((1, s1.NO1))
    measured = np.array([[14.2, 350.0, 4970.0, 3.7e-4, 0.02, 0.45]])
    v_now, v_next, speed, p_req = _inputs(10)
    if safe:
        s1.site1_rig_safe_step(p, state, v_now, np.zeros(1), speed, p_req, measured, DT, out)
    else:
        s1.site1_rig_step(p, state, v_now, v_next, speed, p_req, measured, DT, out)
    y = out[0]
    assert y[s1.Y1_FC_POWER] == 4970.0 and y[s1.Y1_FC_CURRENT] == 350.0
    assert y[s1.Y1_BAT_POWER] == pytest.approx(p_req[0] - 4970.0, rel=1e-9)
    assert y[s1.Y1_SOURCE_POWER] == y[s1.Y1_FC_POWER] + y[s1.Y1_BAT_POWER]
    assert state[0, s1.S1_H2_CONSUMED] == 0.02  # the rig's cumulative hydrogen
    expected_setpoint = params.fuel_cell.min_power_w + (0.0 if safe else 10.0)
    assert y[s1.Y1_FC_POWER_SETPOINT] == pytest.approx(expected_setpoint)


def test_the_models_own_battery_as_a_cyclers_measurement_reproduces_the_fused_step():
    params = s1.Site1Params()
    p = params.kernel()
    fused, seam = params.initial_state(1), params.initial_state(1)
    out_f, out_s = np.zeros((1, s1.NO1)), np.zeros((1, s1.NO1))
    fc, command = np.zeros((1, 6)), np.zeros(1)
    for k in range(300):
        v_now, v_next, speed, p_req = _inputs(k)
        soc, temp = fused[0, s1.S1_SOC], fused[0, s1.S1_BAT_TEMPERATURE]
        _, setpoint = ecu_core(p.ecu, fused[0, s1.S1_FC_SETPOINT], p_req[0], soc, DT)
        p_fc = fuel_cell_core(p.fuel_cell, fused[0, s1.S1_FC_RC_VOLTAGE], 0.0, setpoint, DT)[2]
        u, i, _p, _ocv, _s, _t = battery_core(
            p.battery, soc, temp, p_req[0] - p_fc, p.ambient_temperature_k, DT
        )
        # the pack's own outputs in BatteryState's convention: current < 0 discharging, deg C
        measured = np.array([[u, -i, soc, temp - ZERO_CELSIUS_K]])
        s1.site1_step(p, fused, v_now, v_next, speed, p_req, DT, out_f)
        s1.site1_battery_rig_step(
            p, seam, v_now, v_next, speed, p_req, False, fc, measured, command, DT, out_s
        )
        assert command[0] == p_req[0] - p_fc  # what the bus needs from the pack
        t = s1.Y1_BAT_TEMPERATURE
        assert np.array_equal(np.delete(out_f, t, 1), np.delete(out_s, t, 1)), k
        assert out_s[0, t] == pytest.approx(out_f[0, t], rel=1e-15)  # via deg C and back
    drive = [s1.S1_DRIVER_INTEGRAL, s1.S1_FC_SETPOINT, s1.S1_FC_RC_VOLTAGE, s1.S1_H2_CONSUMED]
    assert np.array_equal(fused[:, drive], seam[:, drive])


def test_without_a_battery_measurement_the_soc_is_held_and_the_pack_serves_nothing():
    params = s1.Site1Params()
    p = params.kernel()
    state = params.initial_state(1)
    state[0, s1.S1_SOC] = 0.42  # the last measured SOC
    out, command = np.zeros((1, s1.NO1)), np.zeros(1)
    v, torque, speed, load = np.zeros(1), np.array([50.0]), np.array([3.0]), np.array([4000.0])
    none = np.zeros((1, 4))  # the gate's values before the first measurement or while down
    s1.site1_battery_rig_safe_step(
        p, state, v, torque, speed, load, False, np.zeros((1, 6)), none, command, DT, out
    )
    y = dict(zip(s1.SITE1_OUTPUTS, out[0]))
    assert y['soc'] == 0.42 and state[0, s1.S1_SOC] == 0.42
    assert y['bat_power'] == 0.0 and y['source_power'] == y['fc_power']
    assert command[0] == 4000.0 - y['fc_power']  # the safe state's bus load
    assert y['unserved_power'] == 4000.0 - y['fc_power']

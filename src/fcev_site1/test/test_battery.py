# SPDX-License-Identifier: Apache-2.0
"""Battery: coulomb counting, thermal rise and relaxation, limits, OCV and power solution."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.battery import (
    BAT_OUT_CURRENT,
    BAT_OUT_OCV,
    BAT_OUT_POWER,
    BAT_OUT_SOC,
    BAT_OUT_TEMPERATURE,
    BAT_OUT_VOLTAGE,
    BAT_OUTPUTS,
    BAT_SOC,
    BAT_STATE,
    BAT_TEMPERATURE,
    BatteryParams,
    battery_current_core,
    battery_step,
    capacity_factor,
    cell_open_circuit_voltage,
)

T_AMB = 298.15


def run(params, power_w, dt, n, soc0=0.6, temp0=T_AMB, ambient=T_AMB):
    k = params.kernel()
    state = np.array([[soc0, temp0]])
    out = np.zeros((1, len(BAT_OUTPUTS)))
    rows = np.zeros((n, len(BAT_OUTPUTS)))
    req = np.zeros(1)
    for i in range(n):
        req[0] = power_w[i] if np.ndim(power_w) else power_w
        battery_step(k, state, req, ambient, dt, out)
        rows[i] = out[0]
    return rows, state


@pytest.mark.parametrize(
    ('case', 'power_w', 'ambient'),
    [('rated', 30000.0, T_AMB), ('regen', -12000.0, T_AMB), ('cold', 20000.0, 268.15)],
)
def test_coulomb_counting_with_temperature_capacity(case, power_w, ambient):
    p = BatteryParams()
    k = p.kernel()
    dt, n = 1.0, 600
    rows, state = run(p, power_w, dt, n, temp0=ambient, ambient=ambient)
    i = rows[:, BAT_OUT_CURRENT]
    temps = rows[:, BAT_OUT_TEMPERATURE]
    cap_as = np.array(
        [p.n_parallel * p.cell_capacity_ah * 3600 * capacity_factor(k, T) for T in temps]
    )
    assert_allclose(state[0, BAT_SOC] - 0.6, -np.sum(i * dt / cap_as), rtol=1e-9)
    assert_allclose(rows[:, BAT_OUT_POWER], power_w, rtol=1e-9)
    assert_allclose(rows[:, BAT_OUT_POWER], rows[:, BAT_OUT_VOLTAGE] * i, rtol=1e-12)
    if case == 'cold':
        # 30 K colder: 15 % less capacity
        assert_allclose(capacity_factor(k, 268.15), 0.85)


def test_temperature_rises_and_relaxes_with_lumped_time_constant():
    p = BatteryParams(heat_transfer_coefficient_w_per_m2_k=100.0)  # tau ~ 130 s: short test
    tau = p.thermal_time_constant_s
    m = p.cell_density_kg_per_m3 * np.pi * 0.013**2 * 0.065
    area = 2 * np.pi * 0.013 * 0.065 + 2 * np.pi * 0.013**2
    assert_allclose(
        tau, m * p.cell_specific_heat_j_per_kg_k / (p.heat_transfer_coefficient_w_per_m2_k * area)
    )
    dt = 1.0
    n = int(8 * tau / dt)
    rows, state = run(p, 20000.0, dt, n, soc0=0.95)
    temps = rows[:, BAT_OUT_TEMPERATURE]
    assert np.all(np.diff(temps) > 0.0)
    i_cell = rows[-1, BAT_OUT_CURRENT] / p.n_parallel
    t_ss = T_AMB + i_cell**2 * p.cell_resistance_ohm / (
        p.heat_transfer_coefficient_w_per_m2_k * area
    )
    assert_allclose(state[0, BAT_TEMPERATURE], t_ss, rtol=2e-4)
    # relaxation at zero current from the heated state: fit the time constant
    rows2, _ = run(p, 0.0, dt, n, soc0=0.5, temp0=state[0, BAT_TEMPERATURE])
    dev = rows2[:, BAT_OUT_TEMPERATURE] - T_AMB
    t = np.arange(n) * dt
    slope = np.polyfit(t, np.log(dev), 1)[0]
    assert_allclose(-1.0 / slope, tau, rtol=1e-6)
    assert np.all(rows2[:, BAT_OUT_CURRENT] == 0.0)


@pytest.mark.parametrize(
    ('case', 'power_w', 'limit'), [('rated', 400000.0, 500.0), ('regen', -60000.0, -45.0)]
)
def test_current_limits_hold(case, power_w, limit):
    rows, _ = run(BatteryParams(), power_w, 1.0, 20)
    assert_allclose(rows[:, BAT_OUT_CURRENT], limit)
    assert np.all(np.abs(rows[:, BAT_OUT_POWER]) < abs(power_w))


def test_soc_window_blocks_discharge_and_charge():
    rows, _ = run(BatteryParams(), 10000.0, 1.0, 3, soc0=0.05)
    assert np.all(rows[:, BAT_OUT_CURRENT] == 0.0)
    rows, _ = run(BatteryParams(), -10000.0, 1.0, 3, soc0=0.95)
    assert np.all(rows[:, BAT_OUT_CURRENT] == 0.0)


def test_ocv_curve():
    k = BatteryParams().kernel()
    soc = np.linspace(0.05, 1.0, 96)
    ocv = np.array([cell_open_circuit_voltage(k, s) for s in soc])
    assert np.all(np.diff(ocv) > 0.0)
    assert_allclose(cell_open_circuit_voltage(k, 1.0), 3.366 + 0.26422)
    assert_allclose(cell_open_circuit_voltage(k, 0.5), 3.366 - 0.0076 * 2.3, atol=1e-9)
    rows, _ = run(BatteryParams(), 0.0, 1.0, 1)
    assert_allclose(rows[0, BAT_OUT_OCV], 100 * cell_open_circuit_voltage(k, 0.6))


def test_current_driven_core_voltage_drop():
    p = BatteryParams()
    k = p.kernel()
    u, ocv, soc1, _ = battery_current_core(k, 0.6, T_AMB, 100.0, T_AMB, 1.0)
    assert_allclose(ocv - u, 100.0 * 0.01 * 100 / 20)
    assert_allclose(0.6 - soc1, 100.0 / (20 * 2.3 * 3600))
    assert BAT_STATE == ('soc', 'temperature') and BAT_OUT_SOC == 3

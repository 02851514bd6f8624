# SPDX-License-Identifier: Apache-2.0
"""Fuel cell: Faraday's law, efficiency, RC time constant, power solution, cell count."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.fuel_cell import (
    FARADAY_C_PER_MOL,
    FC_H2_CONSUMED,
    FC_OUT_CURRENT,
    FC_OUT_EFFICIENCY,
    FC_OUT_H2_MASS_FLOW,
    FC_OUT_POWER,
    FC_OUT_VOLTAGE,
    FC_OUTPUTS,
    FC_STATE,
    FuelCellParams,
    fuel_cell_step,
)

CASES = {'idle': 300.0, 'rated': 6000.0, 'peak': 6500.0}


def run(params, power_w, dt, n, rc0=0.0):
    k = params.kernel()
    state = np.zeros((1, len(FC_STATE)))
    state[0, 0] = rc0
    out = np.zeros((1, len(FC_OUTPUTS)))
    cmd = np.zeros(1)
    rows = np.zeros((n, len(FC_OUTPUTS)))
    for i in range(n):
        cmd[0] = power_w[i] if np.ndim(power_w) else power_w
        fuel_cell_step(k, state, cmd, dt, out)
        rows[i] = out[0]
    return rows, state


@pytest.mark.parametrize('case', list(CASES))
def test_faraday_law(case):
    p = FuelCellParams()
    dt, n = 0.01, 2000
    # varying command: the case level with a 20 % sine on top (clipped at peak)
    t = np.arange(n) * dt
    cmd = np.minimum(CASES[case] * (1.0 + 0.2 * np.sin(t)), p.peak_power_w)
    rows, state = run(p, cmd, dt, n)
    charge_c = rows[:, FC_OUT_CURRENT].sum() * dt
    expected = (
        p.n_cells
        * charge_c
        / (2 * FARADAY_C_PER_MOL)
        * p.h2_molar_mass_kg_per_mol
        * (1 + p.purge_fraction)
    )
    assert_allclose(state[0, FC_H2_CONSUMED], expected, rtol=1e-3)
    # without purge the stoichiometric Faraday figure is recovered
    rows0, state0 = run(FuelCellParams(purge_fraction=0.0), cmd, dt, n)
    q0 = rows0[:, FC_OUT_CURRENT].sum() * dt
    assert_allclose(state0[0, FC_H2_CONSUMED], 22 * q0 / (2 * 96485.33212) * 2.01588e-3, rtol=1e-3)


@pytest.mark.parametrize('case', list(CASES))
def test_efficiency_definition_and_power(case):
    p = FuelCellParams()
    rows, _ = run(p, CASES[case], 0.01, 200)
    u, i, mdot = rows[:, FC_OUT_VOLTAGE], rows[:, FC_OUT_CURRENT], rows[:, FC_OUT_H2_MASS_FLOW]
    assert_allclose(
        rows[:, FC_OUT_EFFICIENCY], u * i / (mdot * p.h2_lower_heating_value_j_per_kg), rtol=1e-12
    )
    # the solved current delivers the command exactly
    assert_allclose(rows[:, FC_OUT_POWER], CASES[case], rtol=1e-9)
    assert_allclose(rows[:, FC_OUT_POWER], u * i, rtol=1e-12)
    assert np.all((0.0 < rows[:, FC_OUT_EFFICIENCY]) & (rows[:, FC_OUT_EFFICIENCY] < 0.83))


def test_zero_command_gives_no_current_or_hydrogen():
    rows, state = run(FuelCellParams(), 0.0, 0.01, 10)
    assert np.all(rows[:, FC_OUT_CURRENT] == 0.0) and state[0, FC_H2_CONSUMED] == 0.0
    assert np.all(rows[:, FC_OUT_EFFICIENCY] == 0.0)
    assert_allclose(rows[:, FC_OUT_VOLTAGE], 22 * 1.037)


def test_current_step_first_order_response():
    """Constant current (held by command I*U) -> v_a rises with tau = R_a C."""
    p = FuelCellParams()
    k = p.kernel()
    from fcev_site1.fuel_cell import fuel_cell_core

    dt, n, current = 5e-5, 400, 300.0
    rc, h2 = 0.0, 0.0
    volts = np.zeros(n)
    for j in range(n):
        # power command that gives exactly `current` at the present branch voltage
        u = p.n_cells * (p.open_circuit_voltage_v - rc - p.ohmic_resistance_ohm * current)
        volts[j], i, _, _, _, rc, h2 = fuel_cell_core(k, rc, h2, u * current, dt)
        assert_allclose(i, current, rtol=1e-9)
    t = np.arange(n) * dt
    v_end = p.n_cells * (p.open_circuit_voltage_v - p.total_resistance_ohm * current)
    v_0 = p.n_cells * (p.open_circuit_voltage_v - p.ohmic_resistance_ohm * current)
    assert_allclose(volts[0], v_0)
    # fit tau from log of the normalised deviation
    dev = (volts - v_end) / (v_0 - v_end)
    mask = dev > 1e-3
    slope = np.polyfit(t[mask], np.log(dev[mask]), 1)[0]
    assert_allclose(
        -1.0 / slope, p.activation_resistance_ohm * p.double_layer_capacitance_f, rtol=1e-3
    )
    assert_allclose(-1.0 / slope, 1.8e-3, rtol=1e-3)


def test_cell_count_reaches_peak_power():
    p = FuelCellParams()
    e0, r = p.open_circuit_voltage_v, p.total_resistance_ohm
    p_cell_max = e0**2 / (4 * r)
    assert p.n_cells * p_cell_max >= 6500.0 > (p.n_cells - 1) * p_cell_max
    # at the current limit the steady stack gives exactly the peak power
    i = p.max_current_a
    assert_allclose(p.n_cells * (e0 - r * i) * i, 6500.0, rtol=1e-12)
    # a command beyond the peak is held at the current limit
    rows, _ = run(p, 9000.0, 0.01, 200, rc0=p.activation_resistance_ohm * i)
    assert_allclose(rows[:, FC_OUT_CURRENT], i, rtol=1e-12)
    assert_allclose(rows[-1, FC_OUT_POWER], 6500.0, rtol=1e-6)

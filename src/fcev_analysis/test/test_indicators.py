# SPDX-License-Identifier: Apache-2.0
"""Indicators p, p_n and energy figures, on analytic signals and on the engine's bags."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_analysis.energy import compute_energy
from fcev_analysis.indicators import compute_indicators, l2_norm, normalized_indicator
from fcev_analysis.runs import load_run_specs, load_runs


def test_l2_norm_of_constant_and_sine():
    t = np.linspace(0.0, 10.0, 1001)
    assert_allclose(l2_norm(np.full_like(t, 2.0), t), 2.0 * np.sqrt(10.0))  # 2 * sqrt(s)
    assert_allclose(l2_norm(np.sin(2 * np.pi * t), t), np.sqrt(5.0), rtol=1e-3)  # sqrt(10/2)


def test_pn_exact_zero_and_one():
    t = np.arange(0.0, 100.0, 0.1)
    v_i, v_d = np.sin(t / 7), np.sin((t - 0.4) / 7)
    assert normalized_indicator(v_i.copy(), v_i, v_d, t) == (0.0, 0.0)
    p, p_n = normalized_indicator(v_d.copy(), v_i, v_d, t)
    assert p_n == 1.0
    assert p > 0


def _runs_file(results, tmp_path, same_as):
    """Run description where 'd250_fake' reuses another run's bag."""
    manifest = json.loads((results / 'manifest.json').read_text())
    runs = [r for r in manifest['runs'] if r['id'] in ('d0_none', 'd250_none')]
    for r in runs:
        r['bag'] = str(results / r['bag'])
    runs.append(
        {
            'id': 'd250_fake',
            'delay_s': 0.25,
            'compensator': 'sliding',
            'lambda': 1.0,
            'bag': str(results / 'bags' / same_as),
        }
    )
    path = tmp_path / 'runs.json'
    path.write_text(json.dumps({'runs': runs}))
    return path


@pytest.mark.parametrize(('same_as', 'expected'), [('d0_none', 0.0), ('d250_none', 1.0)])
def test_pn_on_bags_exact(results, tmp_path, same_as, expected):
    runset = load_runs(load_run_specs(tmp_path, _runs_file(results, tmp_path, same_as)))
    rows = [r for r in compute_indicators(runset) if r.run_id == 'd250_fake']
    assert len(rows) == 4
    assert all(r.p_n == expected for r in rows)


def test_pn_independent_of_grid(results):
    runset = load_runs(load_run_specs(results))
    base = {(r.run_id, r.signal): r.p_n for r in compute_indicators(runset)}
    # Refining the grid (0.1 s recording period) keeps the piecewise-linear norm.
    for period in (0.05, 0.025, 0.03):
        for row in compute_indicators(runset, grid_period_s=period):
            ref = base[row.run_id, row.signal]
            assert abs(row.p_n - ref) < 0.01 * ref, (period, row)
    # Coarsening to 0.2 s: the slowly varying vehicle speed still moves by < 1 %.
    for row in compute_indicators(runset, grid_period_s=0.2):
        if row.signal == 'vehicle_speed':
            ref = base[row.run_id, row.signal]
            assert abs(row.p_n - ref) < 0.01 * ref, row
    # The observer helps the vehicle speed at 250 ms.
    assert base['d250_sliding_l1', 'vehicle_speed'] < 1.0


def test_energy_balance(results):
    runset = load_runs(load_run_specs(results))
    rows = {r.run_id: r for r in compute_energy(runset)}
    ref = rows['d0_none']
    run = runset.by_id['d0_none']
    t, v = run.series('/site2/vehicle/state', 'speed')
    # Distance at the last sample equals the integral of the speed sampled every 0.1 s
    # (the engine integrates exactly at 10 ms; the trapezoid at 0.1 s errs by < 0.2 %).
    assert ref.distance_m > 300.0
    assert_allclose(ref.distance_m, np.trapezoid(v, t), rtol=2e-3)
    assert_allclose(ref.source_energy_kj, ref.fuel_cell_energy_kj + ref.battery_energy_kj)
    # Fuel cell energy / hydrogen: stack efficiency times LHV 120 kJ/g is between 40 % and 70 %.
    ratio = ref.fuel_cell_energy_kj / (ref.hydrogen_g * 120.0)
    assert 0.4 < ratio < 0.7
    # The battery starts at SOC 0.6 and supplies what the fuel cell does not: it discharges.
    assert ref.battery_energy_kj > 0.0 and 0.5 < ref.final_soc < 0.6

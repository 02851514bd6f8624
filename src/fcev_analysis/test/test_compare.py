# SPDX-License-Identifier: Apache-2.0
"""Comparison of two results directories (live graph vs offline engine)."""

from __future__ import annotations

import csv
import json
import shutil

import pytest
from numpy.testing import assert_allclose

from fcev_analysis.compare import DIFFERS, IDENTICAL, WITHIN, compare_directories
from fcev_analysis.errors import RunSetError
from fcev_analysis.runs import load_run_specs, load_runs

SPEED_SCALE = 1.001  # d250_sliding_l1: vehicle speed +0.1 % -> about 0.015 m/s -> differs
FC_POWER_SCALE = 1.00001  # d400_sliding_l0.5: fuel cell power +0.001 % -> within


def _as_graph(directory, drop=(), extra=None):
    """Mark every entry of a copied directory as recorded by the graph in lockstep."""
    path = directory / 'manifest.json'
    manifest = json.loads(path.read_text())
    runs = [
        dict(r, engine='graph', mode='lockstep') for r in manifest['runs'] if r['id'] not in drop
    ]
    if extra:
        runs.append(dict(runs[0], id=extra, bag=f'bags/{runs[0]["id"]}'))
    path.write_text(json.dumps({'runs': runs}))
    return directory


def _scaled_bag(bag_tools, results, directory, run_id, topic, field, scale):
    """Rewrite one run's bag with one field of one topic scaled (the rest copied raw)."""
    shutil.rmtree(directory / 'bags' / run_id)
    bag_tools.copy_bag(
        results / 'bags' / run_id,
        directory / 'bags' / run_id,
        edit={topic: bag_tools.scaled(field, scale)},
    )


@pytest.fixture(scope='module')
def runset(results):
    return load_runs(load_run_specs(results))


@pytest.fixture(scope='module')
def graph_copy(results, bag_tools, tmp_path_factory):
    """Byte copy of the offline results, labelled graph.

    d400_none is missing and there is an extra run d0_extra.
    """
    return _as_graph(
        bag_tools.copy_results(results, tmp_path_factory.mktemp('graph') / 'results'),
        drop=('d400_none',),
        extra='d0_extra',
    )


@pytest.fixture(scope='module')
def perturbed(results, bag_tools, tmp_path_factory):
    """Copy with two signals scaled.

    The speed of d250_sliding_l1 and the fuel cell power of d400_sliding_l0.5.
    """
    out = bag_tools.copy_results(results, tmp_path_factory.mktemp('perturbed') / 'results')
    _scaled_bag(
        bag_tools, results, out, 'd250_sliding_l1', '/site2/vehicle/state', 'speed', SPEED_SCALE
    )
    _scaled_bag(
        bag_tools,
        results,
        out,
        'd400_sliding_l0.5',
        '/site1/fuel_cell/state',
        'power',
        FC_POWER_SCALE,
    )
    return _as_graph(out)


def test_identical_copy(results, runset, graph_copy):
    cmp = compare_directories(runset, results, graph_copy)
    assert (cmp.label_a, cmp.label_b, cmp.mode_a, cmp.mode_b) == (
        'offline',
        'graph',
        None,
        'lockstep',
    )
    verdicts = {r.run_id: r.verdict for r in cmp.rows}
    assert verdicts == {
        'd0_none': IDENTICAL,
        'd250_none': IDENTICAL,
        'd250_sliding_l1': IDENTICAL,
        'd400_none': 'only in offline',
        'd400_sliding_l0.5': IDENTICAL,
        'd0_extra': 'only in graph',
    }
    for row in cmp.rows:
        if row.verdict == IDENTICAL:
            assert set(row.rel_diff.values()) == {0.0}
            assert set(row.max_abs_diff.values()) == {0.0}
            assert row.energy_a == row.energy_b
    # Common grid: 0-39.9 s every 0.1 s.
    assert_allclose([cmp.grid_s[0], cmp.grid_s[-1], len(cmp.grid_s)], [0.0, 39.9, 400])


def test_lockstep_graph_bags_are_identical_to_the_engine_bags(graph_pair):
    """A real graph run (relay, observer, recorder over DDS) compares identical, field by field."""
    offline, live = graph_pair
    runset = load_runs(load_run_specs(offline))
    cmp = compare_directories(runset, offline, live)
    assert (cmp.label_a, cmp.label_b, cmp.mode_b) == ('offline', 'graph', 'lockstep')
    verdicts = {r.run_id: r.verdict for r in cmp.rows}
    assert verdicts == {
        'd0_none': 'only in offline',
        'd250_none': 'only in offline',
        'd250_sliding_l1': IDENTICAL,
    }
    row = next(r for r in cmp.rows if r.run_id == 'd250_sliding_l1')
    assert set(row.max_abs_diff.values()) == {0.0} and row.energy_a == row.energy_b
    assert row.energy_a.distance_m > 10.0 and row.energy_a.hydrogen_g > 0.0  # the car drove (17 m)
    assert_allclose([cmp.grid_s[0], cmp.grid_s[-1], len(cmp.grid_s)], [0.0, 9.9, 100])


def test_same_engine_labels(results, runset, bag_tools, tmp_path):
    cmp = compare_directories(runset, results, bag_tools.copy_results(results, tmp_path / 'copy'))
    assert (cmp.label_a, cmp.label_b) == ('offline1', 'offline2')
    assert {r.verdict for r in cmp.rows} == {IDENTICAL}


def test_perturbed_runs(results, runset, perturbed):
    cmp = compare_directories(runset, results, perturbed)
    rows = {r.run_id: r for r in cmp.rows}
    for rid in ('d0_none', 'd250_none', 'd400_none'):
        assert rows[rid].verdict == IDENTICAL
        assert set(rows[rid].max_abs_diff.values()) == {0.0}

    # Speed scaled by 1.001: max |v_b - v_a| = 0.001 * max v_a on the grid.
    speed = rows['d250_sliding_l1']
    grid = cmp.grid_s
    v_a = runset.resampled(runset.by_id['d250_sliding_l1'], 'vehicle_speed', grid)
    assert_allclose(speed.max_abs_diff['vehicle_speed'], (SPEED_SCALE - 1) * v_a.max(), rtol=1e-9)
    assert speed.max_abs_diff['vehicle_speed'] > 0.01
    assert speed.verdict == DIFFERS
    # Only the speed field was scaled: powers, torque, hydrogen, energies and distance are
    # unchanged.
    assert speed.max_abs_diff['fuel_cell_power'] == speed.max_abs_diff['motor_torque'] == 0.0
    assert set(speed.rel_diff.values()) == {0.0}

    # Fuel cell power scaled by s = 1 + 1e-5: the trapezoidal energy scales alike, rel diff = s - 1.
    fc = rows['d400_sliding_l0.5']
    assert_allclose(fc.rel_diff['fuel_cell_energy_kj'], FC_POWER_SCALE - 1, rtol=1e-6)
    p_a = runset.resampled(runset.by_id['d400_sliding_l0.5'], 'fuel_cell_power', grid)
    assert_allclose(fc.max_abs_diff['fuel_cell_power'], (FC_POWER_SCALE - 1) * p_a.max(), rtol=1e-6)
    assert fc.max_abs_diff['vehicle_speed'] == 0.0
    assert fc.rel_diff['hydrogen_g'] == fc.rel_diff['distance_m'] == 0.0
    assert fc.verdict == WITHIN


def test_cli_report(results, graph_copy, tmp_path, analyze_cli):
    assert analyze_cli('--compare', str(graph_copy)) == 0
    report = tmp_path / 'report'
    with (report / 'comparison.csv').open() as fobj:
        rows = {r['run_id']: r for r in csv.DictReader(fobj)}
    assert rows['d250_sliding_l1']['verdict'] == IDENTICAL
    row = rows['d250_sliding_l1']
    assert float(row['hydrogen_g_graph']) == float(row['hydrogen_g_offline']) > 0
    assert float(rows['d250_sliding_l1']['max_abs_diff_motor_torque_n_m']) == 0.0
    assert rows['d0_extra']['verdict'] == 'only in graph'
    assert rows['d400_none']['verdict'] == 'only in offline'
    data = json.loads((report / 'comparison.json').read_text())
    assert {r['run_id'] for r in data} == set(rows)
    md = (report / 'report.md').read_text()
    assert '## Live graph vs offline engine' in md
    assert f'graph: {graph_copy} (engine graph, mode lockstep)' in md
    assert f'offline: {results} (engine offline)' in md
    assert 'Only in graph: d0_extra.' in md
    assert 'Live graph vs offline engine' in (report / 'report.html').read_text()
    assert (report / 'comparison_speed.png').stat().st_size > 1000
    assert (report / 'comparison_speed.svg').is_file()


@pytest.fixture(scope='module')
def coarse(bag_tools, tmp_path_factory):
    """The reference run recorded every 0.2 s instead of 0.1 s."""
    exp = bag_tools.experiment(recording_period_s=0.2, run_ids=['d0_none'])
    return bag_tools.engine_results(tmp_path_factory.mktemp('coarse') / 'results', exp)


@pytest.mark.parametrize(
    ('other', 'expect'),
    [('shorter', 'run d0_none lasts 39.9 s in'), ('coarse', 'recording period 0.1 s in')],
)
def test_incompatible(results, runset, request, capsys, tmp_path, analyze_cli, other, expect):
    other_dir = request.getfixturevalue(other)
    with pytest.raises(RunSetError) as info:
        compare_directories(runset, results, other_dir)
    msg = str(info.value)
    assert expect in msg
    assert str(results) in msg
    assert str(other_dir) in msg
    rc = analyze_cli('--compare', str(other_dir))
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count('\n') == 1
    assert str(other_dir) in err
    assert not (tmp_path / 'report').exists()


def test_config_mismatch(results, runset, bag_tools, tmp_path):
    other = bag_tools.copy_results(results, tmp_path / 'copy')
    manifest = json.loads((other / 'manifest.json').read_text())
    manifest['runs'][2]['lambda'] = 2.0
    (other / 'manifest.json').write_text(json.dumps(manifest))
    with pytest.raises(
        RunSetError, match=r'run d250_sliding_l1 is 250 ms sliding λ=1 in .* sliding λ=2 in'
    ):
        compare_directories(runset, results, other)

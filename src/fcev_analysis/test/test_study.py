# SPDX-License-Identifier: Apache-2.0
"""The study side by side: its file, the statistics of its Tables 9-12, and the report section.

The study's file is read from ``../shared/reference/study_published.yaml`` beside the
repository (present on every developer machine and in CI); the tests that need it skip
with that reason when it is not there. Shape errors are checked on small files written
here. The report test analyses the engine's 40 s results (``conftest.py``): every cell of
the study's tables appears, with our value where the directory has the run.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats

from fcev_analysis import report as report_module
from fcev_analysis.cli import build_parser, main
from fcev_analysis.defaults import STUDY_LAMBDA_PER_S, STUDY_RELATIVE_PATH, default_study_path
from fcev_analysis.errors import StudyFileError
from fcev_analysis.report import analyze, study_groups
from fcev_analysis.runs import SIGNALS, Run, RunSet, RunSpec, load_run_specs, load_runs
from fcev_analysis.study import (
    AGREES,
    DIFFERS,
    NO_RUN,
    OTHER_SPAN,
    group_statistics,
    load_study,
    tukey_p,
)

ROOT = Path(__file__).resolve().parents[3]
STUDY = ROOT / STUDY_RELATIVE_PATH

needs_study = pytest.mark.skipif(not STUDY.is_file(), reason=f'{STUDY} is not there')


def _valid() -> dict:
    """The smallest well-formed study file: one delay, one gain."""
    one = [[1.0], [1.0]]
    return {
        'delays_ms': [250],
        'lambdas_per_s': [0.5],
        'p_n': {s: [[0.9]] for s in SIGNALS},
        'transparency_lambda_per_s': 0.5,
        'transparency': {s: {'0ms-250ms': [0.1, 0.2, 0.5]} for s in SIGNALS},
        'hydrogen_published_unit': 'g',
        'hydrogen': one,
        'fuel_cell_energy_kj': copy.deepcopy(one),
        'battery_energy_kj': copy.deepcopy(one),
    }


def test_the_default_study_file_is_beside_the_repository():
    assert default_study_path() == STUDY.resolve()


def test_a_well_formed_file_reads_with_its_cells(tmp_path):
    tables = load_study(_write(tmp_path, _valid()))
    assert tables.delays_ms == (250.0,)
    assert tables.groups == ('0ms', '250ms')
    assert tables.n_cells == 4 + 4 * 3 + 3 * 2


@needs_study
def test_the_study_file_holds_tables_5_to_15():
    tables = load_study(STUDY)
    assert tables.groups == ('0ms', '250ms', '250ms_obs', '400ms_obs', '500ms_obs')
    assert tables.n_cells == 4 * 9 + 4 * 7 * 3 + 3 * 12
    assert tables.transparency_lambda == 0.5


def _write(directory: Path, data: object) -> Path:
    path = directory / 'study.yaml'
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def _set(key: str, value: object):
    def edit(d: dict) -> dict:
        node = d
        parts = key.split('.')
        for part in parts[:-1]:
            node = node[part]
        node[parts[-1]] = value
        return d

    return edit


def _drop(key: str):
    def edit(d: dict) -> dict:
        del d[key]
        return d

    return edit


@pytest.mark.parametrize(
    ('edit', 'message'),
    [
        (_drop('p_n'), 'p_n: missing'),
        (_set('table_16', [1]), 'table_16: unknown key'),
        (_set('delays_ms', [400, 250]), 'delays_ms = [400, 250]: must be increasing numbers > 0'),
        (_set('p_n.vehicle_speed', [[0.9], [0.8]]), 'p_n.vehicle_speed: must be a list of 1 rows'),
        (_set('hydrogen', [[1.0, 2.0], [1.0]]), 'hydrogen[0]: must be a list of 1 numbers'),
        (
            _set('battery_energy_kj', [[1.0], ['x']]),
            "battery_energy_kj[1][0] = 'x': must be a finite",
        ),
        (
            _set('transparency.motor_torque', {'0ms-300ms': [0.1, 0.2, 0.5]}),
            'transparency.motor_torque.0ms-300ms: must name two different groups',
        ),
        (
            _set('transparency.vehicle_speed.0ms-250ms', [0.1, 0.2, 1.5]),
            'transparency.vehicle_speed.0ms-250ms[2] = 1.5: must be a p value in [0, 1]',
        ),
        (
            _set('transparency.vehicle_speed.0ms-250ms', [0.1, 0.2]),
            'transparency.vehicle_speed.0ms-250ms: must be [mean difference, standard error, p]',
        ),
        (
            _set('hydrogen_published_unit', 'litre'),
            "hydrogen_published_unit = 'litre': must be one of",
        ),
        (
            lambda d: {**d, 'p_n': {k: v for k, v in d['p_n'].items() if k != 'motor_torque'}},
            'p_n: must map each of vehicle_speed, fuel_cell_power, battery_power, motor_torque',
        ),
        (lambda d: 'delays_ms: [250\n', 'cannot be parsed'),
        (lambda d: [1, 2], 'must be a mapping with the keys'),
    ],
    ids=[
        'missing-key',
        'unknown-key',
        'delays-not-increasing',
        'rows-per-lambda',
        'values-per-delay',
        'not-a-number',
        'group-not-in-delays',
        'p-above-1',
        'pair-cells',
        'hydrogen-unit',
        'signal-missing',
        'not-yaml',
        'not-a-mapping',
    ],
)
def test_a_malformed_study_file_names_the_file_and_the_key(tmp_path, edit, message):
    path = _write(tmp_path, edit(_valid()))
    with pytest.raises(StudyFileError) as err:
        load_study(path)
    assert str(err.value).startswith(f'study file {path}: ')
    assert message in str(err.value)


def test_a_missing_study_file_is_an_error_naming_it(tmp_path):
    with pytest.raises(StudyFileError, match=f'study file {tmp_path / "none.yaml"}: does not'):
        load_study(tmp_path / 'none.yaml')


def test_tukey_p_is_that_of_scipys_tukey_hsd_for_unequal_groups():
    rng = np.random.default_rng(3)
    samples = [rng.normal(mu, 1.0, n) for mu, n in ((0.0, 30), (0.4, 25), (1.0, 40), (0.1, 35))]
    means, mse, sizes = group_statistics(samples)
    ref = stats.tukey_hsd(*samples)
    df = sizes.sum() - len(samples)
    for i in range(4):
        for j in range(i + 1, 4):
            se = math.sqrt(mse * (1 / sizes[i] + 1 / sizes[j]))
            assert tukey_p(means[i] - means[j], se, 4, df) == pytest.approx(
                ref.pvalue[i, j], rel=1e-6
            )
    assert tukey_p(0.0, 1.0, 4, df) == 1.0
    assert tukey_p(1.0, 0.0, 4, df) == 0.0


@needs_study
def test_the_studys_p_values_are_tukeys_hsd_on_its_own_means_and_standard_errors():
    """Every published p of Tables 9-12, to its three printed decimals (k = 5 groups)."""
    tables = load_study(STUDY)
    k = len(tables.groups)
    for pairs in tables.transparency.values():
        for diff, se, p in pairs.values():
            assert round(tukey_p(diff, se, k, math.inf), 3) == p


def _runs(*configs: tuple[float, str, float | None]) -> RunSet:
    runs = [
        Run(RunSpec(f'r{i}', Path('.'), (d, d), comp, lam), {}, 0)
        for i, (d, comp, lam) in enumerate(configs)
    ]
    return RunSet(tuple(runs), 0.1, (0.0, 1.0))


def test_the_study_group_set_takes_the_observer_at_the_studys_gain_by_default():
    runset = _runs(
        (0.0, 'none', None),
        (0.25, 'none', None),
        (0.25, 'sliding', 1.0),
        (0.25, 'sliding', 0.5),
        (0.4, 'sliding', 1.5),
        (0.4, 'sliding', 0.5),
    )
    assert STUDY_LAMBDA_PER_S == 0.5
    assert [r.spec.run_id for r in study_groups(runset)] == ['r0', 'r1', 'r3', 'r5']
    assert [r.spec.run_id for r in study_groups(runset, 1.0)] == ['r0', 'r1', 'r2', 'r4']
    assert build_parser().parse_args(['d']).study_lambda == STUDY_LAMBDA_PER_S


@pytest.fixture(scope='module')
def analysed(results, tmp_path_factory):
    if not STUDY.is_file():
        pytest.skip(f'{STUDY} is not there')
    out = tmp_path_factory.mktemp('study')
    return analyze(results, out=out, study=STUDY), out / 'report'


def _json(report: Path, stem: str) -> list[dict]:
    return json.loads((report / f'{stem}.json').read_text())


def test_every_cell_of_the_studys_tables_is_in_the_report(analysed):
    result, report = analysed
    tables = load_study(STUDY)
    cells = _json(report, 'study_comparison')
    assert len(cells) == tables.n_cells == len(result.study.cells)
    assert len({(c['table'], c['row'], c['column']) for c in cells}) == len(cells)
    by = {(c['table'], c['row'], c['column']): c for c in cells}
    for t, signal in enumerate(SIGNALS):
        for i, lam in enumerate(tables.lambdas):
            for j, delay in enumerate(tables.delays_ms):
                cell = by[(f'Table {5 + t}', f'sliding λ={lam:g}', f'{delay:g} ms')]
                assert cell['study'] == tables.p_n[signal][i, j]
        for pair, published in tables.transparency[signal].items():
            for col, value in zip(
                ('mean difference', 'standard error', 'p'), published, strict=True
            ):
                assert by[(f'Table {9 + t}', pair, col)]['study'] == value
    assert {c['verdict'] for c in cells} <= {AGREES, DIFFERS, NO_RUN, OTHER_SPAN}


def test_cells_with_a_run_carry_our_value_and_the_others_say_there_is_none(analysed):
    """The 40 s directory: p_n at 400 ms with 0.5 1/s is ours; no run has 1.5 1/s."""
    _, report = analysed
    by = {(c['table'], c['row'], c['column']): c for c in _json(report, 'study_comparison')}
    p_n = {(r['run_id'], r['signal']): r['p_n'] for r in _json(report, 'indicators')}
    cell = by[('Table 6', 'sliding λ=0.5', '400 ms')]
    assert cell['ours'] == p_n[('d400_sliding_l0.5', 'fuel_cell_power')]
    assert cell['runs'] == 'd400_sliding_l0.5'
    assert cell['verdict'] == OTHER_SPAN  # 40 s against the study's whole cycle
    none = by[('Table 6', 'sliding λ=1.5', '400 ms')]
    assert none['verdict'] == NO_RUN and math.isnan(none['ours'])
    energy = {r['run_id']: r for r in _json(report, 'energy')}
    fc = by[('Table 14', 'no observer', '250 ms')]
    assert fc['ours'] == energy['d250_none']['fuel_cell_energy_kj']
    assert fc['difference'] == pytest.approx(fc['ours'] - fc['study'])
    # Tables 9-12: 0ms-250ms is ours; 250ms_obs (0.5 1/s at 250 ms) is not in the directory.
    assert by[('Table 10', '0ms-250ms', 'mean difference')]['runs'] == 'd0_none vs d250_none'
    assert by[('Table 10', '250ms-250ms_obs', 'p')]['verdict'] == NO_RUN


def test_the_mean_difference_of_a_pair_is_that_of_our_two_runs_on_the_grid(results, analysed):
    _, report = analysed
    runset = load_runs(load_run_specs(results))
    grid = runset.grid()
    a, b = (
        runset.resampled(runset.by_id[r], 'fuel_cell_power', grid)
        for r in ('d0_none', 'd400_sliding_l0.5')
    )
    by = {(c['table'], c['row'], c['column']): c for c in _json(report, 'study_comparison')}
    cell = by[('Table 10', '0ms-400ms_obs', 'mean difference')]
    assert cell['ours'] == pytest.approx(a.mean() - b.mean(), rel=1e-9)


def test_the_report_has_the_study_section_and_the_reference_free_figures(analysed):
    result, report = analysed
    page = result.html.read_text()
    marks = [page.index(m) for m in ('id="summary"', 'id="tables"', 'id="study"', 'id="method"')]
    assert marks == sorted(marks)
    summary = page[marks[0] : page.index('id="figures"')]
    assert 'The study side by side (Tables 5-15)' in summary
    assert 'Fidelity without a reference' in summary
    assert 'at λ = 0.5 1/s' in summary
    assert 'not comparable' in page[marks[2] : marks[3]]
    assert '## The study side by side' in (report / 'report.md').read_text()
    fidelity = _json(report, 'coupling_fidelity')
    assert [r['run_id'] for r in fidelity] == [r.run_id for r in result.energy]
    assert all(math.isfinite(r[k]) for r in fidelity for k in r if k.startswith('nrms_'))
    assert len(_json(report, 'fidelity_correlation')) == 5 * 2
    assert (report / 'fidelity_correlation.png').stat().st_size > 1000


@pytest.fixture(scope='module')
def degraded(shorter, bag_tools, tmp_path_factory):
    """``shorter`` analysed with the study file absent, d250_none's bag without its site 2
    coupling samples."""
    root = tmp_path_factory.mktemp('degraded')
    copy = bag_tools.copy_results(shorter, root / 'results')
    bag = copy / 'bags' / 'd250_none'
    bag_tools.copy_bag(shorter / 'bags' / 'd250_none', root / 'bag', drop=['/site2/coupling/out'])
    shutil.rmtree(bag)
    shutil.move(root / 'bag', bag)
    missing = root / 'elsewhere' / 'study_published.yaml'
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(report_module, 'default_study_path', lambda: missing)
        return analyze(copy), missing


def test_without_the_study_file_the_report_builds_and_says_where_it_looked(degraded):
    result, missing = degraded
    assert result.study is None
    assert f'were not found at {missing}' in result.html.read_text()


def test_a_bag_without_coupling_samples_gets_no_figures_and_says_why(degraded):
    result, _ = degraded
    rows = {r['run_id']: r for r in _json(result.report_dir, 'coupling_fidelity')}
    assert all(math.isnan(v) for k, v in rows['d250_none'].items() if k.startswith('nrms_'))
    assert 'topic /site2/coupling/out: is missing' in rows['d250_none']['receiver_values']
    assert math.isfinite(rows['d0_none']['nrms_source_power'])


@pytest.mark.parametrize(
    ('argv', 'study'),
    [
        ([], None),
        (['--study', 'tables.yaml'], 'tables.yaml'),
        (['--no-study'], False),
    ],
    ids=['default-location', 'given-file', 'none'],
)
def test_the_command_line_hands_the_study_choice_to_analyze(monkeypatch, argv, study):
    seen = {}

    def fake(*args):
        seen['study'] = args[-1]
        raise StudyFileError('x', 'stop here')

    monkeypatch.setattr(report_module, 'analyze', fake)
    assert main(['analyze', 'DIR', *argv]) == 2
    assert seen['study'] == study


def test_a_bad_study_file_on_the_command_line_is_exit_2_naming_the_file(results, tmp_path, capsys):
    bad = _write(tmp_path, _set('p_n.battery_power', [[1.0]] * 3)(_valid()))
    assert main(['analyze', str(results), '--out', str(tmp_path), '--study', str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert f'study file {bad}: p_n.battery_power' in err
    assert not (tmp_path / 'report').exists()

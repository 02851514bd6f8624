# SPDX-License-Identifier: Apache-2.0
"""The p_n distribution of a seeded sweep, and the report of a sweep recorded without bags.

One small Monte-Carlo sweep (40 s of WLTC class 3b, 250 ms on a jittery, lossy link, four
seeds; no compensation, the sliding observer, and model copies with two draws of +-10 %
vehicle mass) runs twice through the offline engine:
with bags in one process, and with ``bags: false`` (metrics only) in two batches. The
report gives, per compensator, delay and signal, the median and the 5-95 % band of the
runs' p_n; both must be numpy's percentiles of the per-run values. Without bags the
report is built from the manifest alone: its p_n are the manifest's distances from the
reference over that of the uncompensated run on the same link, and they agree with those
computed from the bags.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from fcev_analysis.cli import main
from fcev_analysis.report import NO_TRACES
from fcev_bringup.engine import run_experiment
from fcev_bringup.experiment import REFERENCE_ID, parse_experiment

pytestmark = pytest.mark.realtime(10)

SEEDS = 4
DRAWS = 2
#: Runs per configuration label: one per seed, the mismatch draws of the model copy too.
RUNS = {'none': SEEDS, 'sliding λ=0.5': SEEDS, 'model_based λ=0 (own copy)': DRAWS * SEEDS}


def _sweep(bags: bool):
    return parse_experiment(
        {
            'name': 'mc',
            'cycle': {'name': 'wltc_class3b', 'start_s': 597.0, 'end_s': 637.0},
            'step_s': 0.01,
            'recording_period_s': 0.1,
            'bags': bags,
            'link': {
                'model': 'jitter',
                'delay_s': 0.25,
                'jitter': {'distribution': 'normal', 'std_s': 0.02},
                'loss': {'model': 'bernoulli', 'rate': 0.02},
            },
            'compensation': [
                {'compensator': 'none'},
                {'compensator': 'sliding', 'lambda': 0.5},
                {
                    'compensator': 'model_based',
                    'mismatch': {
                        'draws': DRAWS,
                        'spread': 0.1,
                        'seed': 5,
                        'site2': ['vehicle.mass_kg'],
                    },
                },
            ],
            'seeds': {'first': 1, 'count': SEEDS},
        }
    )


@pytest.fixture(scope='module')
def sweeps(tmp_path_factory):
    """``{bags: results directory}`` of the sweep with and without bags, each analysed."""
    out = {}
    for bags in (True, False):
        root = tmp_path_factory.mktemp(f'mc_bags_{bags}') / 'results'
        # without bags on two batches: the one without the reference run simulates it too
        run_experiment(_sweep(bags), root, jobs=1 if bags else 2, cluster=False)
        assert main(['analyze', str(root), '--no-study', '--window', '5', '35']) == 0
        out[bags] = root
    return out


def _json(root: Path, stem: str) -> list[dict]:
    return json.loads((root / 'report' / f'{stem}.json').read_text())


def _manifest(root: Path) -> dict[str, dict]:
    return {e['id']: e for e in json.loads((root / 'manifest.json').read_text())['runs']}


@pytest.mark.parametrize('bags', [True, False], ids=['with-bags', 'metrics-only'])
def test_the_reported_median_and_band_are_numpys_percentiles_of_the_runs_p_n(sweeps, bags):
    root = sweeps[bags]
    per_run: dict[tuple[str, str, str], list[float]] = {}
    for row in _json(root, 'indicators'):
        per_run.setdefault((row['delay'], row['config'], row['signal']), []).append(row['p_n'])
    spreads = _json(root, 'pn_distribution')
    assert {(s['delay'], s['config'], s['signal']) for s in spreads} == set(per_run)
    assert {s['config'] for s in spreads} == set(RUNS)
    for s in spreads:
        values = per_run[(s['delay'], s['config'], s['signal'])]
        assert s['runs'] == len(values) == RUNS[s['config']], s
        lo, mid, hi = np.percentile(values, [5, 50, 95])
        assert (s['p5'], s['median'], s['p95']) == pytest.approx((lo, mid, hi), rel=1e-12), s
        assert s['p5'] <= s['median'] <= s['p95']
    # the seeds (and draws) differ: the bands of the compensators have a width
    compensated = [s for s in spreads if s['config'] != 'none']
    assert all(s['p95'] - s['p5'] > 1e-4 for s in compensated)
    assert (root / 'report' / 'pn_distribution.png').stat().st_size > 1000


def test_each_seed_is_normalised_by_the_uncompensated_run_on_its_own_link(sweeps):
    rows = _json(sweeps[True], 'indicators')
    plain = [r for r in rows if r['config'] == 'none']
    assert len(plain) == SEEDS * 4
    assert all(r['p_n'] == 1.0 for r in plain)


def test_without_bags_every_summary_holds_the_distance_from_the_reference(sweeps):
    manifest = _manifest(sweeps[False])
    assert all(e['bag'] is None for e in manifest.values())
    assert not any((sweeps[False] / 'bags').iterdir())
    assert set(manifest[REFERENCE_ID]['summary']['p'].values()) == {0.0}
    for entry in manifest.values():
        assert set(entry['summary']['p']) == {
            'vehicle_speed',
            'fuel_cell_power',
            'battery_power',
            'motor_torque',
        }
        if entry['id'] != REFERENCE_ID:
            assert all(p > 0 for p in entry['summary']['p'].values()), entry['id']


def test_the_report_without_bags_has_the_p_n_of_the_manifest(sweeps):
    root = sweeps[False]
    report = root / 'report'
    for name in ('report.html', 'report.md', 'indicators.csv', 'p_n_fuel_cell_power.json'):
        assert (report / name).is_file(), name
    manifest = _manifest(root)
    rows = _json(root, 'indicators')
    assert len(rows) == sum(RUNS.values()) * 4
    for row in rows:
        seed = manifest[row['run_id']]['seed']
        plain = manifest[f'd250_none_s{seed}']['summary']['p'][row['signal']]
        p = manifest[row['run_id']]['summary']['p'][row['signal']]
        assert row['p'] == p
        assert row['p_n'] == p / plain, row
    # the page shows the medians of the distribution table
    page = (report / 'report.html').read_text()
    for s in _json(root, 'pn_distribution'):
        assert f'<td>{s["median"]:.4g}</td>' in page, s


def test_the_p_n_from_the_manifest_agree_with_those_from_the_bags(sweeps):
    with_bags = {(r['run_id'], r['signal']): r for r in _json(sweeps[True], 'indicators')}
    metrics = {(r['run_id'], r['signal']): r for r in _json(sweeps[False], 'indicators')}
    assert with_bags.keys() == metrics.keys()
    for key, row in metrics.items():
        assert row['p'] == pytest.approx(with_bags[key]['p'], rel=1e-9), key
        assert row['p_n'] == pytest.approx(with_bags[key]['p_n'], rel=1e-9), key


def test_the_sections_that_need_the_traces_say_so_without_bags(sweeps):
    report = sweeps[False] / 'report'
    page = (report / 'report.html').read_text()
    assert page.count(NO_TRACES) >= 3  # transparency, coupling fidelity, study side by side
    assert not list(report.glob('timeseries_*.png'))
    assert not (report / 'coupling_fidelity.json').exists()
    assert not (report / 'kruskal_wallis.json').exists()
    for stem in ('pn_heatmap', 'pn_distribution', 'energy', 'stability'):
        assert (report / f'{stem}.png').stat().st_size > 1000, stem


def _tree_bytes(path: Path) -> int:
    return sum((Path(r) / n).stat().st_size for r, _, names in os.walk(path) for n in names)


@pytest.mark.parametrize('bags', [True, False], ids=['with-bags', 'metrics-only'])
def test_the_report_states_the_disk_used_per_run(sweeps, bags):
    root = sweeps[bags]
    with (root / 'report' / 'runs.csv').open() as fobj:
        rows = list(csv.DictReader(fobj))
    share = (root / 'manifest.json').stat().st_size / len(rows)
    for row in rows:
        bag = root / 'bags' / row['run_id']
        expected = _tree_bytes(bag) / 1e6 if bags else 0.0
        assert float(row['bag_mb']) == pytest.approx(expected, rel=1e-12), row
        assert float(row['manifest_kb']) == pytest.approx(share / 1e3, abs=1e-3), row
        assert (float(row['bag_mb']) > 0.1) == bags
    page = (root / 'report' / 'report.md').read_text()
    line = next(x for x in page.splitlines() if x.startswith('- Disk used per run'))
    assert ('bag median' in line) == bags
    assert math.isfinite(share)


def test_compare_needs_bags(sweeps, capsys):
    root = sweeps[False]
    assert main(['analyze', str(root), '--compare', str(sweeps[True])]) == 2
    err = capsys.readouterr().err
    assert 'bags: false' in err
    assert '--compare' in err

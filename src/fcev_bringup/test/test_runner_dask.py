# SPDX-License-Identifier: Apache-2.0
"""Experiments through Dask: the same runs on every scheduler, progress, resume, no bags.

One small experiment (60 s, 0 and 400 ms, hold, sliding observer, exact and mismatched
model copies) runs in this process, on Dask's local process scheduler and on a
``distributed.LocalCluster``; the manifests' summaries and the bags are the same bytes,
every run reports its progress, ``--resume`` runs only what is missing, and an
experiment without bags keeps the same metrics.
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict

import pytest

from fcev_bringup.engine import run_experiment
from fcev_bringup.experiment import parse_experiment

DOC = {
    'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 649.0},
    'step_s': 0.01,
    'recording_period_s': 0.1,
    'link': {'delay_s': [0.0, 0.4]},
    'compensation': [
        {'compensator': 'none'},
        {'compensator': 'sliding', 'lambda': 0.5},
        {
            'compensator': 'model_based',
            'mismatch': {'draws': 2, 'spread': 0.1, 'seed': 3, 'site2': ['vehicle.mass_kg']},
        },
    ],
}
SCHEDULERS = {
    'in-process': {'jobs': 1},
    'local-processes': {'jobs': 2, 'cluster': False},
    'local-cluster': {'jobs': 2, 'cluster': True},
}


def _summaries(out):
    runs = json.loads((out / 'manifest.json').read_text())['runs']
    return {r['id']: r['summary'] for r in runs}


def _bag_bytes(out, run_id):
    return {p.name: p.read_bytes() for p in sorted((out / 'bags' / run_id).iterdir())}


@pytest.fixture(scope='module')
def experiment():
    return parse_experiment(DOC)


@pytest.fixture(scope='module')
def results(experiment, tmp_path_factory):
    """Output directory and progress events of each scheduler."""
    out = {}
    for name, kwargs in SCHEDULERS.items():
        events = defaultdict(list)

        def progress(kind, run_id, done, total, events=events):
            events[run_id].append(kind)

        directory = tmp_path_factory.mktemp(name) / 'out'
        run_experiment(experiment, directory, progress=progress, **kwargs)
        out[name] = (directory, events)
    return out


@pytest.mark.parametrize('name', ['local-processes', 'local-cluster'])
def test_every_scheduler_gives_the_same_runs_and_bags_as_one_process(experiment, results, name):
    base, _ = results['in-process']
    out, _ = results[name]
    assert _summaries(out) == _summaries(base)
    assert list(_summaries(out)) == [run.id for run in experiment.runs]
    for run in experiment.runs:
        assert _bag_bytes(out, run.id) == _bag_bytes(base, run.id), run.id


@pytest.mark.parametrize('name', list(SCHEDULERS), ids=list(SCHEDULERS))
def test_every_run_reports_its_simulation_and_its_end(experiment, results, name):
    _, events = results[name]
    assert set(events) == {run.id for run in experiment.runs}
    for run_id, kinds in events.items():
        assert 'simulate' in kinds, run_id
        assert kinds.count('done') == 1 and kinds[-1] == 'done', run_id


def test_resume_on_the_cluster_runs_only_the_missing_runs(experiment, results, tmp_path):
    base, _ = results['in-process']
    out = tmp_path / 'out'
    first = dataclasses.replace(experiment, runs=experiment.runs[:3])
    run_experiment(first, out, jobs=1)
    ran = set()
    run_experiment(
        experiment,
        out,
        jobs=2,
        resume=True,
        cluster=True,
        progress=lambda kind, run_id, done, total: ran.add(run_id),
    )
    assert ran == {run.id for run in experiment.runs[3:]}
    assert _summaries(out) == _summaries(base)


def test_an_experiment_without_bags_keeps_the_same_metrics(experiment, results, tmp_path):
    base, _ = results['in-process']
    out = tmp_path / 'out'
    run_experiment(dataclasses.replace(experiment, bags=False), out, jobs=2, cluster=False)
    runs = json.loads((out / 'manifest.json').read_text())['runs']
    assert all(r['bag'] is None for r in runs)
    assert list((out / 'bags').iterdir()) == []
    metrics = _summaries(out)  # and, without bags, each run's distances p from the reference
    assert {rid: {k: v for k, v in m.items() if k != 'p'} for rid, m in metrics.items()} == (
        _summaries(base)
    )
    assert all(len(m['p']) == 4 for m in metrics.values())

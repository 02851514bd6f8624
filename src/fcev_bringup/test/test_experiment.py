# SPDX-License-Identifier: Apache-2.0
"""Experiment files: the study's matrix, sweeps, extra rows and the refusal of bad input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from fcev_bringup.cli import main
from fcev_bringup.experiment import default_experiment_path, load_experiment, parse_experiment
from fcev_site1.fuel_cell import FuelCellParams
from fcev_site2.params import MotorParams

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'experiments'


def test_paper_is_the_studys_sixteen_run_matrix():
    exp = load_experiment()
    assert Path(exp.source) == default_experiment_path()
    assert exp.step_s == 0.01 and exp.recording_period_s == 0.1 and exp.cycle.name == 'wltc_class3b'
    cells = {
        (
            r.delay_s['site1_to_site2'],
            r.delay_s['site2_to_site1'],
            r.compensator.kind,
            r.compensator.lambda_per_s,
        )
        for r in exp.runs
    }
    expected = {(d, d, 'none', 0.0) for d in (0.0, 0.25, 0.4, 0.5)} | {
        (d, d, 'sliding', lam) for d in (0.0, 0.25, 0.4, 0.5) for lam in (0.5, 1.0, 1.5)
    }
    assert cells == expected and len(exp.runs) == 16
    assert exp.run('d400_sliding_l0.5').delay_s == {'site1_to_site2': 0.4, 'site2_to_site1': 0.4}
    # lambda * t_d at most 1.5 * 0.5 = 0.75 < pi/2 for every run
    assert max(
        r.compensator.lambda_per_s * r.delay_s['site2_to_site1'] for r in exp.runs
    ) == pytest.approx(0.75)


SHIPPED = sorted(p.name for p in CONFIG.glob('*.yaml'))


@pytest.mark.parametrize('name', SHIPPED, ids=SHIPPED)
def test_every_shipped_experiment_loads_with_an_ideal_reference_run(name):
    exp = load_experiment(CONFIG / name)
    assert exp.name == Path(name).stem and exp.runs
    [reference] = [r for r in exp.runs if r.reference]
    assert all(d == 0.0 for d in reference.delay_s.values())


def test_the_rigs_experiment_runs_benches_unlike_the_sites_models():
    """rigs.yaml (make demo): a stack with 10 % more ohmic resistance, motors 5 % less
    efficient at their rated point than the default sites."""
    bench = {r.component: r.params for r in load_experiment(CONFIG / 'rigs.yaml').rigs}
    assert set(bench) == {'fuel_cell', 'motor'}
    assert bench['fuel_cell'].fuel_cell.ohmic_resistance_ohm == pytest.approx(
        1.1 * FuelCellParams().ohmic_resistance_ohm, rel=1e-12
    )
    assert bench['motor'].motor.rated_efficiency == pytest.approx(
        0.95 * MotorParams().rated_efficiency, rel=1e-12
    )


def test_extra_rows_add_compensators_without_replacing_the_matrix():
    exp = load_experiment(CONFIG / 'compensators.yaml')
    ids = [r.id for r in exp.runs]
    assert ids == [
        'd400_none',
        'd400_sliding_l1',
        'd400_sliding_adaptive_p0.367879',
        'd400_extrapolation_w50',
        'd400_model_based',
        'd0_none',
    ]
    adaptive = exp.run('d400_sliding_adaptive_p0.367879').compensator
    assert adaptive.lambda_per_s == pytest.approx(1 / (math.e * 0.4))


def test_seeds_and_asymmetric_delays_expand_to_runs_and_link_seeds():
    exp = parse_experiment(
        {
            'link': {'delay_s': 0.25, 'site2_to_site1': {'delay_s': [0.1, 0.3]}},
            'compensation': [{'compensator': 'none'}],
            'seeds': [3, 4],
            'reference': False,
        }
    )
    assert [r.id for r in exp.runs] == [
        'd250-100_none_s3',
        'd250-300_none_s3',
        'd250-100_none_s4',
        'd250-300_none_s4',
    ]
    run = exp.run('d250-300_none_s4')
    assert (run.links['site1_to_site2'].seed, run.links['site2_to_site1'].seed) == (8, 9)
    assert run.delay_s == {'site1_to_site2': 0.25, 'site2_to_site1': 0.3}


@pytest.mark.parametrize(
    ('patch', 'key', 'allowed'),
    [
        ({'lnk': {}}, 'lnk', 'one of the keys'),
        ({'link': {'delay_s': [0.25, -0.1]}}, 'link.delay_s', '[0, 3600]'),
        (
            {'compensation': [{'compensator': 'sliding', 'lambda': 4.0}]},
            'compensation[0].lambda',
            '(0, 3.142)',
        ),
        (
            {'compensation': [{'compensator': 'kalman'}]},
            'compensation[0].compensator',
            'none, sliding, extrapolation, model_based',
        ),
        ({'cycle': {'file': 'no_such_cycle.csv'}}, 'cycle.file', 'an existing CSV file'),
        ({'recording_period_s': 0.015}, 'recording_period_s', 'multiple of step_s'),
    ],
    ids=[
        'unknown_key',
        'negative_delay',
        'unstable_lambda',
        'unknown_compensator',
        'missing_cycle',
        'bad_period',
    ],
)
def test_bad_experiment_is_one_line_exit_2_and_nothing_written(
    tmp_path, capsys, patch, key, allowed
):
    doc = yaml.safe_load((CONFIG / 'paper.yaml').read_text())
    doc['link']['delay_s'] = [0.0, 0.5]
    doc.update(patch)
    file = tmp_path / 'bad.yaml'
    file.write_text(yaml.safe_dump(doc))
    out = tmp_path / 'results'
    assert main(['experiment', str(file), '--out', str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and err.startswith(f'fcev experiment: error: {key} = ')
    assert allowed in err
    assert not out.exists()


def test_unstable_lambda_is_accepted_when_allowed():
    exp = parse_experiment(
        {
            'link': {'delay_s': 0.5},
            'compensation': [{'compensator': 'sliding', 'lambda': 4.0, 'allow_unstable': True}],
        }
    )
    assert exp.runs[-1].compensator.lambda_per_s * 0.5 > math.pi / 2


def test_missing_file_and_yaml_syntax_errors(tmp_path, capsys):
    assert main(['experiment', str(tmp_path / 'none.yaml'), '--out', str(tmp_path / 'o')]) == 2
    assert 'cannot read experiment file' in capsys.readouterr().err
    bad = tmp_path / 'syntax.yaml'
    bad.write_text('link: {delay_s: [0.1,\n')
    assert main(['experiment', str(bad), '--out', str(tmp_path / 'o')]) == 2
    assert 'not valid YAML' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()

# SPDX-License-Identifier: Apache-2.0
"""Command line: report files, and exit code 2 with a clear message on bad input."""

from __future__ import annotations

import json
import shutil

import pytest

from fcev_analysis.cli import main


def test_report_written(analyze_cli, tmp_path):
    assert analyze_cli('--groups', 'd0_none', '250/none', '400/sliding/0.5') == 0
    report = tmp_path / 'report'
    html = (report / 'report.html').read_text()
    assert 'data:image/png;base64,' in html
    assert 'autocorrelated' in html
    for stem in ('indicators', 'energy', 'dunn', 'kruskal_wallis', 'p_n_vehicle_speed', 'runs'):
        assert (report / f'{stem}.csv').is_file()
        assert (report / f'{stem}.json').is_file()
    for stem in (
        'timeseries_250ms',
        'timeseries_400ms',
        'pn_heatmap',
        'transparency',
        'energy',
        'stability',
    ):
        assert (report / f'{stem}.png').stat().st_size > 1000
        assert (report / f'{stem}.svg').is_file()
    sets = {row['group_set'] for row in json.loads((report / 'kruskal_wallis.json').read_text())}
    assert sets == {'study', 'user'}
    assert (report / 'report.md').read_text().startswith('# FCEV')


def _manifest(results, tmp_path, edit):
    manifest = json.loads((results / 'manifest.json').read_text())
    for r in manifest['runs']:
        r['bag'] = str(results / r['bag'])
    manifest['runs'] = edit(manifest['runs'])
    (tmp_path / 'manifest.json').write_text(json.dumps(manifest))
    return tmp_path


def _second_bag(bag):
    """Manifest edit: the second run (d250_none) recorded in ``bag``."""

    def edit(runs):
        runs[1]['bag'] = str(bag)
        return runs

    return edit


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count('\n') == 1
    return err


def test_no_reference(results, tmp_path, capsys):
    d = _manifest(results, tmp_path, lambda runs: [r for r in runs if r['id'] != 'd0_none'])
    assert 'no no-delay (0 ms) reference' in _err(capsys, ['analyze', str(d)])


def test_missing_uncompensated(results, tmp_path, capsys):
    d = _manifest(results, tmp_path, lambda runs: [r for r in runs if r['id'] != 'd400_none'])
    assert 'no uncompensated run (compensator none) for delay 400 ms' in _err(
        capsys, ['analyze', str(d)]
    )


@pytest.mark.parametrize(
    ('source', 'bag', 'message'),
    [
        ('other_cycle', 'd0_none', 'run d250_none follows a different drive cycle'),
        ('shorter', 'd250_none', 'run d250_none lasts 29.9 s, reference d0_none lasts 39.9 s'),
    ],
    ids=['different_cycle', 'different_duration'],
)
def test_a_run_of_another_experiment_is_refused(
    results, tmp_path, capsys, request, source, bag, message
):
    other = request.getfixturevalue(source)
    d = _manifest(results, tmp_path, _second_bag(other / 'bags' / bag))
    assert message in _err(capsys, ['analyze', str(d)])


@pytest.mark.parametrize('damage', ['truncate', 'missing_topic'])
def test_bad_bag(results, bag_tools, tmp_path, capsys, damage):
    bag = tmp_path / 'bags' / 'd250_none'
    if damage == 'truncate':
        shutil.copytree(results / 'bags' / 'd250_none', bag)
        mcap = bag_tools.bag_file(bag)
        data = mcap.read_bytes()
        mcap.write_bytes(data[: len(data) * 2 // 3])
    else:
        bag_tools.copy_bag(results / 'bags' / 'd250_none', bag, drop=['/site1/battery/power'])
    d = _manifest(results, tmp_path, _second_bag(bag))
    err = _err(capsys, ['analyze', str(d)])
    assert str(bag) in err
    if damage == 'missing_topic':
        assert 'topic /site1/battery/power: is missing' in err
    assert not (d / 'report').exists()


def test_bad_arguments(results, capsys):
    assert main(['analyze', str(results), '--window', '800', '600']) == 2
    assert 'window_s' in capsys.readouterr().err
    assert (
        main(['analyze', str(results), '--window', '10', '20', '--groups', 'd0_none', 'nonsense'])
        == 2
    )
    assert 'groups' in capsys.readouterr().err
    assert main(['analyze']) == 2

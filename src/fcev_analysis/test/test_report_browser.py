# SPDX-License-Identifier: Apache-2.0
"""The HTML report of a real results directory, read top-down and rendered in headless chromium.

One module-scoped results directory: the paper matrix (16 runs) from the offline engine,
40 s of the WLTC, analysed with ``fcev analyze``, both through ``tools/run`` as a user runs
them. The report must open with its summary, then the figures, then the tables (long-form
ones collapsed), show no absolute path, and render in Debian's chromium with every image
decoded. chromium comes from ``tools/setup_system.sh`` (``make test`` runs it); the test
installs it the same way when it is missing and it runs as root, and skips only when it
cannot (not root).
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fcev_analysis.findings import ENERGY_REL_TOL, SOC_ABS_TOL

pytestmark = pytest.mark.realtime(11)

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / 'src/fcev_bringup/config/experiments/paper.yaml'
CHROMIUM = Path('/usr/bin/chromium')
DURATION_S = 40
WINDOW = (1400, 4000)

#: Flags of a headless chromium on a machine without network or display (no sandbox as root;
#: no background connections, which a closed network refuses).
CHROMIUM_FLAGS = (
    '--headless=new',
    '--no-sandbox',
    '--disable-gpu',
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--hide-scrollbars',
)

#: Appended to a copy of the report: after the load event, record every image's state in the DOM.
PROBE = """<img alt="control-broken" src="data:image/png;base64,AAAA">
<script>
window.addEventListener('load', function () {
  var rows = Array.prototype.map.call(document.images, function (img) {
    return {alt: img.alt, complete: img.complete,
            width: img.naturalWidth, height: img.naturalHeight};
  });
  var out = document.createElement('pre');
  out.id = 'image-status';
  out.textContent = JSON.stringify(rows);
  document.body.appendChild(out);
});
</script>
"""


def _run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [str(ROOT / 'tools/run'), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert done.returncode == 0, (
        f'{" ".join(args)} failed:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}'
    )
    return done


@pytest.fixture(scope='module')
def results(tmp_path_factory):
    """The paper matrix, 40 s, from the engine, and its report."""
    out = tmp_path_factory.mktemp('paper') / 'paper_40s'
    _run(
        'fcev',
        'experiment',
        str(PAPER),
        '--out',
        str(out),
        '--duration',
        str(DURATION_S),
        '--no-progress',
    )
    _run('fcev', 'analyze', str(out))
    return out


@pytest.fixture(scope='module')
def report_html(results):
    return (results / 'report' / 'report.html').read_text()


@pytest.fixture(scope='module')
def chromium():
    """Debian's chromium, installed by tools/setup_system.sh when missing and root."""
    if not CHROMIUM.is_file():
        if os.geteuid() != 0:
            pytest.skip(
                f"{CHROMIUM} is missing and this is not root, so Debian's chromium cannot be "
                'installed (as root: tools/setup_system.sh or make test)'
            )
        done = subprocess.run(
            [str(ROOT / 'tools/setup_system.sh')],
            capture_output=True,
            text=True,
            timeout=900,
            check=False,
        )
        assert done.returncode == 0 and CHROMIUM.is_file(), (
            f'installing chromium failed:\n{done.stderr}'
        )
    return CHROMIUM


def _chromium(browser: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [str(browser), *CHROMIUM_FLAGS, f'--user-data-dir={profile}', *args],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert done.returncode == 0, f'chromium failed ({done.returncode}):\n{done.stderr[-3000:]}'
    return done


def _figure_stems(report: Path) -> set[str]:
    return {p.stem for p in report.glob('*.png')}


def test_the_report_opens_with_the_summary_then_figures_then_tables(report_html):
    marks = [report_html.index(m) for m in ('id="summary"', '<img ', 'id="tables"', 'id="method"')]
    assert marks == sorted(marks)
    summary = report_html[marks[0] : marks[1]]
    for heading in (
        'Best compensator per delay',
        'Runs flagged unstable or far off',
        'Transparency',
        'Rules and thresholds',
    ):
        assert heading in summary
    assert '<details>' not in report_html[: marks[2]]


def test_the_long_form_tables_are_collapsed_and_the_study_tables_are_open(report_html):
    collapsed = re.findall(r'<details><summary>([^<(]+)', report_html)
    assert {c.strip() for c in collapsed} >= {
        'Indicators',
        'Kruskal-Wallis',
        'Dunn pairwise comparisons',
    }
    open_ = re.findall(r'<h3>([^<]+)</h3><table>', report_html)
    assert {'Runs', 'Energy', 'p_n battery_power [-]'} <= set(open_)


def test_no_absolute_path_in_the_report_and_bags_relative_to_the_results_directory(
    results, report_html
):
    md = (results / 'report' / 'report.md').read_text()
    for text in (report_html, md):
        assert str(results) not in text
        assert str(results.parent) not in text
    assert f'<h1>FCEV distributed test analysis: {results.name}</h1>' in report_html
    with (results / 'report' / 'runs.csv').open() as fobj:
        rows = list(csv.DictReader(fobj))
    assert len(rows) == 16
    assert all(r['bag'] == f'bags/{r["run_id"]}' for r in rows)


def test_the_summary_is_computed_from_the_energy_table(results):
    """The energy and SOC flags of the run checks follow from energy.csv and the thresholds."""
    report = results / 'report'
    with (report / 'energy.csv').open() as fobj:
        energy = {r['run_id']: r for r in csv.DictReader(fobj)}
    ref = energy['d0_none']
    checks = json.loads((report / 'checks.json').read_text())
    assert {c['run_id'] for c in checks} == set(energy) - {'d0_none'}
    for check in checks:
        row = energy[check['run_id']]
        d_e = float(row['source_energy_kj']) / float(ref['source_energy_kj']) - 1
        d_soc = float(row['final_soc']) - float(ref['final_soc'])
        assert check['source_energy_rel'] == pytest.approx(d_e, rel=1e-9, abs=1e-12)
        assert ('energy' in check['flags']) is (abs(d_e) > ENERGY_REL_TOL)
        assert ('SOC' in check['flags']) is (abs(d_soc) > SOC_ABS_TOL)
    best = json.loads((report / 'best_compensator.json').read_text())
    assert [b['delay'] for b in best] == ['250 ms', '400 ms', '500 ms']


def test_chromium_decodes_every_figure_of_the_report(results, chromium, tmp_path):
    report = results / 'report'
    probe = report / 'probe.html'
    probe.write_text((report / 'report.html').read_text().replace('</body>', PROBE + '</body>'))
    dom = _chromium(chromium, tmp_path / 'profile', '--dump-dom', probe.as_uri()).stdout
    found = re.search(r'<pre id="image-status">(.*?)</pre>', dom, re.DOTALL)
    assert found, 'the probe script did not run (no image-status in the DOM)'
    status = {row['alt']: row for row in json.loads(found.group(1).replace('&quot;', '"'))}
    control = status.pop('control-broken')
    assert control['complete'] and control['width'] == 0  # a broken image is seen as broken
    assert set(status) == _figure_stems(report)
    for stem, row in status.items():
        assert row['complete'], stem
        png = (report / f'{stem}.png').read_bytes()
        width, height = int.from_bytes(png[16:20], 'big'), int.from_bytes(png[20:24], 'big')
        assert (row['width'], row['height']) == (width, height), stem


def test_chromium_screenshot_of_the_report_is_a_png_with_content(results, chromium, tmp_path):
    shot = tmp_path / 'report.png'
    _chromium(
        chromium,
        tmp_path / 'profile',
        f'--screenshot={shot}',
        f'--window-size={WINDOW[0]},{WINDOW[1]}',
        (results / 'report' / 'report.html').as_uri(),
    )
    assert shot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    with Image.open(shot) as img:
        assert img.size == WINDOW
        rgb = np.asarray(img.convert('RGB'), dtype=float)
    gray = rgb.mean(axis=2)
    # Not blank (a blank page gives 0 for both): the paper report's first 4000 px are about
    # 20 % non-white with a grey spread near 50.
    assert np.mean(gray < 240) > 0.05, f'mostly white ({shot})'
    assert np.std(gray) > 20, f'almost uniform ({shot})'
    # The figures are there: coloured pixels (the heatmap, the curves), which text alone has not.
    saturation = rgb.max(axis=2) - rgb.min(axis=2)
    assert np.mean(saturation > 80) > 0.02, f'no coloured figure pixels ({shot})'

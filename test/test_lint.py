# SPDX-License-Identifier: Apache-2.0
"""The workspace passes its lint gate, as ament_flake8 and ament_copyright check a ROS package.

``ruff check`` with the configuration of ``pyproject.toml`` (line length, quotes, import
order, the import policy) must find nothing, and every Python source, shell script and
build file carries the SPDX licence identifier of ``package.xml``'s licence.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPDX = 'SPDX-License-Identifier: Apache-2.0'
SKIP_DIRS = {'.venv', 'build', 'install', 'log', '.cache', 'results', '.git'}


def _ruff() -> str:
    found = shutil.which('ruff') or str(Path(sys.executable).with_name('ruff'))
    if not Path(found).exists():
        pytest.fail('ruff is not installed in the venv (requirements.lock pins it)')
    return found


def _sources() -> list[Path]:
    out = []
    for path in sorted(ROOT.rglob('*')):
        if SKIP_DIRS & set(path.relative_to(ROOT).parts) or not path.is_file():
            continue
        if path.suffix in ('.py', '.sh') or path.name in ('Makefile', 'CMakeLists.txt', 'run'):
            out.append(path)
    return out


def test_ruff_finds_nothing():
    done = subprocess.run(
        [_ruff(), 'check', '--no-cache', '--output-format', 'concise', '.'],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-5000:] + done.stderr[-2000:]


def test_every_import_inside_a_function_says_why():
    """The import policy: a ``noqa: PLC0415`` names its reason (``-- cold start: ...``)."""
    bare = []
    for path in _sources():
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if re.match(r'\s*(from|import) .*noqa: PLC0415', line) and not re.search(
                r'noqa: PLC0415 -- \S', line
            ):
                bare.append(f'{path.relative_to(ROOT)}:{n}')
    assert not bare, f'imports inside functions without a reason: {bare[:20]}'


def test_every_package_declares_the_licence_the_headers_name():
    for manifest in sorted((ROOT / 'src').glob('*/package.xml')):
        assert re.search(r'<license>Apache-2\.0</license>', manifest.read_text()), manifest


def test_every_source_file_carries_the_spdx_header():
    missing = [
        str(p.relative_to(ROOT))
        for p in _sources()
        if SPDX not in ''.join(p.read_text().splitlines(keepends=True)[:3])
    ]
    assert not missing, (
        f'{len(missing)} files without "{SPDX}" in their first lines: {missing[:20]}'
    )


def test_the_gate_rejects_a_long_line_and_double_quotes(tmp_path):
    """The configuration is in force: a file that breaks it is reported."""
    bad = tmp_path / 'bad.py'
    bad.write_text(f'x = "{"a" * 120}"\n')
    done = subprocess.run(
        [_ruff(), 'check', '--no-cache', '--config', str(ROOT / 'pyproject.toml'), str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    assert 'E501' in done.stdout and 'Q000' in done.stdout

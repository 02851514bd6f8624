# SPDX-License-Identifier: Apache-2.0
"""The packages import each other only in the direction docs/design.md allows.

The "Package map and import direction" section of ``docs/design.md`` is the contract: its
table lists, per package, the packages it may import, and its paragraph below lists the
only modules that may import ``rclpy`` and ``launch``. Every ``import`` statement of every
library module, inside functions too, is checked against it.
"""

from __future__ import annotations

import ast
import fnmatch
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / 'docs' / 'design.md'


def _section() -> str:
    text = DESIGN.read_text()
    start = text.index('## Package map and import direction')
    end = text.index('\n## ', start + 1)
    return text[start:end]


def _allowed() -> dict[str, set[str]]:
    """package -> the fcev packages it may import (itself included)."""
    allowed = {}
    for line in _section().splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 3 and re.fullmatch(r'`fcev_\w+`', cells[0]):
            pkg = cells[0].strip('`')
            allowed[pkg] = {pkg, *re.findall(r'`(fcev_\w+)`', cells[2])}
    return allowed


def _only(library: str) -> list[str]:
    """Module patterns (``pkg/module.py`` or ``*_node.py``) that may import ``library``."""
    paragraph = ' '.join(_section().split())
    match = re.search(rf'`{library}` (?:is imported )?only by (.*?)(?:;|\.\s)', paragraph)
    assert match, f'docs/design.md: no "`{library}` ... only by" rule'
    return re.findall(r'`([\w*./]+\.py)`', match.group(1))


def _modules() -> list[tuple[str, Path]]:
    out = []
    for pkg_dir in sorted((ROOT / 'src').iterdir()):
        lib = pkg_dir / pkg_dir.name
        if lib.is_dir():
            out += [(pkg_dir.name, path) for path in sorted(lib.rglob('*.py'))]
    return out


def _imports(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (relative imports excluded)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name.split('.')[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


MODULES = _modules()


def test_the_map_names_every_package_and_only_lower_layers():
    allowed = _allowed()
    assert set(allowed) == {pkg for pkg, _ in MODULES} | {'fcev_msgs'}
    # No cycles: a package may import nothing that may import it.
    for pkg, deps in allowed.items():
        for dep in deps - {pkg}:
            assert pkg not in allowed[dep], f'{pkg} and {dep} may import each other'
    assert 'fcev_site2' not in allowed['fcev_site1'] and 'fcev_site1' not in allowed['fcev_site2']


@pytest.mark.parametrize(
    'pkg,path', MODULES, ids=[str(p.relative_to(ROOT / 'src')) for _, p in MODULES]
)
def test_module_imports_only_what_its_package_may(pkg, path):
    allowed = _allowed()
    used = {name for name in _imports(path) if name.startswith('fcev_')}
    assert used <= allowed[pkg], f'{path.name} imports {sorted(used - allowed[pkg])}'
    relative = f'{pkg}/{path.name}'
    for library in ('rclpy', 'launch'):
        if library in _imports(path):
            assert any(
                fnmatch.fnmatch(relative, pattern) or fnmatch.fnmatch(path.name, pattern)
                for pattern in _only(library)
            ), f'{relative} imports {library}'


def test_the_checker_catches_an_upward_import(tmp_path):
    """A site module importing the engine is reported (the rule can fail)."""
    bad = tmp_path / 'bad.py'
    bad.write_text('def f():\n    from fcev_bringup.engine import simulate\n    import rclpy\n')
    assert {'fcev_bringup', 'rclpy'} <= _imports(bad)
    assert 'fcev_bringup' not in _allowed()['fcev_site1']
    assert not any(fnmatch.fnmatch('fcev_site1/bad.py', p) for p in _only('rclpy'))

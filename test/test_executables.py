# SPDX-License-Identifier: Apache-2.0
"""Every declared executable is where `ros2 run` looks for it, and starts."""

from __future__ import annotations

import configparser
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = ('fcev_site1', 'fcev_site2', 'fcev_observer', 'fcev_analysis', 'fcev_bringup')


def _declared_executables():
    """(package, executable) for every console script in the packages' setup.py."""
    import ast

    found = []
    for pkg in PYTHON_PACKAGES:
        tree = ast.parse((ROOT / 'src' / pkg / 'setup.py').read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.keyword) and node.arg == 'entry_points':
                entry_points = ast.literal_eval(node.value)
                for spec in entry_points.get('console_scripts', []):
                    found.append((pkg, spec.split('=')[0].strip()))
    return found


EXECUTABLES = _declared_executables()


def test_setup_cfg_installs_scripts_to_lib_pkg():
    for pkg in PYTHON_PACKAGES:
        cfg = configparser.ConfigParser()
        cfg.read(ROOT / 'src' / pkg / 'setup.cfg')
        assert cfg['install']['install_scripts'] == f'$base/lib/{pkg}'
        assert cfg['develop']['script_dir'] == f'$base/lib/{pkg}'


def test_packages_are_in_the_ament_index():
    from ament_index_python.packages import get_packages_with_prefixes

    packages = get_packages_with_prefixes()
    for pkg in PYTHON_PACKAGES + ('fcev_msgs',):
        assert pkg in packages
        assert Path(packages[pkg]).is_relative_to(ROOT / 'install')


@pytest.mark.parametrize('pkg,exe', EXECUTABLES, ids=[f'{p}/{e}' for p, e in EXECUTABLES])
def test_executable_resolves_like_ros2_run_and_starts(pkg, exe, ros_env):
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    assert path.is_file(), f'{path} missing: ros2 run {pkg} {exe} would fail'
    assert os.access(path, os.X_OK)
    done = subprocess.run(
        [str(path), '--help'], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert 'usage' in done.stdout.lower()

# SPDX-License-Identifier: Apache-2.0
"""Repair the build-farm paths that the ROS 2 Jazzy wheels hard-code.

The wheels are built under ``/opt/python/cp311-cp311``; their CMake export files
name that prefix's Python and numpy include directories, and the ament index
records it as the parent prefix. Neither exists on a user's machine, so CMake
packages that generate Python bindings (``fcev_msgs``) fail to configure. This
script rewrites those paths inside the virtual environment only.

Usage: ``python tools/repair_ros_wheels.py VENV`` (idempotent).
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

BUILD_PREFIX = '/opt/python/cp311-cp311'


def repair(venv: Path) -> int:
    """Rewrite the build-farm paths below ``venv``; return the number of files changed."""
    import numpy

    replacements = [
        (f'{BUILD_PREFIX}/include/python3.11', sysconfig.get_paths()['include']),
        (f'{BUILD_PREFIX}/lib/python3.11/site-packages/numpy/_core/include', numpy.get_include()),
    ]
    changed = 0
    for path in (venv / 'share').glob('*/cmake/*.cmake'):
        text = path.read_text()
        if BUILD_PREFIX not in text:
            continue
        for old, new in replacements:
            text = text.replace(old, new)
        path.write_text(text)
        changed += 1
    parents = venv / 'share' / 'ament_index' / 'resource_index' / 'parent_prefix_path'
    for path in parents.glob('*'):
        text = path.read_text()
        if BUILD_PREFIX in text:
            path.write_text(text.replace(BUILD_PREFIX, str(venv)))
            changed += 1
    leftovers = [
        str(p) for p in (venv / 'share').glob('*/cmake/*.cmake') if BUILD_PREFIX in p.read_text()
    ]
    if leftovers:
        raise SystemExit(f'repair_ros_wheels: {BUILD_PREFIX} still named in {leftovers[0]}')
    return changed


if __name__ == '__main__':
    if len(sys.argv) != 2:
        raise SystemExit('usage: python tools/repair_ros_wheels.py VENV')
    n = repair(Path(sys.argv[1]).resolve())
    print(f'repair_ros_wheels: {n} files updated')

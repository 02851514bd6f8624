# SPDX-License-Identifier: Apache-2.0
"""Fixtures of the system tests in this directory: the node processes of a test.

``node_processes.py`` is loaded here, once, by path (the suite runs with
``--import-mode=importlib``, so this directory is not on ``sys.path``) and registered as
the module ``node_processes``, which the tests import; its fixture :func:`procs` is
offered to every test here.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

if 'node_processes' not in sys.modules:
    _spec = importlib.util.spec_from_file_location(
        'node_processes', Path(__file__).with_name('node_processes.py')
    )
    sys.modules['node_processes'] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules['node_processes'])

procs = sys.modules['node_processes'].procs

# SPDX-License-Identifier: Apache-2.0
"""Results directories written by the offline engine and the lock-step graph, once per session.

Every analysis test reads bags the platform really writes: the offline engine
(``fcev experiment``) on 40 s of WLTC class 3b from rest, and one 10 s lock-step graph
run (``fcev run``) for the live-vs-offline comparison. ``bag_tools.py`` makes them and
the damaged or edited copies some tests need.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from fcev_analysis.cli import main

_spec = importlib.util.spec_from_file_location(
    'bag_tools', Path(__file__).with_name('bag_tools.py')
)
tools = sys.modules.setdefault('bag_tools', importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(tools)

#: The graph run of the comparison: 10 s from rest (0 to 35 km/h), 250 ms, the observer.
GRAPH_SEGMENT = {'name': 'wltc_class3b', 'start_s': 597.0, 'end_s': 607.0}
GRAPH_RUNS = ('d0_none', 'd250_none', 'd250_sliding_l1')


@pytest.fixture(scope='session')
def bag_tools():
    """The helper module (experiments, engine and graph results, bag copies)."""
    return tools


@pytest.fixture(scope='session')
def results(tmp_path_factory):
    """Five engine runs, 40 s at 0.1 s.

    0 ms, 250 ms (none, sliding 1), 400 ms (none, sliding 0.5).
    """
    return tools.engine_results(tmp_path_factory.mktemp('res') / 'results', tools.experiment())


@pytest.fixture(scope='session')
def other_cycle(tmp_path_factory):
    """The reference run on another 40 s of the cycle (from 60 s)."""
    exp = tools.experiment(
        {'name': 'wltc_class3b', 'start_s': 60.0, 'end_s': 100.0}, run_ids=['d0_none']
    )
    return tools.engine_results(tmp_path_factory.mktemp('res2') / 'results', exp)


@pytest.fixture(scope='session')
def shorter(tmp_path_factory):
    """The reference and the 250 ms run over 30 s of the same segment instead of 40 s."""
    exp = tools.experiment(dict(tools.SEGMENT, end_s=627.0), run_ids=['d0_none', 'd250_none'])
    return tools.engine_results(tmp_path_factory.mktemp('res3') / 'results', exp)


@pytest.fixture(scope='session')
def graph_pair(tmp_path_factory, ros_env_factory):
    """Offline results of 10 s (three runs) and the lock-step graph's d250_sliding_l1 of them."""
    exp = tools.experiment(GRAPH_SEGMENT, run_ids=GRAPH_RUNS)
    root = tmp_path_factory.mktemp('graph_pair')
    offline = tools.engine_results(root / 'offline', exp)
    env = ros_env_factory(root / 'ros_log')
    live = tools.graph_results(root / 'live', exp, ['d250_sliding_l1'], env, offline)
    return offline, live


@pytest.fixture
def analyze_cli(results, tmp_path):
    """``*options -> exit code``: ``analyze`` of the engine results on the command line,
    report into ``tmp_path``, time series over 5-35 s, with further ``options``."""

    def run(*options: str) -> int:
        argv = ['analyze', str(results), '--out', str(tmp_path), '--window', '5', '35']
        return main([*argv, *options])

    return run

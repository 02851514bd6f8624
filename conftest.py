# SPDX-License-Identifier: Apache-2.0
"""Shared pytest fixtures and the parallel schedule of the suite.

* DDS isolation: every test that starts ROS processes gets a domain of its own.
* Parallel runs (``pytest -n N``, pytest-xdist, as ``make test`` runs the suite): tests
  that share an expensive fixture (module, class or package scope) stay on one worker,
  as one ``xdist_group``; every other test is scheduled alone. Groups that start real-time
  runs (marker ``realtime(seconds)``: the wall time of the group's longest run) are sent
  first, longest first, so that the long runs overlap instead of queueing at the end.
  Each worker draws its DDS domains from a range of its own.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest

# Discovery never leaves the host, whatever the caller's environment says.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')

#: Valid domain ids on Linux for the default port map.
_DOMAIN_IDS = range(1, 102)
#: Scopes whose fixtures keep their tests on one worker (session fixtures are built once
#: per worker, which the suite's cheap session fixtures allow).
_SHARED_SCOPES = ('package', 'module', 'class')


def _worker() -> tuple[int, int]:
    """Index and count of this pytest-xdist worker; ``(0, 1)`` outside a parallel run."""
    name = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    count = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    return int(name.removeprefix('gw')), max(1, count)


def _worker_domains() -> itertools.cycle:
    """Domain ids of this worker: its share of the range, from a per-process offset."""
    index, count = _worker()
    share = _DOMAIN_IDS[index::count]
    offset = os.getpid() % len(share)
    return itertools.cycle([*share[offset:], *share[:offset]])


# Each test that starts DDS gets a domain of its own, so tests never see each
# other's nodes, also when workers run tests side by side.
_DOMAINS = _worker_domains()


def _ros_env(log_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(next(_DOMAINS))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture(scope='session')
def ros_env_factory():
    """Callable ``(log_dir) -> env`` giving a fresh DDS domain for a group of processes."""
    return _ros_env


@pytest.fixture
def ros_env(tmp_path):
    """Environment for ROS subprocesses: own domain, localhost discovery, own log dir."""
    return _ros_env(tmp_path / 'ros_log')


def pytest_configure(config):
    config.addinivalue_line(
        'markers',
        'realtime(seconds): the test (or its module) starts a real-time run of about this '
        'many seconds of wall time; parallel runs send such groups first, longest first '
        '(a scheduling hint, not a time limit)',
    )


def _shared_fixtures(item: pytest.Item) -> list[tuple]:
    """Keys of the fixture instances of ``item`` that outlive one test."""
    callspec = getattr(item, 'callspec', None)
    keys = []
    for name, defs in item._fixtureinfo.name2fixturedefs.items():
        scope = defs[-1].scope
        if scope not in _SHARED_SCOPES:
            continue
        # A parametrised fixture has one instance per parameter.
        param = callspec.indices.get(name) if callspec is not None else None
        where = {
            'module': str(item.path),
            'class': (str(item.path), getattr(item.cls, '__qualname__', None)),
            'package': defs[-1].baseid,
        }[scope]
        keys.append((name, where, param))
    return keys


def _groups(items: list[pytest.Item]) -> list[list[pytest.Item]]:
    """Items joined when they share a fixture instance (union-find), in collection order."""
    parent = list(range(len(items)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[tuple, int] = {}
    for i, item in enumerate(items):
        for key in _shared_fixtures(item):
            j = owner.setdefault(key, i)
            parent[root(i)] = root(j)
    groups: dict[int, list[pytest.Item]] = {}
    for i, item in enumerate(items):
        groups.setdefault(root(i), []).append(item)
    return list(groups.values())


def _wall_s(group: list[pytest.Item]) -> float:
    marks = (item.get_closest_marker('realtime') for item in group)
    return max((float(m.args[0]) for m in marks if m is not None), default=0.0)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """In a parallel run: one ``xdist_group`` per group of shared fixtures, long ones first."""
    if not hasattr(config, 'workerinput'):  # not a pytest-xdist worker
        return
    groups = _groups(items)
    # Real-time groups first, longest first; then the largest groups; else collection order.
    order = sorted(range(len(groups)), key=lambda g: (-_wall_s(groups[g]), -len(groups[g]), g))
    items[:] = []
    for rank, g in enumerate(order):
        for item in groups[g]:
            item.add_marker(pytest.mark.xdist_group(f'g{rank:04d}'))
            items.append(item)

# SPDX-License-Identifier: Apache-2.0
"""The parallel schedule of the suite (``conftest.py``, as ``make test`` runs it).

A small suite is run with pytest-xdist on two workers, under a copy of the project's
root ``conftest.py``. Each test appends a line (test, worker, fixture instance) to a
log, from which the tests check that

* tests that share a module-scoped fixture run on one worker, and the fixture is built
  once (a parametrised one once per parameter);
* tests that share nothing are spread over both workers;
* the group marked ``realtime`` is started first, ahead of the larger unmarked groups;
* each worker draws its DDS domains from a range of its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RECORD = """
import json, os, time

def record(log, env, test, instance=None):
    with log.open('a') as f:
        f.write(json.dumps({'test': test, 'worker': os.environ['PYTEST_XDIST_WORKER'],
                            'instance': instance, 'domain': int(env['ROS_DOMAIN_ID']),
                            't': time.monotonic()}) + '\\n')
"""

SHARED = """
import os, pytest
from record import record
from pathlib import Path
LOG = Path(os.environ['SCHEDULE_LOG'])

@pytest.fixture(scope='module')
def expensive():
    return f'expensive-{os.getpid()}-{id(object())}'

@pytest.fixture(scope='module', params=['a', 'b'])
def per_param(request):
    return f'{request.param}-{os.getpid()}-{id(object())}'

@pytest.mark.parametrize('i', range(4))
def test_uses_the_shared_fixture(expensive, ros_env, i):
    record(LOG, ros_env, f'shared{i}', expensive)

@pytest.mark.parametrize('i', range(3))
def test_uses_the_parametrised_fixture(per_param, ros_env, i):
    record(LOG, ros_env, f'param{i}', per_param)
"""

LONE = """
import os, time, pytest
from record import record
from pathlib import Path
LOG = Path(os.environ['SCHEDULE_LOG'])

@pytest.mark.parametrize('i', range(8))
def test_alone(ros_env, i):
    record(LOG, ros_env, f'alone{i}')
    time.sleep(0.2)
"""

REALTIME = """
import os, pytest
from record import record
from pathlib import Path
LOG = Path(os.environ['SCHEDULE_LOG'])

@pytest.mark.realtime(100)
def test_starts_a_long_run(ros_env):
    record(LOG, ros_env, 'realtime')
"""


@pytest.fixture(scope='module')
def schedule(tmp_path_factory):
    """The log lines of the small suite run on two workers."""
    work = tmp_path_factory.mktemp('schedule')
    (work / 'conftest.py').write_text((ROOT / 'conftest.py').read_text())
    (work / 'pytest.ini').write_text('[pytest]\naddopts = -p no:cacheprovider\n')
    (work / 'record.py').write_text(RECORD)
    # the realtime module is collected last: only the schedule sends it first
    for name, text in (('a_shared', SHARED), ('b_lone', LONE), ('z_realtime', REALTIME)):
        (work / f'test_{name}.py').write_text(text)
    log = work / 'schedule.jsonl'
    env = {**os.environ, 'SCHEDULE_LOG': str(log), 'PYTHONPATH': str(work)}
    for key in ('PYTEST_XDIST_WORKER', 'PYTEST_XDIST_WORKER_COUNT', 'PYTEST_ADDOPTS'):
        env.pop(key, None)
    done = subprocess.run(
        [
            sys.executable,
            '-m',
            'pytest',
            '-n',
            '2',
            '--dist',
            'loadgroup',
            '--no-loadscope-reorder',
            '-q',
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return [json.loads(line) for line in log.read_text().splitlines()]


def _rows(schedule, prefix):
    return [r for r in schedule if r['test'].startswith(prefix)]


def test_every_test_ran_once(schedule):
    assert sorted(r['test'] for r in schedule) == sorted(
        [f'shared{i}' for i in range(4)]
        + [f'param{i}' for i in range(3)] * 2
        + [f'alone{i}' for i in range(8)]
        + ['realtime']
    )


def test_tests_sharing_a_module_fixture_run_on_one_worker_with_one_instance(schedule):
    shared = _rows(schedule, 'shared')
    assert len({r['worker'] for r in shared}) == 1
    assert len({r['instance'] for r in shared}) == 1


def test_a_parametrised_module_fixture_is_built_once_per_parameter(schedule):
    param = _rows(schedule, 'param')
    instances = {r['instance'] for r in param}
    assert len(instances) == 2
    for instance in instances:
        assert len({r['worker'] for r in param if r['instance'] == instance}) == 1


def test_tests_that_share_nothing_are_spread_over_both_workers(schedule):
    assert {r['worker'] for r in _rows(schedule, 'alone')} == {'gw0', 'gw1'}


def test_the_realtime_group_starts_first(schedule):
    (realtime,) = _rows(schedule, 'realtime')
    first = {}
    for r in schedule:
        first.setdefault(r['worker'], r)
    assert first[realtime['worker']] is realtime


def test_the_workers_draw_disjoint_dds_domains(schedule):
    domains = {w: {r['domain'] for r in schedule if r['worker'] == w} for w in ('gw0', 'gw1')}
    assert domains['gw0'] and domains['gw1']
    assert not domains['gw0'] & domains['gw1']
    assert all(1 <= d <= 101 for d in domains['gw0'] | domains['gw1'])

# SPDX-License-Identifier: Apache-2.0
"""Every command the README and the docs show runs, as written, on the built workspace.

The shell blocks of ``README.md`` and ``docs/*.md`` are read; each command line in them
must be listed in :data:`COMMANDS`, either with how the test runs it or with the reason it
cannot run here (another host, a full ROS install, the test suite itself). A command added
to the docs without an entry here fails :func:`test_every_documented_command_is_covered`.

Commands run through ``tools/run`` from the repository root exactly as printed, with two
changes only: ``results/`` points into the test's temporary directory, and the offline and
live experiments get ``--duration`` (a short segment of the same files). Each run must
exit 0 and leave what the README says it writes.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.realtime(60)

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
SHELL_BLOCK = re.compile(r'^```(?:sh|bash|console)\n(.*?)^```', re.S | re.M)

#: The segment lengths [s]: offline long enough for the car to move (WLTC starts with
#: 11 s at rest), live short enough for three runs through the graph in well under a minute.
OFFLINE_S = 30.0
LIVE_S = 5.0

#: Documented commands that do not run here, and why.
#: docs/sweeps.md: a Dask cluster of several hosts on a shared filesystem;
#: src/fcev_bringup/test/test_runner_dask.py runs the same distributed path on a LocalCluster.
CLUSTER = 'needs a cluster; test_runner_dask.py runs the distributed path on a LocalCluster'
NOT_HERE = {
    'make demo': 'the demonstration itself (minutes); run by users, not by the suite',
    'make test': 'the test command that runs this test',
    'source /opt/ros/jazzy/setup.bash': 'a full ROS install, not this venv-based workspace',
    'mkdir -p ~/fcev_ws/src && cd ~/fcev_ws/src && git clone <this repository> fcev': (
        'a full ROS install'
    ),
    'cd ~/fcev_ws': 'a full ROS install',
    'pip install --user numba scikit-posthocs rosbags tqdm': 'a full ROS install',
    'colcon build --symlink-install --base-paths src/fcev/src': 'a full ROS install',
    'source install/setup.bash': 'a full ROS install',
    'ros2 interface show fcev_msgs/msg/Site1Coupling': 'ros2cli is not in the wheels',
    'tools/run dask scheduler --port 8786': CLUSTER,
    'tools/run dask worker tcp://SCHEDULER:8786 --nworkers 2 --nthreads 1': CLUSTER,
    'tools/run fcev experiment src/fcev_bringup/config/experiments/sweep.yaml '
    '--out /shared/results/sweep --scheduler tcp://SCHEDULER:8786': CLUSTER,
}
#: docs/two_sites.md: the per-host set-up of a real two-lab test (network, firewall,
#: discovery server, one site per host); test/test_two_hosts.py runs the same nodes with the
#: same parameters between two network namespaces.
TWO_HOSTS = 'needs two hosts; the same nodes and parameters run in test/test_two_hosts.py'


def _documented(docs=DOCS) -> list[str]:
    """Command lines of the shell blocks, continuation lines joined, comments removed."""
    out = []
    for doc in docs:
        for block in SHELL_BLOCK.findall(doc.read_text()):
            for line in block.replace('\\\n', ' ').splitlines():
                line = re.sub(r'\s+#.*$', '', line).strip()
                line = re.sub(r'\s+', ' ', line)
                if line and not line.startswith('#'):
                    out.append(line)
    return out


def _two_sites_commands() -> set[str]:
    """The per-host commands of docs/two_sites.md (see :data:`TWO_HOSTS`)."""
    return {
        c for c in _documented([ROOT / 'docs' / 'two_sites.md']) if not c.startswith('tools/run')
    }


def _run(command: str, results: Path, env: dict[str, str], timeout: float) -> str:
    argv = shlex.split(command.replace('results/', f'{results}/'))
    done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f'{command}: exit {done.returncode}\n{done.stderr[-3000:]}'
    return done.stdout


def test_every_documented_command_is_covered():
    covered = set(NOT_HERE) | set(RUNS) | _two_sites_commands()
    missing = [c for c in _documented() if c not in covered]
    assert not missing, f'documented commands without a test entry: {missing}'
    assert all(c in _documented() for c in RUNS), 'RUNS lists a command the docs no longer show'


@pytest.fixture(scope='module')
def workspace(tmp_path_factory, ros_env_factory):
    """Results directory and DDS-isolated environment; tools/run keeps that domain."""
    tmp = tmp_path_factory.mktemp('readme')
    env = ros_env_factory(tmp / 'ros_log')
    # A plain shell environment: tools/run must find everything itself.
    for key in (
        'AMENT_PREFIX_PATH',
        'CMAKE_PREFIX_PATH',
        'PYTHONPATH',
        'VIRTUAL_ENV',
        'COLCON_PREFIX_PATH',
        'NUMBA_CACHE_DIR',
    ):
        env.pop(key, None)
    env['PATH'] = os.pathsep.join(
        p for p in env['PATH'].split(os.pathsep) if not p.startswith(str(ROOT))
    )
    return tmp / 'results', env


PAPER = 'src/fcev_bringup/config/experiments/paper.yaml'
HEADLINE = 'src/fcev_bringup/config/experiments/headline.yaml'
#: Commands the test runs, with the arguments it adds.
RUNS = {
    'tools/run fcev-lambda --delay 0.4 --lambda 1.5': '',
    'tools/run fcev-lambda --delay 0.4 --lambda 1.5 --json': '',
    'tools/run python -m pytest src/fcev_observer/test -q': '',
    f'tools/run fcev experiment {PAPER} --out results/paper': f'--duration {OFFLINE_S}',
    'tools/run fcev analyze results/paper': '',
    f'tools/run fcev experiment {HEADLINE} --out results/headline': f'--duration {LIVE_S}',
    f'tools/run fcev run {HEADLINE} --out results/live': f'--duration {LIVE_S}',
    f'tools/run fcev run {HEADLINE} --out results/paced --mode paced': f'--duration {LIVE_S}',
    'tools/run fcev analyze results/headline --compare results/live': '',
}
#: Run ids of the two files.
PAPER_RUNS = 16
HEADLINE_RUNS = ('d400_none', 'd400_sliding_l0.5', 'd0_none')


def test_stability_commands_print_the_verdict(workspace):
    results, env = workspace
    text = _run('tools/run fcev-lambda --delay 0.4 --lambda 1.5', results, env, 120)
    assert 'STABLE' in text and 'lambda*t_d = 0.6' in text
    verdict = json.loads(
        _run('tools/run fcev-lambda --delay 0.4 --lambda 1.5 --json', results, env, 120)
    )
    # the observer's error system is stable, the closed loop around it is not
    assert verdict['error_system']['site2_to_site1']['stable'] is True
    assert verdict['closed_loop']['stable'] is False


def test_package_test_command_runs_the_observer_tests(workspace):
    results, env = workspace
    out = _run('tools/run python -m pytest src/fcev_observer/test -q', results, env, 600)
    assert re.search(r'\d+ passed', out), out[-500:]


@pytest.fixture(scope='module')
def experiments(workspace):
    """Every experiment command of the README, in its order, each shortened."""
    results, env = workspace
    for command, extra in RUNS.items():
        if ' fcev experiment ' in command or ' fcev run ' in command:
            _run(f'{command} {extra} --no-progress', results, env, 600)
    return results


@pytest.mark.parametrize(
    'name,runs',
    [
        ('paper', PAPER_RUNS),
        ('headline', len(HEADLINE_RUNS)),
        ('live', len(HEADLINE_RUNS)),
        ('paced', len(HEADLINE_RUNS)),
    ],
    ids=['offline-paper', 'offline-headline', 'live-lockstep', 'live-paced'],
)
def test_experiment_commands_write_manifest_and_bags(experiments, name, runs):
    manifest = json.loads((experiments / name / 'manifest.json').read_text())
    assert len(manifest['runs']) == runs
    for entry in manifest['runs']:
        bag = experiments / name / entry['bag']
        assert (bag / 'metadata.yaml').is_file(), bag
        assert list(bag.glob('*.mcap')), bag


@pytest.mark.parametrize('mode', ['live', 'paced'])
def test_live_bags_hold_every_recorded_step_of_the_segment(experiments, mode):
    """The graph's bags (lock-step and paced) have every state sample the engine records."""
    from fcev_analysis.bags import read_topics

    period_s = 0.1  # headline.yaml recording_period_s
    expected = round(LIVE_S / period_s)
    for run_id in HEADLINE_RUNS:
        topics = read_topics(
            experiments / mode / 'bags' / run_id,
            {'/site1/battery/state': ['voltage'], '/site2/vehicle/state': ['speed']},
        )
        for topic, data in topics.items():
            stamps = np.asarray(data.stamp_ns)
            assert len(stamps) == expected, f'{mode}/{run_id} {topic}: {len(stamps)} of {expected}'
            assert np.all(np.diff(stamps) == round(period_s * 1e9)), f'{mode}/{run_id} {topic}'


def test_analyze_commands_write_the_reports(experiments, workspace):
    results, env = workspace
    _run('tools/run fcev analyze results/paper', results, env, 600)
    assert (results / 'paper' / 'report' / 'report.html').stat().st_size > 10_000
    assert not (results / 'paper' / 'report' / 'comparison.csv').exists()
    _run('tools/run fcev analyze results/headline --compare results/live', results, env, 600)
    table = (results / 'headline' / 'report' / 'comparison.csv').read_text()
    for run_id in HEADLINE_RUNS:
        assert run_id in table
    # The lock-step graph equals the engine: every compared run is identical.
    assert table.count('identical') >= len(HEADLINE_RUNS), table

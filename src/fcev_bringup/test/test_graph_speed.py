# SPDX-License-Identifier: Apache-2.0
"""What makes the lock-step graph cheap per step, and what it must not change.

A lock-step graph run publishes the sites' state topics on the recording grid only
(``state_period_s`` = the experiment's ``recording_period_s``: the bag keeps no other
state message) and spins its nodes with rclpy's events executor
(``fcev_bringup.graph.run_graph``), the five stepping nodes in one container process
(``cosim``: their messages are delivered inside it, not across seven processes); paced
runs keep one process per node and the states every step. Whether the
bag stays the same bit for bit is test/test_graph_vs_engine.py's; bench/graph.py measures
the CPU per step.
"""

from __future__ import annotations

import os
import subprocess
from types import SimpleNamespace

import pytest

from fcev_bringup.container_node import parse_specs
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import COMPOSED, NODES, executable, node_parameters, process_commands
from fcev_common.entry import EXECUTORS, make_executor
from fcev_common.parameters import ConfigError
from fcev_common.site_node import on_grid, state_period_ns


def _experiment(recording_period_s: float):
    return parse_experiment(
        {
            'name': 'speed',
            'cycle': {'name': 'wltc_class3b', 'end_s': 5.0},
            'step_s': 0.01,
            'recording_period_s': recording_period_s,
            'link': {'delay_s': 0.1},
        }
    )


@pytest.mark.parametrize('period', [0.1, 0.5], ids=['default-0.1s', '0.5s'])
def test_a_graph_run_publishes_the_states_on_its_recording_grid(period, tmp_path):
    experiment = _experiment(period)
    params = node_parameters(
        experiment, experiment.runs[0], mode='lockstep', bag_path=tmp_path / 'bag'
    )
    assert params['site1']['state_period_s'] == period
    assert params['site2']['state_period_s'] == period
    assert params['recorder']['decimate_period_s'] == period


def test_a_paced_run_publishes_the_states_every_step(tmp_path):
    experiment = _experiment(0.1)
    params = node_parameters(experiment, experiment.runs[0], mode='paced', bag_path=tmp_path / 'b')
    assert 'state_period_s' not in params['site1']
    assert 'state_period_s' not in params['site2']


@pytest.mark.parametrize(
    ('state_s', 'step_s', 'expected'),
    [(0.0, 0.01, 0), (0.1, 0.01, 100_000_000), (0.01, 0.01, 10_000_000), (0.3, 0.1, 300_000_000)],
    ids=['every-step', 'ten-steps', 'one-step', 'three-steps'],
)
def test_a_state_period_on_the_step_grid_is_taken_in_nanoseconds(state_s, step_s, expected):
    assert state_period_ns({'state_period_s': state_s, 'step_period_s': step_s}) == expected


@pytest.mark.parametrize('state_s', [0.015, 0.105, 0.001], ids=['1.5-steps', '10.5-steps', 'sub'])
def test_a_state_period_off_the_step_grid_is_refused_by_name(state_s):
    with pytest.raises(ConfigError, match='state_period_s'):
        state_period_ns({'state_period_s': state_s, 'step_period_s': 0.01})


@pytest.mark.parametrize(
    ('period_ns', 'sec', 'nanosec', 'published'),
    [
        (0, 0, 10_000_000, True),
        (100_000_000, 3, 0, True),
        (100_000_000, 3, 200_000_000, True),
        (100_000_000, 3, 210_000_000, False),
        (100_000_000, 0, 10_000_000, False),
        (300_000_000, 1, 200_000_000, True),
        (300_000_000, 1, 0, False),
    ],
    ids=['every-step', 'whole-second', 'on-grid', 'off-grid', 'first-step', 'across-s', 'off'],
)
def test_a_state_message_is_published_when_its_stamp_is_on_the_grid(
    period_ns, sec, nanosec, published
):
    assert on_grid(SimpleNamespace(sec=sec, nanosec=nanosec), period_ns) is published


def test_an_unknown_executor_is_refused_naming_the_variable():
    assert set(EXECUTORS) == {'single', 'events'}
    with pytest.raises(ConfigError, match='FCEV_EXECUTOR.*events.*single'):
        make_executor('multi')


def test_a_lockstep_run_composes_the_stepping_nodes_into_one_container_in_start_order(tmp_path):
    """``cosim`` runs the five stepping nodes, each under its own name, with one parameter
    file each and the namespace once; recorder and clock keep their own processes."""
    commands = process_commands(NODES, tmp_path, '/a', compose=True)
    assert list(commands) == ['cosim', 'recorder', 'clock']
    cosim = commands['cosim']
    assert cosim[0].endswith('/lib/fcev_bringup/container')
    specs = cosim[1 : cosim.index('--ros-args')]
    assert specs == [f'{n}={"/".join(NODES[n])}' for n in COMPOSED]
    files = [cosim[i + 1] for i, a in enumerate(cosim) if a == '--params-file']
    assert files == [str(tmp_path / f'{n}.yaml') for n in COMPOSED]
    assert not any(a.startswith('__node:=') for a in cosim)
    assert cosim.count('__ns:=/a') == 1
    assert commands['recorder'][2:4] == ['-r', '__node:=recorder']


def test_without_compose_every_node_has_a_process_of_its_own(tmp_path):
    commands = process_commands(NODES, tmp_path, '', compose=False)
    assert list(commands) == list(NODES)
    for node, cmd in commands.items():
        assert cmd[1:4] == ['--ros-args', '-r', f'__node:={node}']


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['site1'], r"argument 'site1': must be NAME=PACKAGE/EXECUTABLE"),
        (['a=fcev_site1'], r"argument 'a=fcev_site1': must be"),
        (['1a=fcev_site1/site1'], r"argument '1a=fcev_site1/site1': must be"),
        (['r=fcev_bringup/recorder'], r'fcev_bringup/recorder is not one of fcev_site1/site1, '),
        (['s=fcev_site1/site1', 's=fcev_site2/site2'], r'node name s is given twice'),
        ([], r'no node given'),
    ],
    ids=['no-target', 'no-executable', 'bad-name', 'not-composable', 'twice', 'none'],
)
def test_a_bad_container_argument_is_refused_naming_it_and_the_allowed_ones(args, message):
    with pytest.raises(ConfigError, match=message):
        parse_specs(args)


def test_the_container_stops_at_start_with_exit_2_on_a_bad_argument():
    proc = subprocess.run(
        [executable('fcev_bringup', 'container'), 'x=fcev_site1/nope'],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
    )
    assert proc.returncode == 2, proc.stderr
    assert "container: argument 'x=fcev_site1/nope': fcev_site1/nope is not one of" in proc.stderr

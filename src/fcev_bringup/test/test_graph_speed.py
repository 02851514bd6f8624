# SPDX-License-Identifier: Apache-2.0
"""What makes the lock-step graph cheap per step, and what it must not change.

A lock-step graph run publishes the sites' state topics on the recording grid only
(``state_period_s`` = the experiment's ``recording_period_s``: the bag keeps no other
state message) and spins its nodes with rclpy's events executor
(``fcev_bringup.graph.run_graph``); paced runs and nodes started by hand keep the
defaults (every step, ``SingleThreadedExecutor``). Whether the
bag stays the same bit for bit is test/test_graph_vs_engine.py's; bench/graph.py measures
the CPU per step.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import node_parameters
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

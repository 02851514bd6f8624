# SPDX-License-Identifier: Apache-2.0
"""What ``fcev run`` gives the graph: the namespace, the recorded topics, the clock remap;
and the observer status the offline engine writes beside the graph's layout."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from fcev_bringup.cli import main
from fcev_bringup.engine import run_experiment
from fcev_bringup.errors import ParameterError
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import GRAPH_TOPICS, STEPPING, check_namespace, ros_arguments
from fcev_common.contract import BAG_TOPICS, received_by, relative, site_topics
from fcev_common.typestore import fcev_typestore

CONFIG = Path(__file__).resolve().parents[1] / 'config'


@pytest.mark.parametrize(
    ('given', 'namespace'),
    [
        (None, ''),
        ('', ''),
        ('/', ''),
        ('fcev_a', '/fcev_a'),
        ('/lab/rig2', '/lab/rig2'),
        ('lab/rig2/', '/lab/rig2'),
    ],
    ids=['none', 'empty', 'root', 'relative', 'absolute', 'trailing-slash'],
)
def test_a_namespace_is_fully_qualified(given, namespace):
    assert check_namespace(given) == namespace


@pytest.mark.parametrize('given', ['a-b', '1a', 'a//b', 'a b', '~a'])
def test_a_name_that_is_no_ros_namespace_is_refused_naming_the_option(given):
    with pytest.raises(ParameterError, match=f'--namespace = {given!r}: must be a ROS namespace'):
        check_namespace(given)


def test_a_namespaced_node_gets_its_namespace_and_that_namespaces_clock():
    assert ros_arguments('site1', '/fcev_a') == [
        '-r',
        '__node:=site1',
        '-r',
        '__ns:=/fcev_a',
        '-r',
        '/clock:=/fcev_a/clock',
    ]
    assert ros_arguments('site1') == ['-r', '__node:=site1']


def test_the_recorder_records_the_contract_layout_relative_to_its_namespace():
    assert GRAPH_TOPICS == tuple(relative(t) for t, _ in BAG_TOPICS)
    recorder = yaml.safe_load((CONFIG / 'recorder.yaml').read_text())['recorder']
    topics = recorder['ros__parameters']['topics']
    assert sorted(topics) == sorted(GRAPH_TOPICS)
    clock = yaml.safe_load((CONFIG / 'clock.yaml').read_text())['clock']['ros__parameters']
    assert clock['stepping_nodes'] == list(STEPPING)


def test_fcev_run_refuses_a_bad_namespace_before_starting_anything(tmp_path, capsys):
    code = main(
        [
            'run',
            str(CONFIG / 'experiments' / 'headline.yaml'),
            '--out',
            str(tmp_path / 'out'),
            '--namespace',
            'a-b',
        ]
    )
    assert code == 2
    assert "--namespace = 'a-b': must be a ROS namespace" in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


@pytest.fixture(scope='module')
def engine_bag(tmp_path_factory):
    """An offline run with 400 ms and the sliding observer (lambda 0.5 1/s), 4 s."""
    experiment = parse_experiment(
        {
            'name': 'status',
            'cycle': {'name': 'wltc_class3b', 'start_s': 599.0, 'end_s': 603.0},
            'step_s': 0.01,
            'link': {'delay_s': [0.4]},
            'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
            'reference': False,
        }
    )
    out = tmp_path_factory.mktemp('engine')
    run_experiment(experiment, out, jobs=1)
    return out / 'bags' / experiment.runs[0].id


@pytest.mark.parametrize('site', ['site1', 'site2'])
def test_the_engine_writes_one_observer_status_per_received_signal_and_period(engine_bag, site):
    with AnyReader([engine_bag], default_typestore=fcev_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == site_topics(site).observer_status]
        msgs = [
            (t, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages(connections=conns)
        ]
    fields = received_by(site).fields
    assert [m.signal for _, m in msgs] == list(fields) * 4  # report times 0, 1, 2, 3 s
    assert [t for t, _ in msgs] == [k * 1_000_000_000 for k in range(4) for _ in fields]
    for _, m in msgs[2:]:  # once samples have arrived
        assert (m.compensator, m.gain, m.stable) == ('sliding', 0.5, True)
        assert m.delay == pytest.approx(0.4, abs=1e-9)
        assert m.gain_delay_product == pytest.approx(0.2, abs=1e-9)
        assert m.samples > 0 and (m.gaps, m.late, m.invalid) == (0, 0, 0)

# SPDX-License-Identifier: Apache-2.0
"""The lock-step ROS graph computes exactly what the offline engine computes.

Both engines run the same experiment (a WLTC segment with the car starting from rest):
0 ms without compensation, 400 ms with the sliding observer (lambda 0.5 1/s) and 400 ms
with the aligned model copies (``model_aligned``: each observer runs a copy of the other
site's kernel, docs/compensation.md). Real
processes over DDS (site1, site2, delay_relay, two observers, clock, recorder) against
the in-process compiled engine: every field of every state message the engine recorded
equals the graph's message of the same stamp, bit for bit, so energies, hydrogen and
speed agree exactly (a tolerance of 0.1 % / 0.01 m/s would also be met).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from fcev_common.contract import STATES, site_topics

pytestmark = pytest.mark.realtime(20)

#: The sites' model states and coupling outputs (the contract's names).
STATE_TOPICS = (*STATES, site_topics('site1').out, site_topics('site2').out)

#: The runs of the experiment that both engines run.
COMPARED = ('d0_none', 'd400_sliding_l0.5', 'd400_model_aligned')


def _experiment():
    from fcev_bringup.experiment import parse_experiment

    return parse_experiment(
        {
            'name': 'graph_vs_engine',
            'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 629.0},
            'step_s': 0.01,
            'link': {'delay_s': [0.0, 0.4]},
            'compensation': [
                {'compensator': 'none'},
                {'compensator': 'sliding', 'lambda': 0.5},
                {'compensator': 'model_aligned'},
            ],
        }
    )


def _numbers(msg, prefix=''):
    out = {}
    for name in msg.__dataclass_fields__:
        if name in ('__msgtype__', 'header') or name.isupper():
            continue
        value = getattr(msg, name)
        if isinstance(value, float):
            out[prefix + name] = value
    return out


def _by_stamp(bag: Path, topic: str) -> dict[int, dict[str, float]]:
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f'{bag}: no topic {topic}'
        out = {}
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out[stamp] = _numbers(msg)
    return out


@pytest.fixture(scope='module')
def both(tmp_path_factory, ros_env_factory):
    from fcev_bringup.engine import run_experiment
    from fcev_bringup.graph import run_graph

    experiment = _experiment()
    wanted = [r for r in experiment.runs if r.id in COMPARED]
    offline = tmp_path_factory.mktemp('offline')
    run_experiment(experiment, offline, jobs=1)
    live = tmp_path_factory.mktemp('live')
    results = {}
    for run in wanted:
        env = ros_env_factory(live / f'{run.id}_log')
        results[run.id] = run_graph(
            experiment, run, live / 'bags' / run.id, mode='lockstep', env=env, timeout_s=600
        )
    return offline, live, results


@pytest.mark.parametrize('run_id', COMPARED)
def test_lockstep_graph_equals_offline_engine(both, run_id):
    offline, live, results = both
    assert not results[run_id].interrupted
    compared = 0
    for topic in STATE_TOPICS:
        engine = _by_stamp(offline / 'bags' / run_id, topic)
        graph = _by_stamp(live / 'bags' / run_id, topic)
        assert sorted(graph) == sorted(engine), f'{topic}: same recording grid'
        for stamp, fields in engine.items():
            assert stamp in graph, f'{topic}: graph has no message stamped {stamp} ns'
            assert graph[stamp] == fields, f'{topic} at {stamp * 1e-9:.2f} s'
            compared += 1
    assert compared > 2000


def test_graph_run_drives_and_consumes_hydrogen(both):
    """The compared runs are not trivial: the car moves and the fuel cell works."""
    _, live, _ = both
    vehicle = _by_stamp(live / 'bags' / 'd400_sliding_l0.5', '/site2/vehicle/state')
    fuel_cell = _by_stamp(live / 'bags' / 'd400_sliding_l0.5', '/site1/fuel_cell/state')
    last = max(vehicle)
    assert vehicle[last]['distance'] > 100.0
    assert max(v['speed'] for v in vehicle.values()) > 5.0
    assert fuel_cell[max(fuel_cell)]['h2_consumed'] > 0.0
    speeds = np.array([vehicle[k]['speed'] for k in sorted(vehicle)])
    assert np.all(np.isfinite(speeds)) and math.isclose(speeds[0], 0.0, abs_tol=1e-12)

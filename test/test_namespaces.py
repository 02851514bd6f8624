# SPDX-License-Identifier: Apache-2.0
"""Two complete platforms side by side in one ROS domain, each in a namespace of its own.

Both lock-step graphs (site1, site2, delay_relay, two observers, clock, recorder: seven
processes each) run at the same time in the same ``ROS_DOMAIN_ID``, one in ``/fcev_a``
with a 0 ms link and no compensation, one in ``/fcev_b`` with 400 ms and the sliding
observer (lambda 0.5 1/s), over 5 s of simulated time in which the car drives off. Had
one graph heard the other's coupling samples, step reports or clock, its results would
differ: each bag must equal the offline engine's run of its own configuration bit for bit
(as in ``test_graph_vs_engine.py``), and both bags have the un-namespaced layout.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from fcev_bringup.engine import run_experiment
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import run_graph
from fcev_common.contract import BAG_TOPICS, STATES, site_topics
from fcev_common.typestore import fcev_typestore

NAMESPACES = {'d0_none': 'fcev_a', 'd400_sliding_l0.5': 'fcev_b'}
COMPARED = (*STATES, site_topics('site1').out, site_topics('site2').out)


def _experiment():
    return parse_experiment(
        {
            'name': 'side_by_side',
            'cycle': {'name': 'wltc_class3b', 'start_s': 599.0, 'end_s': 604.0},  # drives off
            'step_s': 0.01,
            'link': {'delay_s': [0.0, 0.4]},
            'compensation': [{'compensator': 'none'}, {'compensator': 'sliding', 'lambda': 0.5}],
        }
    )


def _by_stamp(bag: Path, topic: str) -> dict[int, tuple]:
    """Messages of ``topic`` by header stamp [ns]: every float field, in message order."""
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f'{bag}: no topic {topic}'
        out = {}
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out[stamp] = tuple(
                (name, getattr(msg, name))
                for name in msg.__dataclass_fields__
                if isinstance(getattr(msg, name), float)
            )
    return out


def _topics(bag: Path) -> set[str]:
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        return {c.topic for c in reader.connections}


@pytest.fixture(scope='module')
def side_by_side(tmp_path_factory, ros_env_factory):
    """Both graphs at once in one domain; the engine's runs of the same experiment."""
    experiment = _experiment()
    runs = {r.id: r for r in experiment.runs if r.id in NAMESPACES}
    offline = tmp_path_factory.mktemp('offline')
    run_experiment(experiment, offline, jobs=1)
    live = tmp_path_factory.mktemp('live')
    env = ros_env_factory(live / 'ros_log')  # one domain for both platforms
    spans = {}

    def run(run_id: str):
        start = time.monotonic()
        result = run_graph(
            experiment,
            runs[run_id],
            live / 'bags' / run_id,
            mode='lockstep',
            env=env,
            timeout_s=900,
            namespace=NAMESPACES[run_id],
        )
        spans[run_id] = (start, time.monotonic())
        return result

    with ThreadPoolExecutor(max_workers=len(NAMESPACES)) as pool:
        futures = {run_id: pool.submit(run, run_id) for run_id in NAMESPACES}
        results = {run_id: future.result() for run_id, future in futures.items()}
    return offline, live, results, spans


def test_both_platforms_ran_at_the_same_time_in_one_domain(side_by_side):
    _, _, results, spans = side_by_side
    (a0, a1), (b0, b1) = spans.values()
    overlap = min(a1, b1) - max(a0, b0)
    assert overlap > 0.8 * min(r.stepping_wall_s for r in results.values())
    assert all(not r.interrupted and r.sim_time_s >= 4.9 for r in results.values())


@pytest.mark.parametrize('run_id', list(NAMESPACES))
def test_each_namespaced_bag_equals_the_offline_engine_bit_for_bit(side_by_side, run_id):
    offline, live, _, _ = side_by_side
    compared = 0
    for topic in COMPARED:
        engine = _by_stamp(offline / 'bags' / run_id, topic)
        graph = _by_stamp(live / 'bags' / run_id, topic)
        assert sorted(graph) == sorted(engine), f'{topic}: same recording grid'
        for stamp, fields in engine.items():
            assert graph[stamp] == fields, f'{topic} at {stamp * 1e-9:.2f} s'
            compared += 1
    assert compared == len(COMPARED) * 50


def test_the_two_platforms_differ_so_crosstalk_would_show(side_by_side):
    """The car drives off in both, later with the 400 ms link: the torque demands differ."""
    _, live, _, _ = side_by_side
    speeds = [_by_stamp(live / 'bags' / run_id, STATES.vehicle) for run_id in NAMESPACES]
    last = max(speeds[0])
    assert all(dict(s[last])['speed'] > 1.0 for s in speeds)
    torques = [_by_stamp(live / 'bags' / run_id, STATES.driver) for run_id in NAMESPACES]
    differ = [t for t in torques[0] if torques[0][t] != torques[1][t]]
    assert len(differ) > 20


@pytest.mark.parametrize('run_id', list(NAMESPACES))
def test_a_namespaced_bag_has_the_layout_of_the_contract_without_the_namespace(
    side_by_side, run_id
):
    _, live, _, _ = side_by_side
    assert _topics(live / 'bags' / run_id) == {t for t, _ in BAG_TOPICS}

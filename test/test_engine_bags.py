# SPDX-License-Identifier: Apache-2.0
"""`fcev experiment` end to end on a 120 s WLTC segment: bag contents, manifest, Ctrl-C."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose, assert_array_equal

from fcev_bringup.bagwriter import fcev_typestore
from fcev_bringup.cli import main
from fcev_bringup.engine import read_manifest, run_experiment
from fcev_bringup.experiment import parse_experiment

DOC = {
    'name': 'segment',
    'cycle': {'name': 'wltc_class3b', 'end_s': 120.0},
    'step_s': 0.01,
    'recording_period_s': 0.1,
    'link': {'model': 'constant', 'delay_s': [0.0, 0.4]},
    'compensation': [{'compensator': 'none'}, {'compensator': 'sliding', 'lambda': 1.0}],
}
NS = 1_000_000_000


@pytest.fixture(scope='module')
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp('segment')
    file = root / 'segment.yaml'
    file.write_text(yaml.safe_dump(DOC))
    out = root / 'out'
    assert main(['experiment', str(file), '--out', str(out), '--jobs', '2', '--no-progress']) == 0
    return out


def _read(bag: Path, topics):
    from rosbags.highlevel import AnyReader

    data = {t: [] for t in topics}
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, log_time, raw in reader.messages(connections=conns):
            data[conn.topic].append((log_time, reader.deserialize(raw, conn.msgtype)))
    return data


def _stamp(msg):
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def test_manifest_is_the_public_contract(results):
    doc = json.loads((results / 'manifest.json').read_text())
    assert list(doc) == ['runs']
    assert [r['id'] for r in doc['runs']] == [
        'd0_none',
        'd0_sliding_l1',
        'd400_none',
        'd400_sliding_l1',
    ]
    run = doc['runs'][3]
    assert run['delay_s'] == {'site1_to_site2': 0.4, 'site2_to_site1': 0.4}
    assert (run['compensator'], run['lambda'], run['seed'], run['bag']) == (
        'sliding',
        1.0,
        1,
        'bags/d400_sliding_l1',
    )
    assert run['wall_time_s'] > 0
    config = run['config']
    assert (
        config['link']['site1_to_site2']['delay_s'] == 0.4
        and config['compensator']['lambda'] == 1.0
    )
    assert config['site2']['values']['vehicle.mass_kg'] == 1600.0
    for r in doc['runs']:
        bag = results / r['bag']
        assert (bag / 'metadata.yaml').is_file() and (bag / f'{r["id"]}_0.mcap').is_file()


@pytest.mark.parametrize('run_id', ['d0_none', 'd400_none', 'd400_sliding_l1'])
def test_manifest_summary_is_the_state_one_period_after_the_last_recorded_sample(results, run_id):
    """The summary's final state is the bag's last sample carried over the last 0.1 s."""
    entry = next(r for r in read_manifest(results) if r['id'] == run_id)
    summary = entry['summary']
    data = _read(results / entry['bag'], ['/site2/vehicle/state', '/site1/fuel_cell/state'])
    last_t, vehicle = data['/site2/vehicle/state'][-1]
    _, fuel_cell = data['/site1/fuel_cell/state'][-1]
    period = DOC['recording_period_s']
    assert summary['simulated_s'] == pytest.approx(DOC['cycle']['end_s'])
    assert last_t == round((DOC['cycle']['end_s'] - period) * NS)
    # distance: d(T) = d(T - 0.1 s) + v 0.1 s + a 0.1² s² / 2, to the change of a
    carried = vehicle.distance + vehicle.speed * period + 0.5 * vehicle.acceleration * period**2
    assert summary['distance_m'] == pytest.approx(carried, abs=0.5 * 2.0 * period**2)
    assert summary['distance_m'] > 100.0
    # hydrogen: m(T) = m(T - 0.1 s) + m_dot 0.1 s; the flow changes by at most a third
    # in 0.1 s (fuel cell rate limit 1 kW/s: 100 W against the 300 W idle)
    increment_g = 1e3 * fuel_cell.h2_mass_flow * period
    assert summary['h2_consumed_g'] == pytest.approx(
        1e3 * fuel_cell.h2_consumed + increment_g, abs=0.35 * increment_g
    )


@pytest.mark.parametrize(
    ('out_topic', 'in_topic', 'field'),
    [
        ('/site1/coupling/out', '/site2/coupling/in', 'torque_demand'),
        ('/site2/coupling/out', '/site1/coupling/in', 'vehicle_speed'),
    ],
)
def test_coupling_in_is_out_shifted_by_the_delay(results, out_topic, in_topic, field):
    data = _read(results / 'bags' / 'd400_none', [out_topic, in_topic])
    sent = {_stamp(m): (t, getattr(m, field), m.seq) for t, m in data[out_topic]}
    received = data[in_topic]
    assert len(received) == len(sent) - 4  # the last 0.4 s of samples arrive after the run ended
    for log_time, msg in received:
        stamp = _stamp(msg)
        assert log_time - stamp == 400_000_000  # arrival = stamp + 0.4 s
        assert sent[stamp][0] == stamp  # out is logged at its stamp
        assert getattr(msg, field) == sent[stamp][1] and msg.seq == sent[stamp][2]
    values_in = np.array([getattr(m, field) for _, m in received])
    values_out = np.array([v[1] for v in sent.values()])
    assert_array_equal(values_in, values_out[: values_in.size])
    assert np.ptp(values_out) > 0  # a real signal, not a constant


def test_estimates_are_stamped_for_the_time_they_estimate(results):
    data = _read(
        results / 'bags' / 'd400_sliding_l1', ['/site1/coupling/estimate', '/site1/driver/state']
    )
    estimates = data['/site1/coupling/estimate']
    assert all(_stamp(m) - t == 10_000_000 for t, m in estimates)  # made at t_{k-1} for t_k
    feedback = {_stamp(m): m.feedback_speed for _, m in data['/site1/driver/state']}
    # the driver acted on exactly the estimate for its step
    assert all(feedback[_stamp(m)] == m.vehicle_speed for _, m in estimates)


def test_battery_state_follows_sensor_msgs_conventions(results):
    data = _read(results / 'bags' / 'd0_none', ['/site1/battery/state', '/site1/battery/power'])
    state = [m for _, m in data['/site1/battery/state']]
    power = [m for _, m in data['/site1/battery/power']]
    current = np.array([m.current for m in state])
    power_current = np.array([m.current for m in power])
    watts = np.array([m.power for m in power])
    assert_allclose(current, -power_current, rtol=1e-6, atol=1e-4)  # negative when discharging
    discharging = watts > 100.0
    assert discharging.any() and np.all(current[discharging] < 0)
    assert all(m.power_supply_status == 2 for m, w in zip(state, watts) if w > 100.0)  # DISCHARGING
    soc = np.array([m.percentage for m in state])
    assert np.all((soc > 0) & (soc <= 1)) and soc[0] == pytest.approx(0.6)
    assert_allclose([m.temperature for m in state], 25.0, atol=5.0)  # deg C, not K
    assert all(m.present and m.design_capacity == pytest.approx(46.0) for m in state)
    assert_allclose([m.charge / m.capacity for m in state], soc, rtol=1e-5)


def test_diagnostics_and_link_statistics_every_second(results):
    data = _read(results / 'bags' / 'd400_sliding_l1', ['/diagnostics', '/link/statistics'])
    diag = data['/diagnostics']
    assert [t for t, _ in diag] == [i * NS for i in range(120)]
    names = [s.name for s in diag[10][1].status]
    assert names == [
        'fcev/link/site1_to_site2',
        'fcev/link/site2_to_site1',
        'fcev/observer/site2',
        'fcev/observer/site1',
    ]
    observer = {kv.key: kv.value for kv in diag[10][1].status[3].values}
    assert observer['compensator'] == 'sliding' and float(observer['gain_per_s']) == 1.0
    assert float(observer['delay_s']) == pytest.approx(0.4)
    stats = data['/link/statistics']
    assert len(stats) == 240 and {m.direction for _, m in stats} == {
        'site1_to_site2',
        'site2_to_site1',
    }
    t, last = stats[-1]
    assert t == 119 * NS and last.received == 11901 and last.delivered == 11861 and last.lost == 0
    assert last.delay_mean == pytest.approx(0.4) and last.delay_p99 == pytest.approx(0.4)


def test_interrupt_keeps_finished_runs_and_resume_completes(tmp_path):
    exp = parse_experiment(DOC)
    out = tmp_path / 'out'
    events = []

    def interrupt(event, run_id, done, total):
        events.append((event, run_id))
        if event == 'bag' and sum(1 for e in events if e[0] == 'done') == 1:
            raise KeyboardInterrupt  # while the second bag is being written

    with pytest.raises(KeyboardInterrupt):
        run_experiment(exp, out, jobs=1, progress=interrupt)
    kept = read_manifest(out)
    assert len(kept) == 1
    assert sorted(p.name for p in (out / 'bags').iterdir()) == [kept[0]['id']]
    with pytest.raises(Exception, match='--resume'):
        run_experiment(exp, out, jobs=1)
    entries = run_experiment(exp, out, jobs=1, resume=True)
    assert [e['id'] for e in entries] == [r.id for r in exp.runs]
    assert entries[[e['id'] for e in entries].index(kept[0]['id'])] == kept[0]  # not re-run
    assert sorted(p.name for p in (out / 'bags').iterdir()) == sorted(r.id for r in exp.runs)

# SPDX-License-Identifier: Apache-2.0
"""Nodes guard their inputs: NaN/inf coupling samples are dropped, counted and reported;
invalid parameters stop a node at start with one line naming the parameter and the
allowed range, exit code 2 and no traceback.
"""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest

INVALID_EVERY = 10  # the publisher sends NaN/inf in every 10th sample
SENT = 300  # samples sent (3 s at 100 Hz)
REPORT_PERIOD_S = 0.5
WALL_CLOCK = {'use_sim_time': False, 'lockstep': False}


def _publish_invalid_samples(
    procs, sent_log: Path, topic: str, kind: str, reported: Callable[[], int]
) -> np.ndarray:
    """Publish SENT samples at 100 Hz once the receiver is matched; wait until the
    receiver's reports count at least as many received samples (``reported()``); sent seq."""
    procs.publisher(sent_log, f'{topic}:{kind}', args=('--invalid-every', str(INVALID_EVERY)))

    def sent() -> int:
        return sent_log.read_text().count('\n') if sent_log.exists() else 0

    procs.wait_until(f'{SENT} samples sent', lambda: sent() >= SENT)
    assert procs.stop('publisher') == 0  # after every sample was acknowledged
    seq = np.loadtxt(sent_log, dtype=np.int64, ndmin=2)[:, 0]
    procs.wait_until(f'a report of all {seq.size} samples', lambda: reported() >= seq.size)
    return seq


def _n_invalid(seq: np.ndarray) -> int:
    return int(np.count_nonzero(seq % INVALID_EVERY == INVALID_EVERY - 1))


def _input_statuses(out: Path) -> list[dict]:
    """The ``site2: coupling input`` statuses the probe received, in order."""
    return [
        s
        for m in (np_.read_lines(out) if out.exists() else [])
        if m['topic'] == '/diagnostics'
        for s in m['msg']['status']
        if s['name'] == 'site2: coupling input'
    ]


def _received(statuses: list[dict]) -> int:
    values = {kv['key']: kv['value'] for kv in statuses[-1]['values']} if statuses else {}
    return int(values.get('received', 0))


def test_site2_drops_counts_and_reports_invalid_coupling_samples(tmp_path, procs):
    out = tmp_path / 'probe.jsonl'
    # link health off: the test publisher starts well after the site (the safe
    # state is test_two_hosts.py's subject)
    procs.node(
        'site2',
        'fcev_site2',
        'site2',
        params={**WALL_CLOCK, 'diagnostics_period_s': REPORT_PERIOD_S, 'link.timeout_s': 0.0},
    )
    procs.probe(
        out,
        '/site2/motor/state:fcev_msgs/msg/MotorState',
        '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
    )
    sent = _publish_invalid_samples(
        procs,
        tmp_path / 'sent.txt',
        '/site2/coupling/in',
        'Site1Coupling',
        lambda: _received(_input_statuses(out)),
    )
    procs.stop('probe')
    assert procs.stop('site2') == 0
    log = procs.log('site2')
    assert 'Traceback' not in log, log
    lines = np_.read_lines(out)
    motor = [m['msg'] for m in lines if m['topic'] == '/site2/motor/state']
    assert len(motor) > 100
    for field in (
        'torque',
        'speed',
        'electrical_power',
        'efficiency',
        'supply_power',
        'bus_energy_error',
    ):
        values = np.array([m[field] for m in motor])
        assert np.all(np.isfinite(values)), f'/site2/motor/state.{field} carries NaN/inf'
    # The valid samples were used: the torque demand ramps up (seq * 0.5 N*m).
    assert max(abs(m['torque']) for m in motor) > 10.0
    statuses = _input_statuses(out)
    assert statuses, 'no "site2: coupling input" status on /diagnostics'
    last = {kv['key']: kv['value'] for kv in statuses[-1]['values']}
    assert int(last['received']) == sent.size
    assert int(last['invalid']) == _n_invalid(sent) > 0
    assert int(last['accepted']) == sent.size - _n_invalid(sent)
    assert statuses[-1]['level'] == [1]  # WARN
    assert f'{_n_invalid(sent)} invalid' in statuses[-1]['message']


def _relay_statistics(out: Path) -> list[dict]:
    """The ``site1_to_site2`` link statistics the probe received, in order."""
    return [
        m['msg']
        for m in (np_.read_lines(out) if out.exists() else [])
        if m['topic'] == '/link/statistics' and m['msg']['direction'] == 'site1_to_site2'
    ]


def test_relay_drops_counts_and_reports_invalid_coupling_samples(tmp_path, procs):
    out = tmp_path / 'probe.jsonl'
    procs.node(
        'delay_relay',
        'fcev_observer',
        'delay_relay',
        params={
            **WALL_CLOCK,
            'site1_to_site2.delay_s': 0.05,
            'statistics_period_s': REPORT_PERIOD_S,
        },
    )
    procs.probe(
        out,
        '/site2/coupling/in:fcev_msgs/msg/Site1Coupling',
        '/link/statistics:fcev_msgs/msg/LinkStatistics',
    )
    sent = _publish_invalid_samples(
        procs,
        tmp_path / 'sent.txt',
        '/site1/coupling/out',
        'Site1Coupling',
        lambda: (_relay_statistics(out) or [{'received': 0}])[-1]['received'],
    )
    valid = sent[sent % INVALID_EVERY != INVALID_EVERY - 1]
    # and every valid sample has come out of the relay
    procs.wait_until(
        'every valid sample relayed',
        lambda: sum(m['topic'] == '/site2/coupling/in' for m in np_.read_lines(out)) >= valid.size,
    )
    procs.stop('probe')
    assert procs.stop('delay_relay') == 0
    log = procs.log('delay_relay')
    assert 'Traceback' not in log, log
    lines = np_.read_lines(out)
    relayed = [m['msg'] for m in lines if m['topic'] == '/site2/coupling/in']
    for m in relayed:
        assert math.isfinite(m['torque_demand']) and math.isfinite(m['source_power']), m
    np.testing.assert_array_equal([m['seq'] for m in relayed], valid)
    stats = _relay_statistics(out)
    assert stats, 'no site1_to_site2 /link/statistics'
    last = stats[-1]
    assert last['received'] == sent.size
    assert last['invalid'] == _n_invalid(sent) > 0
    assert last['delivered'] == valid.size
    assert (last['lost'], last['gaps'], last['late']) == (0, 0, 0)


def _start_fails(ros_env, package: str, exe: str, *params: str) -> str:
    """Run the node with ``params``; assert exit 2 and one clean line; return it."""
    args = [a for p in params for a in ('-p', p)]
    done = subprocess.run(
        [np_.executable(package, exe), '--ros-args', *args],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert 'Traceback' not in output, output
    # Fast DDS may log its shared-memory transport set-up; everything else is the node's.
    lines = [line for line in done.stderr.splitlines() if line.strip() and 'RTPS_' not in line]
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f'{exe}: '), lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ('package', 'exe', 'params', 'expected'),
    [
        (
            'fcev_site1',
            'site1',
            ('fuel_cell.n_cells:=-3',),
            ('fuel_cell.n_cells', '-3', '[1, 1000]'),
        ),
        ('fcev_site2', 'site2', ('step_period_s:=0.0',), ('step_period_s', '[0.0001, 1]')),
        (
            'fcev_observer',
            'observer',
            ('compensator.type:=sliding', 'compensator.lambda:=5.0', 'compensator.delay_s:=0.4'),
            ('compensator.lambda', '5', 'pi/2', 'allow_unstable'),
        ),
        (
            'fcev_observer',
            'delay_relay',
            ('site1_to_site2.delay_s:=-0.1',),
            ('site1_to_site2.delay_s', '[0, 3600]', '[s]'),
        ),
        (
            'fcev_observer',
            'delay_relay',
            ('site2_to_site1.model:=wormhole',),
            ('site2_to_site1.model', "'constant', 'jitter', 'trace'"),
        ),
        (
            'fcev_site1',
            'site1',
            ('start_time_s:=1000.0',),
            ('start_time_s', '1000.000', 'has passed'),
        ),
        ('fcev_site1', 'site1', ('link.timeout_s:=-1.0',), ('link.timeout_s', '[0, 60]', '[s]')),
        (
            'fcev_site2',
            'site2',
            ('safe_state.deceleration_mps2:=0.0',),
            ('safe_state.deceleration_mps2', '[0.1, 10]'),
        ),
    ],
    ids=[
        'site1-n_cells',
        'site2-step',
        'observer-unstable-lambda',
        'relay-negative-delay',
        'relay-model',
        'site1-start-in-the-past',
        'site1-negative-timeout',
        'site2-no-brake',
    ],
)
def test_invalid_parameter_stops_the_node_with_one_line(ros_env, package, exe, params, expected):
    line = _start_fails(ros_env, package, exe, *params)
    for text in expected:
        assert text in line, line


def test_unstable_gain_runs_when_allowed_and_is_reported(tmp_path, procs):
    """lambda*t_d = 5 * 0.4 = 2 > pi/2: refused above, allowed here, then reported unstable
    once the measured delay (samples through a 0.4 s relay) confirms it."""
    out = tmp_path / 'probe.jsonl'
    observer = {
        'site': 'site2',
        'compensator.type': 'sliding',
        'compensator.lambda': 5.0,
        'compensator.delay_s': 0.4,
        'compensator.allow_unstable': True,
        'compensator.delay_filter_s': 0.2,
        'status_period_s': 0.2,
    }
    procs.node(
        'observer', 'fcev_observer', 'observer', '-r', '__node:=observer_site2', params=observer
    )
    procs.node(
        'delay_relay', 'fcev_observer', 'delay_relay', params={'site1_to_site2.delay_s': 0.4}
    )
    procs.probe(out, '/site2/observer/status:fcev_msgs/msg/ObserverStatus')
    procs.publisher(tmp_path / 'sent.txt', '/site1/coupling/out:Site1Coupling')
    procs.wait_until(
        'an unstable status',
        lambda: any(not m['msg']['stable'] for m in np_.read_lines(out)),
    )
    time.sleep(1.0)
    procs.check_running()
    procs.stop('publisher')
    procs.stop('probe')
    assert procs.stop('observer') == 0
    assert 'Traceback' not in procs.log('observer')
    statuses = [m['msg'] for m in np_.read_lines(out)]
    status = statuses[-1]
    assert status['compensator'] == 'sliding'
    assert status['stable'] is False
    assert status['samples'] > 50
    np.testing.assert_allclose(status['gain'], 5.0)
    # The measured delay is the relay's 0.4 s plus transport and scheduling latency.
    assert 0.4 <= status['delay'] < 0.6
    np.testing.assert_allclose(status['gain_delay_product'], 5.0 * status['delay'])
    assert status['gain_delay_product'] > math.pi / 2

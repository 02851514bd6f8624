# SPDX-License-Identifier: Apache-2.0
"""Site 1 with its fuel cell as a rig that misbehaves: bad measurements are counted and
dropped, never used, and a rig that falls silent puts the site into its safe state within
``rig.timeout_s`` plus one step, with ERROR on ``/diagnostics``.

Paced on the wall clock: the site node against ``fake_fuel_cell_rig.py``, which answers
each command with a measurement whose power is the set-point plus the command's seq
(distinct values), a NaN, a 5 MW and a 1 s old measurement in between, and then nothing.
No site 2 runs (link monitor off), so the power request is 0 and the battery takes what
the fuel cell gives: its power is minus the fuel cell power the site used at each step.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    'node_processes', Path(__file__).with_name('node_processes.py')
)
np_ = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(np_)

RIG = Path(__file__).with_name('fake_fuel_cell_rig.py')
NS = 1_000_000_000
DT_NS = 10_000_000
TIMEOUT_S = 0.5
NAN_AT, RANGE_AT, STALE_AT, SILENT_FROM = 100, 120, 140, 300
SAFE_STATE = 1


@pytest.fixture(scope='module')
def run(tmp_path_factory, ros_env_factory):
    tmp = tmp_path_factory.mktemp('rig_faults')
    probe, rig_log = tmp / 'probe.jsonl', tmp / 'rig.jsonl'
    params = np_.write_params(
        tmp / 'site1.yaml',
        'site1',
        {
            'use_sim_time': False,
            'start_time_s': time.time() + 25.0,  # started and matched before step 0
            'fuel_cell.source': 'rig',
            'rig.timeout_s': TIMEOUT_S,
            'rig.max_age_s': 0.2,
            'link.timeout_s': 0.0,  # no site 2 here
            'diagnostics_period_s': 0.5,
            'cycle_start_s': 589.0,
        },
    )
    with np_.Processes(ros_env_factory(tmp / 'log'), tmp / 'logs') as procs:
        procs.script(
            'probe',
            np_.PROBE,
            '--out',
            str(probe),
            '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
            '/site1/coupling/out:fcev_msgs/msg/Site1Coupling',
            '/site1/battery/power:fcev_msgs/msg/BatteryPower',
        )
        procs.script(
            'rig',
            RIG,
            '--out',
            str(rig_log),
            *('--nan-at', str(NAN_AT), '--range-at', str(RANGE_AT)),
            *('--stale-at', str(STALE_AT), '--silent-from', str(SILENT_FROM)),
        )
        procs.node('site1', 'fcev_site1', 'site1', '--params-file', str(params))
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline:
            procs.check_running()
            lines = np_.read_lines(probe) if probe.exists() else []
            out = [x for x in lines if x['topic'] == '/site1/coupling/out']
            if any(x['msg']['status'] == SAFE_STATE for x in out) and len(out) > SILENT_FROM + 100:
                break
            time.sleep(0.2)
        time.sleep(1.0)  # the diagnostics of the entry
        for name in ('site1', 'rig', 'probe'):
            procs.stop(name)
    return np_.read_lines(probe), np_.read_lines(rig_log)


def _topic(lines, topic):
    return {x['msg']['header']['stamp']: x['msg'] for x in lines if x['topic'] == topic}


def _rig_statuses(lines):
    for x in lines:
        if x['topic'] != '/diagnostics':
            continue
        for status in x['msg']['status']:
            if status['name'] == 'site1: rig fuel_cell':
                level = status['level']  # a byte: a list of one integer in the probe's JSON
                level = level[0] if isinstance(level, list) else level
                yield level, {kv['key']: kv['value'] for kv in status['values']}


def test_a_silent_rig_puts_the_site_in_its_safe_state_within_the_timeout_plus_one_step(run):
    probe, rig = run
    last_valid = max(r['stamp_ns'] for r in rig if r['kind'] == 'valid')
    out = _topic(probe, '/site1/coupling/out')
    safe = sorted(t for t, m in out.items() if m['status'] == SAFE_STATE)
    assert safe, 'the site never entered its safe state'
    entered = safe[0]
    assert TIMEOUT_S * NS <= entered - last_valid < TIMEOUT_S * NS + DT_NS
    # running until then: the bad measurements alone do not trip it
    assert all(m['status'] == 0 for t, m in out.items() if t < entered)
    assert all(m['status'] == SAFE_STATE for t, m in out.items() if t >= entered)


def test_the_silent_rig_is_an_error_on_diagnostics(run):
    probe, _ = run
    errors = [v for level, v in _rig_statuses(probe) if level == 2]
    assert errors and errors[0]['state'] == 'down' and errors[0]['outages'] == '1'
    assert float(errors[0]['timeout_s']) == TIMEOUT_S


@pytest.mark.parametrize('counter', ['nonfinite', 'out_of_range', 'stale'])
def test_each_bad_measurement_is_counted_once(run, counter):
    probe, _ = run
    last = [v for _, v in _rig_statuses(probe)][-1]
    assert int(last[counter]) == 1
    assert int(last['accepted']) >= SILENT_FROM - 3 - 10  # the good ones used (a few late)


def test_bad_measurements_are_dropped_never_used(run):
    probe, rig = run
    used = np.array([-m['power'] for m in _topic(probe, '/site1/battery/power').values()])
    assert np.all(np.isfinite(used))
    valid = np.array(sorted(r['power'] for r in rig if r['kind'] == 'valid'))
    bad = [r['power'] for r in rig if r['kind'] in ('out_of_range', 'stale')]
    # every step used a valid measurement (the battery serves minus it, to rounding), or
    # none (0 before the first and once the rig is down); valid powers differ by >= 1 W
    nearest = np.min(np.abs(used[:, None] - valid[None, :]), axis=1)
    matched = nearest <= 1e-6 * np.abs(used)
    assert np.all(matched | (np.abs(used) < 1e-6))
    assert matched.sum() > SILENT_FROM - 20
    for power in bad:
        assert np.min(np.abs(used - power)) > 0.5

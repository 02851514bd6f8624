# SPDX-License-Identifier: Apache-2.0
"""A site with a component as a rig that misbehaves: bad measurements are counted and
dropped, never used, and a rig that falls silent puts the site into its safe state within
``rig.timeout_s`` plus one step, with ERROR on ``/diagnostics``. One run per component:
site 1's fuel cell and its battery pack (on a cycler), site 2's in-wheel motors and its
chassis dynamometer (road load).

Paced on the wall clock: the site node against ``fake_rig.py``, which answers each command
with a measurement whose power tells the command's seq apart (the fuel cell's: the
set-point plus seq; the motors': 1000 W plus seq), a NaN, a 50 MW and a 1 s old
measurement in between (and, for the motors, one with a motor missing), and then nothing.
The other site does not run (link monitor off). Site 1's power request is then 0 and its
battery takes what the fuel cell gives: its power is minus the fuel cell power the site
used at each step; a battery rig's power is what the site used. Site 2's power request is
the motors' electrical power it used, its vehicle speed the dynamometer's speed it used.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

pytestmark = pytest.mark.realtime(26)

_spec = importlib.util.spec_from_file_location(
    'rig_harness', Path(__file__).with_name('rig_harness.py')
)
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

RIG = Path(__file__).with_name('fake_rig.py')
NS = 1_000_000_000
DT_NS = 10_000_000
TIMEOUT_S = 1.0  # a loaded machine may stall a paced node for half a second
NAN_AT, RANGE_AT, STALE_AT, INCOMPLETE_AT, SILENT_FROM = 100, 120, 140, 160, 300
SAFE_STATE = 1


class Case(NamedTuple):
    """One component's run: its site's own parameters, the topic whose samples carry the
    power the site used, and how (field, sign), the faults injected."""

    params: dict
    used_topic: str
    used: tuple[str, float]
    faults: tuple[str, ...]


CASES = {
    'fuel_cell': Case(
        {'cycle_start_s': 589.0},
        '/site1/battery/power:fcev_msgs/msg/BatteryPower',
        ('power', -1.0),
        ('nan-at', 'range-at', 'stale-at'),
    ),
    'battery': Case(
        {},
        '/site1/battery/power:fcev_msgs/msg/BatteryPower',
        ('power', 1.0),
        ('nan-at', 'range-at', 'stale-at'),
    ),
    'motor': Case(
        {},
        '/site2/coupling/out:fcev_msgs/msg/Site2Coupling',
        ('power_request', 1.0),
        ('nan-at', 'range-at', 'stale-at', 'incomplete-at'),
    ),
    'road_load': Case(
        {},
        '/site2/coupling/out:fcev_msgs/msg/Site2Coupling',
        ('vehicle_speed', 1.0),
        ('nan-at', 'range-at', 'stale-at'),
    ),
}
#: The coupling output of each component's site, and its type.
OUT = {
    'fuel_cell': '/site1/coupling/out:fcev_msgs/msg/Site1Coupling',
    'battery': '/site1/coupling/out:fcev_msgs/msg/Site1Coupling',
    'motor': '/site2/coupling/out:fcev_msgs/msg/Site2Coupling',
    'road_load': '/site2/coupling/out:fcev_msgs/msg/Site2Coupling',
}
AT = {'nan-at': NAN_AT, 'range-at': RANGE_AT, 'stale-at': STALE_AT, 'incomplete-at': INCOMPLETE_AT}
#: What each fault counts as at the site.
COUNTED_AS = {
    'nan-at': 'nonfinite',
    'range-at': 'out_of_range',
    'stale-at': 'stale',
    'incomplete-at': 'nonfinite',
}


@pytest.fixture(scope='module', params=sorted(CASES))
def run(request, tmp_path_factory, ros_env_factory):
    component = request.param
    case = CASES[component]
    tmp = tmp_path_factory.mktemp(f'rig_faults_{component}')
    rig_log = tmp / 'rig.jsonl'
    limits = {'rig.timeout_s': TIMEOUT_S, 'rig.max_age_s': 0.3}
    params = harness.site_parameters(component, **limits, **case.params)
    faults = [a for f in case.faults for a in (f'--{f}', str(AT[f]))]
    rig = [str(RIG), '--component', component, '--out', str(rig_log), *faults]
    rig += ['--silent-from', str(SILENT_FROM)]
    out_topic = OUT[component].split(':')[0]

    def done(lines):
        out = [x for x in lines if x['topic'] == out_topic]
        return any(x['msg']['status'] == SAFE_STATE for x in out) and len(out) > SILENT_FROM + 100

    topics = sorted({OUT[component], case.used_topic})
    env = ros_env_factory(tmp / 'log')
    probe = harness.run_site_with_rig(tmp, env, component, params, rig, topics, done)
    return component, probe, harness.node_processes.read_lines(rig_log)


def _topic(lines, topic):
    return {x['msg']['header']['stamp']: x['msg'] for x in lines if x['topic'] == topic}


def _used(component, probe):
    """The power the site used at each step, by step time [W]."""
    field, sign = CASES[component].used
    topic = CASES[component].used_topic.split(':')[0]
    return {t: sign * m[field] for t, m in sorted(_topic(probe, topic).items())}


def test_a_silent_rig_puts_the_site_in_its_safe_state_within_the_timeout_plus_one_step(run):
    component, probe, rig = run
    # the last measurement the site accepted: the one its last used power is (a late one
    # on a loaded machine may have been dropped as stale)
    last_power = [p for p in _used(component, probe).values() if p != 0.0][-1]
    valid = [r for r in rig if r['kind'] == 'valid']
    last = min(valid, key=lambda r: abs(r['power'] - last_power))
    assert abs(last['power'] - last_power) <= 1e-6 * abs(last_power)
    out = _topic(probe, OUT[component].split(':')[0])
    safe = sorted(t for t, m in out.items() if m['status'] == SAFE_STATE)
    assert safe, 'the site never entered its safe state'
    entered = safe[0]
    assert TIMEOUT_S * NS <= entered - last['stamp_ns'] < TIMEOUT_S * NS + DT_NS
    # running until then: the bad measurements alone do not trip it
    assert all(m['status'] == 0 for t, m in out.items() if t < entered)
    assert all(m['status'] == SAFE_STATE for t, m in out.items() if t >= entered)


def test_the_silent_rig_is_an_error_on_diagnostics(run):
    component, probe, _ = run
    errors = [v for level, v in harness.rig_statuses(probe, component) if level == 2]
    assert errors and errors[0]['state'] == 'down' and errors[0]['outages'] == '1'
    assert float(errors[0]['timeout_s']) == TIMEOUT_S


@pytest.mark.parametrize('counter', ['nonfinite', 'out_of_range', 'stale'])
def test_each_bad_measurement_is_counted_once(run, counter):
    component, probe, _ = run
    statuses = [values for _, values in harness.rig_statuses(probe, component)]
    last = {key: int(value) for key, value in statuses[-1].items() if value.isdigit()}
    expected = sum(COUNTED_AS[f] == counter for f in CASES[component].faults)
    if counter == 'stale':
        # on a loaded machine the site may run a burst of late steps before an answer
        # arrives: that answer is stale too, and counted as such
        assert last[counter] >= expected
    else:
        assert last[counter] == expected
    # every measurement received is counted once: accepted or dropped for one reason
    dropped = last['nonfinite'] + last['out_of_range'] + last['stale']
    assert last['received'] == last['accepted'] + dropped
    assert last['received'] >= SILENT_FROM - 10  # the answers to the commands, a few late


def test_bad_measurements_are_dropped_never_used(run):
    component, probe, rig = run
    used = np.array(list(_used(component, probe).values()))
    assert np.all(np.isfinite(used))
    valid = np.array(sorted(r['power'] for r in rig if r['kind'] == 'valid'))
    bad = [r['power'] for r in rig if r['kind'] in ('out_of_range', 'stale', 'incomplete')]
    # every step used a valid measurement (to rounding), or none (0 before the first and
    # once the rig is down); valid powers differ by >= 1 W
    nearest = np.min(np.abs(used[:, None] - valid[None, :]), axis=1)
    matched = nearest <= 1e-6 * np.abs(used)
    assert np.all(matched | (np.abs(used) < 1e-6))
    assert matched.sum() > SILENT_FROM - 20
    for power in bad:
        assert np.min(np.abs(used - power)) > 0.5

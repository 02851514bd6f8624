# SPDX-License-Identifier: Apache-2.0
"""The rig seam's measurement gate: invalid and stale measurements are counted and dropped,
never used, and a silent rig is down after its timeout, as docs/design.md "Rig seam" says."""

from __future__ import annotations

import math

import pytest

from fcev_common.diagnostics import ERROR, OK, WARN
from fcev_common.rig_seam import COMPONENTS, MeasurementGate

DT = 10_000_000  # 10 ms
FC = COMPONENTS['fuel_cell']
GOOD = (15.0, 260.0, 3900.0, 2.8e-4, 0.01, 0.48)


def _gate(max_age_s=0.05, timeout_s=0.2):
    return MeasurementGate(FC, round(max_age_s * 1e9), round(timeout_s * 1e9))


def test_the_newest_valid_measurement_is_used_and_held():
    gate = _gate()
    gate.step(0, [])
    assert gate.values == [0.0] * 6  # nothing before the first measurement
    newer = tuple(v * 1.01 for v in GOOD)
    gate.step(2 * DT, [(DT, newer), (0, GOOD)])
    assert gate.values == list(newer)
    gate.step(3 * DT, [])
    assert gate.values == list(newer) and gate.accepted == 2


@pytest.mark.parametrize(
    'index,value,counter',
    [
        (2, math.nan, 'nonfinite'),
        (1, math.inf, 'nonfinite'),
        (2, 5.0e6, 'out_of_range'),
        (0, -500.0, 'out_of_range'),
        (5, 3.0, 'out_of_range'),
    ],
    ids=['nan-power', 'inf-current', 'power-too-high', 'negative-voltage', 'efficiency-3'],
)
def test_an_invalid_measurement_is_counted_and_dropped(index, value, counter):
    gate = _gate()
    gate.step(DT, [(0, GOOD)])
    bad = list(GOOD)
    bad[index] = value
    gate.step(2 * DT, [(DT, tuple(bad))])
    assert getattr(gate, counter) == 1 and gate.dropped == 1
    assert gate.values == list(GOOD)  # the last valid one is held, the bad one never used
    assert gate.status('site1').level == WARN


@pytest.mark.parametrize(
    'now_ns,stamp_ns',
    [(10 * DT, 3 * DT), (2 * DT, 100 * DT), (2 * DT, 0)],
    ids=['older-than-max-age', 'far-ahead', 'not-newer'],
)
def test_a_stale_measurement_is_counted_and_dropped(now_ns, stamp_ns):
    gate = _gate(max_age_s=0.05)
    gate.step(DT, [(0, GOOD)])
    later = tuple(v * 1.1 for v in GOOD)
    gate.step(now_ns, [(stamp_ns, later)])
    assert gate.stale == 1 and gate.accepted == 1
    assert gate.values == list(GOOD)


def test_a_silent_rig_is_down_after_the_timeout_with_error_and_back_with_a_measurement():
    gate = _gate(max_age_s=0.05, timeout_s=0.2)
    gate.step(0, [])
    k = 1
    while k < 50:  # measurements flow for 0.5 s
        gate.step(k * DT, [((k - 1) * DT, GOOD)])
        k += 1
    last_stamp = (k - 2) * DT
    assert not gate.down and gate.status('site1').level == OK
    while not gate.step(k * DT, []):
        k += 1
    assert k * DT - last_stamp == 20 * DT  # exactly the timeout after the newest sample
    assert gate.down and gate.values == [0.0] * 6
    status = gate.status('site1')
    assert status.level == ERROR and status.name == 'site1: rig fuel_cell'
    assert status.value('state') == 'down' and status.value('outages') == '1'
    assert gate.step((k + 1) * DT, [(k * DT, GOOD)]) and not gate.down
    assert gate.values == list(GOOD)


def test_a_rig_that_never_answers_is_down_a_timeout_after_the_start():
    gate = _gate(timeout_s=0.2)
    changed = [gate.step(k * DT, []) for k in range(25)]
    assert changed.index(True) == 20


def test_a_timeout_below_the_age_limit_is_refused_naming_both():
    with pytest.raises(ValueError, match='rig.timeout_s = 0.01.*rig.max_age_s = 0.05'):
        _gate(max_age_s=0.05, timeout_s=0.01)


def test_a_measurement_stamped_just_after_the_step_waits_for_the_next_step():
    """Paced: a bench on its own clock samples between t_k and the moment step k runs."""
    gate = _gate(max_age_s=0.05)
    gate.step(DT, [(0, GOOD)])
    later = tuple(v * 1.1 for v in GOOD)
    gate.step(2 * DT, [(2 * DT + DT // 2, later)])
    assert gate.values == list(GOOD) and gate.stale == 0
    gate.step(3 * DT, [])
    assert gate.values == list(later) and gate.accepted == 2 and gate.received == 2


def test_what_a_bench_published_before_the_run_is_ignored_not_counted():
    gate = _gate(max_age_s=0.05)
    backlog = [(-k * DT, GOOD) for k in range(100, 6, -1)]
    gate.step(0, [*backlog, (-DT, GOOD)])
    assert gate.received == 1 and gate.accepted == 1 and gate.dropped == 0

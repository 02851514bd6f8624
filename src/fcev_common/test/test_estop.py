# SPDX-License-Identifier: Apache-2.0
"""E-stop latch and safe-state supervisor of a site (pure logic, no ROS graph).

The latch engages on a request and releases only on a reset, which is refused while the
link is down; the supervisor puts the site in its safe state for any of the four reasons
and sends ``estop`` only for its own latch, so that two sites never hold each other.
"""

from __future__ import annotations

import pytest

from fcev_common.estop import (
    REASONS,
    STATUS_ESTOP,
    STATUS_RUNNING,
    STATUS_SAFE_STATE,
    EStopLatch,
    SafetySupervisor,
    status_name,
)

MS = 1_000_000


def test_true_on_the_topic_latches_and_false_does_not_release():
    latch = EStopLatch()
    assert not latch.on_input(False, 1 * MS)
    assert not latch.engaged
    assert latch.on_input(True, 5 * MS)
    assert (latch.engaged, latch.engaged_ns, latch.source, latch.engagements) == (
        True,
        5 * MS,
        'topic',
        1,
    )
    assert not latch.on_input(False, 6 * MS)
    assert latch.engaged


def test_a_second_request_keeps_the_time_and_source_of_the_first():
    latch = EStopLatch()
    assert latch.engage(10 * MS, 'service')
    assert not latch.engage(20 * MS, 'topic')
    assert not latch.on_input(True, 30 * MS)
    assert (latch.engaged_ns, latch.source, latch.engagements) == (10 * MS, 'service', 1)


def test_reset_is_refused_while_the_link_is_down_and_releases_once_it_is_up():
    latch = EStopLatch()
    latch.engage(10 * MS, 'service')
    released, message = latch.reset(20 * MS, link_up=False)
    assert not released and latch.engaged
    assert 'link' in message and 'refused' in message
    released, message = latch.reset(30 * MS, link_up=True)
    assert released and not latch.engaged
    assert latch.released_ns == 30 * MS
    # engaged again after a release: a new engagement with its own time
    assert latch.engage(40 * MS, 'topic')
    assert (latch.engaged_ns, latch.engagements) == (40 * MS, 2)


def test_reset_of_a_released_latch_succeeds_and_says_so():
    released, message = EStopLatch().reset(0, link_up=False)
    assert released
    assert message == 'e-stop was not engaged'


NORMAL = {'link_up': True, 'remote_status': STATUS_RUNNING, 'active': True}


@pytest.mark.parametrize(
    ('reason', 'change', 'status'),
    [
        ('estop', None, STATUS_ESTOP),
        ('remote_estop', {'remote_status': STATUS_ESTOP}, STATUS_SAFE_STATE),
        ('link_down', {'link_up': False}, STATUS_SAFE_STATE),
        ('inactive', {'active': False}, STATUS_SAFE_STATE),
    ],
    ids=['own_estop', 'remote_estop', 'link_down', 'inactive'],
)
def test_each_reason_alone_enters_the_safe_state_with_its_status(reason, change, status):
    sup = SafetySupervisor()
    assert not sup.update(0, **NORMAL)
    assert (sup.safe, sup.status, sup.reasons) == (False, STATUS_RUNNING, ())
    if reason == 'estop':
        sup.latch.engage(5 * MS, 'service')
    assert sup.update(10 * MS, **{**NORMAL, **(change or {})})
    assert (sup.safe, sup.reasons, sup.status) == (True, (reason,), status)
    assert (sup.safe_since_ns, sup.entries) == (10 * MS, 1)
    assert not sup.update(20 * MS, **{**NORMAL, **(change or {})})  # no second entry
    assert sup.safe_since_ns == 10 * MS


def test_a_remote_safe_state_does_not_stop_this_site():
    """Only the other site's e-stop propagates; its link-down safe state is its own."""
    sup = SafetySupervisor()
    assert not sup.update(0, **{**NORMAL, 'remote_status': STATUS_SAFE_STATE})
    assert not sup.safe and sup.status == STATUS_RUNNING


def test_two_sites_held_by_one_e_stop_are_both_released_by_its_reset():
    """Site 1 latches; site 2 follows from site 1's samples but sends safe_state, not
    estop, so site 1's reset releases both (no mutual hold)."""
    one, two = SafetySupervisor(), SafetySupervisor()
    t = 0
    for sup in (one, two):
        sup.update(t, **NORMAL)
    one.latch.engage(1 * MS, 'topic')
    for k in range(1, 4):
        t = k * 10 * MS
        one.update(t, **{**NORMAL, 'remote_status': two.status})
        two.update(t, **{**NORMAL, 'remote_status': one.status})
    assert one.reasons == ('estop',) and two.reasons == ('remote_estop',)
    assert (one.status, two.status) == (STATUS_ESTOP, STATUS_SAFE_STATE)
    assert one.latch.reset(t, link_up=True)[0]
    for k in range(4, 7):
        t = k * 10 * MS
        one.update(t, **{**NORMAL, 'remote_status': two.status})
        two.update(t, **{**NORMAL, 'remote_status': one.status})
    assert not one.safe and not two.safe
    assert one.status == two.status == STATUS_RUNNING


def test_the_reasons_are_reported_in_a_fixed_order_and_the_last_one_ends_the_safe_state():
    sup = SafetySupervisor()
    sup.latch.engage(0, 'service')
    sup.update(10 * MS, link_up=False, remote_status=STATUS_ESTOP, active=False)
    assert sup.reasons == REASONS
    sup.latch.reset(20 * MS, link_up=True)
    assert not sup.update(20 * MS, link_up=True, remote_status=STATUS_ESTOP, active=False)
    assert sup.reasons == ('remote_estop', 'inactive') and sup.status == STATUS_SAFE_STATE
    assert not sup.update(30 * MS, link_up=True, remote_status=STATUS_RUNNING, active=False)
    assert sup.update(40 * MS, link_up=True, remote_status=STATUS_RUNNING, active=True)
    assert not sup.safe and sup.entries == 1


@pytest.mark.parametrize(
    ('code', 'name'),
    [
        (STATUS_RUNNING, 'running'),
        (STATUS_SAFE_STATE, 'safe_state'),
        (STATUS_ESTOP, 'estop'),
        (7, 'unknown(7)'),
    ],
    ids=['running', 'safe_state', 'estop', 'outside_the_contract'],
)
def test_status_codes_have_the_contract_s_names(code, name):
    assert status_name(code) == name

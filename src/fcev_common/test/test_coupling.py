# SPDX-License-Identifier: Apache-2.0
"""Coupling input of a site: newest valid sample, dropped and counted samples, link health.

:class:`~fcev_common.coupling.CouplingReceiver` is exercised on messages directly;
:class:`~fcev_common.coupling.SiteInput` in a node of the test's own, its subscription fed
over DDS (a domain of its own, localhost discovery) and its clock driven on ``/clock``, so
that the link monitor's transitions fall on exact simulated times.
"""

from __future__ import annotations

import math

import pytest
from coupling_samples import FIELDS, MS, S, sample, status_values
from diagnostic_msgs.msg import DiagnosticStatus

from fcev_common import qos
from fcev_common.coupling import CouplingReceiver, SiteInput
from fcev_common.lockstep import Stepper
from fcev_msgs.msg import Site1Coupling

IN_TOPIC = '/site2/coupling/in'
ESTIMATE_TOPIC = '/site2/coupling/estimate'


def test_receiver_starts_at_zero_and_holds_the_newest_valid_sample():
    rx = CouplingReceiver('site2: coupling input', FIELDS)
    assert rx.values == [0.0, 0.0]
    assert rx.accept(sample(0, 10 * MS, 5.0, 100.0), arrival_ns=260 * MS)
    assert rx.accept(sample(1, 20 * MS, 6.0, 120.0), arrival_ns=270 * MS)
    assert rx.values == [6.0, 120.0]
    assert (rx.received, rx.accepted, rx.invalid, rx.late, rx.gaps) == (2, 2, 0, 0, 0)
    assert rx.last_delay_ns == 250 * MS  # arrival - stamp of the newest sample


@pytest.mark.parametrize('field', FIELDS)
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf], ids=['nan', 'inf', '-inf'])
def test_non_finite_samples_are_dropped_and_counted_as_invalid_not_as_gaps(field, bad):
    rx = CouplingReceiver('rx', FIELDS)
    rx.accept(sample(0, 10 * MS, 5.0, 100.0), 10 * MS)
    broken = sample(1, 20 * MS, 6.0, 120.0)
    setattr(broken, field, bad)
    assert not rx.accept(broken, 20 * MS)
    assert rx.values == [5.0, 100.0]  # the held sample stays
    assert rx.accept(sample(2, 30 * MS, 7.0, 140.0), 30 * MS)
    assert rx.values == [7.0, 140.0]
    assert (rx.received, rx.accepted, rx.invalid, rx.gaps, rx.late) == (3, 2, 1, 0, 0)
    status = rx.status()
    assert status.level == DiagnosticStatus.WARN
    assert status.message == '1 invalid samples dropped, 0 gaps'


def test_a_sample_not_newer_than_the_held_one_is_late_and_dropped():
    rx = CouplingReceiver('rx', FIELDS)
    rx.accept(sample(0, 10 * MS, 1.0), 15 * MS)
    rx.accept(sample(2, 30 * MS, 3.0), 35 * MS)
    assert not rx.accept(sample(1, 20 * MS, 2.0), 40 * MS)  # overtaken on the link
    assert not rx.accept(sample(2, 30 * MS, 9.0), 41 * MS)  # a duplicate stamp
    assert rx.values == [3.0, 2.0] and rx.last_delay_ns == 5 * MS
    assert (rx.accepted, rx.late, rx.gaps) == (2, 2, 1)  # seq 1 was missing when 2 came
    assert rx.status().level == DiagnosticStatus.WARN  # the gap


def test_missing_sequence_numbers_are_counted_once_each():
    rx = CouplingReceiver('rx', FIELDS)
    for seq in (0, 1, 4, 5, 9):
        rx.accept(sample(seq, (seq + 1) * 10 * MS), (seq + 1) * 10 * MS)
    assert rx.gaps == 2 + 3
    assert status_values(rx.status())['gaps'] == '5'


def test_status_is_ok_then_error_once_the_samples_stop_for_longer_than_stale_after():
    rx = CouplingReceiver('rx', FIELDS)
    rx.accept(sample(0, 0), 250 * MS)
    assert rx.status().level == DiagnosticStatus.OK
    assert status_values(rx.status())['delay_s'] == '0.250000'
    assert rx.status(stale_after_ns=500 * MS, now_ns=750 * MS).level == DiagnosticStatus.OK
    stale = rx.status(stale_after_ns=500 * MS, now_ns=751 * MS)
    assert (stale.level, stale.message) == (DiagnosticStatus.ERROR, 'no samples: link down')


def test_the_sender_status_is_that_of_the_newest_sample_even_one_with_dropped_values():
    rx = CouplingReceiver('rx', FIELDS)
    assert rx.sender_status == Site1Coupling.STATUS_RUNNING
    estop = sample(1, 20 * MS, math.nan)
    estop.status = Site1Coupling.STATUS_ESTOP
    assert not rx.accept(estop, 25 * MS)  # invalid values, dropped ...
    assert rx.sender_status == Site1Coupling.STATUS_ESTOP  # ... but the e-stop counts
    older = sample(0, 10 * MS)  # running, overtaken on the link
    assert rx.accept(older, 26 * MS)
    assert rx.sender_status == Site1Coupling.STATUS_ESTOP  # an older sample changes nothing
    rx.accept(sample(2, 30 * MS), 35 * MS)
    assert rx.sender_status == Site1Coupling.STATUS_RUNNING


def _site_input(
    graph,
    *,
    lockstep: bool,
    input_topic: str = IN_TOPIC,
    timeout_s: float = 0.5,
    resume_s: float = 0.5,
) -> tuple[SiteInput, object]:
    node = graph.node('site2', sim_time=not lockstep)
    stepper = Stepper(node, step_period_ns=10 * MS, lockstep=lockstep, step=lambda k, t, rel: None)
    p = {
        'input_topic': input_topic,
        'link.timeout_s': timeout_s,
        'link.resume_s': resume_s,
        'link.check_age': False,
    }
    return SiteInput(node, stepper, 'site2', Site1Coupling, FIELDS, p, qos.COUPLING, '/site1'), node


def test_lockstep_input_takes_the_released_samples_in_order_and_has_no_link_monitor(graph):
    site, _ = _site_input(graph, lockstep=True)
    assert site.monitor is None and site.link_up
    released = [sample(3, 30 * MS, 3.0), sample(4, 40 * MS, math.nan), sample(5, 50 * MS, 5.0)]
    values, changed = site.step(60 * MS, {IN_TOPIC: released})
    assert (values, changed) == ([5.0, 2.0], False)
    assert (site.input.accepted, site.input.invalid, site.input.last_delay_ns) == (2, 1, 10 * MS)
    # nothing released at the next step: the newest sample is held
    assert site.step(70 * MS, {IN_TOPIC: []}) == ([5.0, 2.0], False)
    assert [s.name for s in site.statuses()] == ['site2: coupling input']


def test_paced_link_goes_down_after_the_timeout_and_up_after_the_resume_hold(graph):
    """Down at the first step more than 0.5 s after the last arrival; up after 0.5 s of flow."""
    site, node = _site_input(graph, lockstep=False)
    t0 = 10 * S
    graph.clock(t0, wait_for=node)
    site.start(t0)
    graph.publish(IN_TOPIC, sample(0, t0, 4.0, 80.0))
    graph.spin_until(lambda: site.input.accepted == 1, what='first sample')
    transitions = []
    for k in range(1, 101):  # 1 s of 10 ms steps, no sample
        t = t0 + k * 10 * MS
        graph.clock(t, wait_for=node)
        values, changed = site.step(t, {})
        if changed:
            transitions.append((k, site.link_up))
        assert values == [4.0, 80.0]  # held through the outage
    assert transitions == [(51, False)]  # 510 ms > timeout, 500 ms is not
    assert site.monitor.outages == 1 and site.monitor.down_since_ns == t0 + 510 * MS
    link = site.statuses()[1]
    assert link.level == DiagnosticStatus.ERROR and link.message.startswith('link down')
    assert status_values(link)['state'] == 'down'
    # samples flow again every 100 ms: up once they have flowed for the resume time
    for i in range(1, 8):
        t = t0 + S + i * 100 * MS
        graph.clock(t, wait_for=node)
        graph.publish(IN_TOPIC, sample(100 + i, t, 5.0, 90.0))
        graph.spin_until(lambda i=i: site.input.accepted == 1 + i, what=f'sample {i}')
        _, changed = site.step(t, {})
        assert site.link_up == (i >= 6), i  # arrivals 1.1 .. 1.6 s span 0.5 s
        assert changed == (i == 6), i
    assert site.input.values == [5.0, 90.0] and site.input.gaps == 100  # seq 1 .. 100 missed


def test_paced_link_is_judged_on_the_raw_samples_when_the_model_consumes_estimates(graph):
    site, node = _site_input(graph, lockstep=False, input_topic=ESTIMATE_TOPIC)
    assert site.link is not site.input  # a receiver of its own for the link
    t0 = 5 * S
    graph.clock(t0, wait_for=node)
    site.start(t0)
    for k in range(0, 80):  # estimates keep coming for 0.8 s ...
        t = t0 + k * 10 * MS
        graph.clock(t, wait_for=node)
        graph.publish(ESTIMATE_TOPIC, sample(k, t + 10 * MS, float(k)))
        graph.spin_until(lambda k=k: site.input.accepted == k + 1, what=f'estimate {k}')
        site.step(t, {})
    assert site.input.values == [79.0, 2.0]
    assert site.link.received == 0 and not site.link_up  # ... but no remote sample came
    assert site.monitor.down_since_ns == t0 + 510 * MS
    assert [s.name for s in site.statuses()] == ['site2: coupling input', 'site2: link']

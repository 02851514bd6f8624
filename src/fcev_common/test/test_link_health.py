# SPDX-License-Identifier: Apache-2.0
"""Link monitor: outage detection within timeout + one step, resume after the hold."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_common.link_health import LINK_DOWN, LINK_UP, LinkMonitor

MS = 1_000_000
DT = 10 * MS
DELAY = 250 * MS
TIMEOUT = 500 * MS
RESUME = 500 * MS


def _drive(monitor: LinkMonitor, arrivals_ns: np.ndarray, t_end_ns: int) -> list[tuple[int, str]]:
    """Check the monitor at every step of a 10 ms grid; return (t, state) transitions."""
    monitor.start(0)
    arrivals = iter(np.sort(arrivals_ns).tolist())
    nxt = next(arrivals, None)
    changes = []
    state = monitor.state
    for t in range(0, t_end_ns, DT):
        while nxt is not None and nxt <= t:
            monitor.arrived(nxt)
            nxt = next(arrivals, None)
        if monitor.check(t) != state:
            state = monitor.state
            changes.append((t, state))
    return changes


def _samples(t_end_ns: int, gap: tuple[int, int] | None = None) -> np.ndarray:
    """Arrivals of 100 Hz samples after the one-way delay, without those sent in ``gap``."""
    sent = np.arange(0, t_end_ns, DT)
    if gap is not None:
        sent = sent[(sent < gap[0]) | (sent >= gap[1])]
    return sent + DELAY


def test_steady_link_stays_up():
    monitor = LinkMonitor(TIMEOUT, RESUME)
    assert _drive(monitor, _samples(20_000 * MS), 20_000 * MS) == []
    assert monitor.outages == 0


def test_two_second_cut_is_detected_within_timeout_plus_one_step_and_resumes():
    cut = (8_000 * MS, 10_000 * MS)
    monitor = LinkMonitor(TIMEOUT, RESUME)
    arrivals = _samples(20_000 * MS, cut)
    changes = _drive(monitor, arrivals, 20_000 * MS)
    assert [s for _, s in changes] == [LINK_DOWN, LINK_UP]
    last_before = arrivals[arrivals < cut[0] + DELAY].max()
    detected = changes[0][0]
    assert TIMEOUT < detected - last_before <= TIMEOUT + DT
    assert monitor.silent_since_ns == last_before
    first_after = arrivals[arrivals > cut[0] + DELAY].min()
    # up again once the samples have flowed for RESUME (checked on the step grid)
    assert RESUME <= changes[1][0] - first_after <= RESUME + DT
    assert monitor.outages == 1


def test_retransmitted_burst_alone_does_not_end_the_outage():
    """A burst of samples retransmitted at once, then silence again: still down."""
    monitor = LinkMonitor(TIMEOUT, RESUME)
    before = _samples(5_000 * MS)
    burst = np.full(100, 7_000 * MS)
    changes = _drive(monitor, np.concatenate((before, burst)), 12_000 * MS)
    assert [s for _, s in changes] == [LINK_DOWN]
    assert monitor.state == LINK_DOWN


def test_link_that_never_comes_up_is_down_one_timeout_after_the_start():
    monitor = LinkMonitor(TIMEOUT, RESUME)
    changes = _drive(monitor, np.array([], dtype=np.int64), 2_000 * MS)
    assert changes == [(TIMEOUT + DT, LINK_DOWN)]


@pytest.mark.parametrize(
    ('timeout', 'resume'),
    [(0, 0), (-MS, 0), (MS, -1)],
    ids=['zero_timeout', 'negative_timeout', 'negative_resume'],
)
def test_invalid_settings_are_refused(timeout, resume):
    with pytest.raises(ValueError, match='link'):
        LinkMonitor(timeout, resume)


def test_backlog_after_an_outage_does_not_count_as_the_link_being_back():
    """After a 2 s cut a reliable stream first delivers the samples sent during the cut,
    in bursts (one repair round trip each); with the age check the link is up only once
    fresh samples have flowed for the resume time."""
    cut = (8_000 * MS, 10_000 * MS)
    sent = np.arange(0, 20_000 * MS, DT)
    arrival = sent + DELAY
    during = (sent >= cut[0]) & (sent < cut[1] + 400 * MS)
    # backlog repaired in three bursts, 0.4 s apart (less than the timeout), the last at 11.2 s
    chunks = np.array_split(np.flatnonzero(during), 3)
    for i, idx in enumerate(chunks):
        arrival[idx] = cut[1] + (400 + 400 * i) * MS
    # a reliable reader delivers in order: later samples wait for the repaired ones
    arrival = np.maximum.accumulate(arrival)
    order = np.arange(sent.size)
    live_from = arrival[chunks[-1][-1]]
    for check_age, first_up in ((True, live_from + RESUME), (False, None)):
        monitor = LinkMonitor(TIMEOUT, RESUME, check_age)
        monitor.start(0)
        j = 0
        ups = []
        for t in range(0, 20_000 * MS, DT):
            while j < order.size and arrival[order[j]] <= t:
                monitor.arrived(int(arrival[order[j]]), int(sent[order[j]]))
                j += 1
            before = monitor.state
            if monitor.check(t) == LINK_UP and before == LINK_DOWN:
                ups.append(t)
        assert monitor.outages == 1 and monitor.state == LINK_UP
        if check_age:
            assert first_up <= ups[0] <= first_up + 2 * DT
        else:
            assert ups[0] <= live_from  # the bursts alone brought it back

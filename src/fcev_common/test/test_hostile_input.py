# SPDX-License-Identifier: Apache-2.0
"""Hostile input cannot move a site's coupling receiver (issue 14, "Forged samples",
"Huge values", "Clock trust"; docs/design.md, "Hostile input on the coupling topics").

Each finding has a test named after it, on :class:`~fcev_common.coupling.CouplingReceiver`
fed messages directly; the property tests (``hypothesis``) feed it any sequence of
samples, whatever their values, stamps and sequence numbers, then a genuine stream.
"""

from __future__ import annotations

import math

import pytest
from coupling_samples import FIELDS, MS, S, sample, status_values
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, settings
from hypothesis import strategies as st

from fcev_common.coupling import (
    MAX_SEQ_STEP,
    REANCHOR_SAMPLES,
    STAMP_TOLERANCE_NS,
    CouplingReceiver,
    SignalRange,
    coupling_ranges,
)
from fcev_common.link_health import LinkMonitor
from fcev_site1.site import Site1Params
from fcev_site2.params import Site2Params

DT = 10 * MS
DELAY = 250 * MS
RANGES = (SignalRange(-5000.0, 2500.0), SignalRange(-4e5, 4e5))


def _genuine(rx: CouplingReceiver, first: int, n: int, clock_offset_ns: int = 0) -> int:
    """Feed ``n`` genuine samples seq ``first..``, 10 ms apart, 250 ms delay; accepted."""
    taken = 0
    for seq in range(first, first + n):
        t = seq * DT
        taken += rx.accept(sample(seq, t + clock_offset_ns, float(seq)), t + DELAY)
    return taken


def _receiver() -> CouplingReceiver:
    return CouplingReceiver('site2: coupling input', FIELDS, RANGES)


def test_a_sample_stamped_an_hour_ahead_does_not_lock_the_receiver():
    rx = _receiver()
    _genuine(rx, 0, 50)
    forged = sample(50, 3600 * S, 2000.0)
    assert not rx.accept(forged, 50 * DT + DELAY)
    assert _genuine(rx, 51, 949) == 949  # every later genuine sample is taken
    assert (rx.ahead, rx.late, rx.values[0]) == (1, 0, 999.0)
    status = rx.status()
    assert status.level == DiagnosticStatus.WARN and status_values(status)['ahead'] == '1'


def test_a_stamp_within_the_tolerance_ahead_is_taken():
    rx = _receiver()
    assert rx.accept(sample(0, STAMP_TOLERANCE_NS), 0)
    assert not rx.accept(sample(1, 2 * STAMP_TOLERANCE_NS + 1), STAMP_TOLERANCE_NS)
    assert (rx.accepted, rx.ahead) == (1, 1)


def test_a_forged_seq_of_1e19_does_not_switch_gap_counting_off():
    rx = _receiver()
    _genuine(rx, 0, 10)
    assert not rx.accept(sample(10**19, 10 * DT), 10 * DT + DELAY)
    assert rx.gaps == 0 and rx.seq_jumps == 1
    for seq in (10, 11, 14, 15, 20):  # 12, 13 and 16 .. 19 are missing
        rx.accept(sample(seq, seq * DT), seq * DT + DELAY)
    assert rx.gaps == 2 + 4 and rx.last_seq == 20
    assert rx.status().level == DiagnosticStatus.WARN


@pytest.mark.parametrize(
    'new_first,jumps',
    [(0, 0), (2**64 - 5, 1), (10 * MAX_SEQ_STEP, 1)],
    ids=['restart', 'near-wrap', 'jump'],
)
def test_a_restart_or_wrap_of_seq_is_reported_and_the_new_numbering_taken_up(new_first, jumps):
    """A smaller seq stamped later is a restart, taken at once; a jump beyond the
    bounded step is dropped, and two samples in a row take the new numbering up."""
    rx = _receiver()
    _genuine(rx, 1000, 10)
    t = 2000 * DT  # later stamps, a new numbering
    assert rx.accept(sample(new_first, t), t + DELAY) == (jumps == 0)
    assert rx.accept(sample(new_first + 1, t + DT), t + DT + DELAY)
    assert (rx.seq_jumps, rx.restarts, rx.gaps, rx.last_seq) == (jumps, 1, 0, new_first + 1)
    assert status_values(rx.status())['restarts'] == '1'


def test_a_duplicate_seq_is_dropped_as_late():
    rx = _receiver()
    _genuine(rx, 0, 5)
    assert not rx.accept(sample(4, 4 * DT, 99.0), 5 * DT + DELAY)
    assert (rx.late, rx.values[0]) == (1, 4.0)


def test_late_samples_raise_warn():
    rx = _receiver()
    _genuine(rx, 0, 3)
    rx.accept(sample(5, 5 * DT), 5 * DT + DELAY)
    rx.gaps = 0  # only the late sample below is left to report
    assert not rx.accept(sample(4, 4 * DT), 6 * DT + DELAY)  # overtaken on the link
    status = rx.status()
    assert (status.level, status.message) == (DiagnosticStatus.WARN, '1 late')


def test_a_1e308_sample_is_rejected_as_out_of_range_with_warn():
    rx = _receiver()
    _genuine(rx, 0, 5)
    assert not rx.accept(sample(5, 5 * DT, 1e308), 5 * DT + DELAY)
    assert not rx.accept(sample(6, 6 * DT, 1.0, -5e5), 6 * DT + DELAY)  # below -4e5 W
    assert rx.values == [4.0, 2.0] and rx.out_of_range == 2
    status = rx.status()
    assert status.level == DiagnosticStatus.WARN and status_values(status)['out_of_range'] == '2'


def test_a_sender_clock_step_back_re_anchors_the_stream():
    """An NTP correction steps the sender's clock back 2 s: seq goes on, the stamps jump
    back; every sample is still taken and the delay is measured on the new stamps."""
    rx = _receiver()
    _genuine(rx, 0, 100)
    assert _genuine(rx, 100, 300, clock_offset_ns=-2 * S) == 300
    assert (rx.late, rx.clock_steps, rx.values[0]) == (0, 1, 399.0)
    assert rx.last_delay_ns == DELAY + 2 * S
    assert status_values(rx.status())['clock_steps'] == '1'


def test_a_foreign_publisher_is_rejected():
    """Where the middleware names each sample's publisher, the first one is pinned."""
    rx = _receiver()
    genuine, forger = b'\x01' * 16, b'\x02' * 16
    for seq in range(20):
        t = seq * DT
        assert rx.accept(sample(seq, t, float(seq)), t + DELAY, publisher=genuine)
        forged = sample(seq + 1, t + DT // 2, 2000.0)
        assert not rx.accept(forged, t + DT // 2 + DELAY, publisher=forger)
    assert (rx.accepted, rx.foreign, rx.gaps, rx.values[0]) == (20, 20, 0, 19.0)
    assert rx.status().level == DiagnosticStatus.WARN


def test_a_steady_forged_stream_with_current_stamps_does_not_keep_the_link_up():
    """A second publisher on the topic (the ROS graph's GIDs) makes the stream untrusted:
    its samples are dropped, so the link monitor sees none and goes down (safe state)."""
    rx = _receiver()
    monitor = LinkMonitor(500 * MS, 500 * MS)
    genuine, forger = b'\x01' * 16, b'\x02' * 16
    monitor.start(0)
    assert rx.check_publishers([genuine])
    for seq in range(50):  # genuine samples until 0.5 s, then only the forger's
        t = seq * DT
        if rx.accept(sample(seq, t), t + DELAY):
            monitor.arrived(t + DELAY, t)
        monitor.check(t + DELAY)
    assert monitor.up
    assert not rx.check_publishers([genuine, forger])
    for seq in range(50, 200):
        t = seq * DT
        if rx.accept(sample(seq, t, 2000.0), t + DELAY):
            monitor.arrived(t + DELAY, t)
        monitor.check(t + DELAY)
    assert not monitor.up and rx.foreign == 150 and rx.values[0] == 1.0
    assert status_values(rx.status())['foreign'] == '150'
    # the forger gone, the pinned publisher's samples count again
    assert rx.check_publishers([genuine])
    assert rx.accept(sample(200, 200 * DT), 200 * DT + DELAY)


def test_a_new_publisher_alone_on_the_topic_after_the_pinned_one_left_is_pinned():
    rx = _receiver()
    assert rx.check_publishers([b'\x01'])
    assert rx.check_publishers([b'\x03'])  # the sender restarted
    assert (rx.publisher, rx.restarts) == (b'\x03', 1)
    assert not rx.check_publishers([b'\x03', b'\x01'])


@pytest.mark.parametrize('site', ['site1', 'site2'])
def test_the_physical_ranges_hold_the_site_envelope_and_exclude_huge_values(site):
    params = Site1Params() if site == 'site1' else Site2Params()
    ranges = coupling_ranges(site, params)
    received = {
        'site1': {'vehicle_speed', 'power_request'},
        'site2': {'torque_demand', 'source_power'},
    }
    assert set(ranges) == received[site]
    for r in ranges.values():
        assert r.low < 0.0 < r.high < 1e7 and not r.contains(1e308)
    if site == 'site1':  # 150 rad/s * 0.3 m: 45 m/s top speed, four times that accepted
        assert ranges['vehicle_speed'] == SignalRange(-180.0, 180.0)
    else:  # 4 motors * 25 kW / 80 rad/s: 1250 N m peak drive torque
        assert ranges['torque_demand'].high == 5000.0


def test_coupling_ranges_names_the_site_it_does_not_know():
    with pytest.raises(ValueError, match="site = 'site3'"):
        coupling_ranges('site3', None)


# ------------------------------------------------------------------ properties
_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 0.0, 2000.0]),
)
_hostile = st.lists(
    st.tuples(
        st.integers(0, 2**64 - 1),  # seq
        st.integers(-(10**12), 10**13),  # stamp [ns]
        st.integers(0, 10**13),  # arrival [ns]
        _floats,
        _floats,
    ),
    max_size=30,
)


@settings(max_examples=150, deadline=None)
@given(_hostile)
def test_for_any_samples_the_held_values_stay_finite_and_in_range(samples):
    rx = _receiver()
    for seq, stamp, arrival, torque, power in samples:
        rx.accept(sample(seq, stamp, torque, power), arrival)
        assert all(math.isfinite(v) and r.contains(v) for r, v in zip(RANGES, rx.values))
    assert rx.received == len(samples)


@settings(max_examples=150, deadline=None)
@given(_hostile)
def test_a_genuine_stream_that_resumes_is_followed_within_the_tolerance_plus_one_step(samples):
    """Whatever came before, a genuine stream whose clock is past every earlier arrival
    is followed again after at most the stamp tolerance plus one step of its samples."""
    rx = _receiver()
    for seq, stamp, arrival, torque, power in samples:
        rx.accept(sample(seq, stamp, torque, power), arrival)
    t0 = 2 * 10**13  # the receiver's clock now: after every hostile arrival
    n = STAMP_TOLERANCE_NS // DT + 2
    start = 10**6
    taken = []
    for i in range(n):
        t = t0 + i * DT
        taken.append(rx.accept(sample(start + i, t, float(i)), t + DELAY))
    assert all(taken[REANCHOR_SAMPLES - 1 :]), taken  # the first may be a seq jump
    assert rx.values[0] == float(n - 1) and rx.last_stamp_ns == t0 + (n - 1) * DT

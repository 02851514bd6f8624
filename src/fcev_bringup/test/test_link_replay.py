# SPDX-License-Identifier: Apache-2.0
"""Replaying a measured two-host link: the engine uses each sample at the step the site did.

The functions of :mod:`fcev_bringup.link_replay` on synthetic records (the two-host tests
run them on real bags): the consumed estimate found by value (on time, taken late by a
busy executor, taken one step early), the first step of use, the replayed delays checked
against the engine's own exchange rule (:func:`fcev_observer.link.usable_step`), and the
written traces read back by the link model to the nanosecond.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from fcev_bringup.errors import ParameterError
from fcev_bringup.link_replay import (
    consumed_estimates,
    first_use_steps,
    replay_delays,
    trace_link,
)
from fcev_common.contract import DIRECTION_NAMES
from fcev_observer.link import Channel, LinkConfig, usable_step

DT_NS = 10_000_000
T0_NS = 1_797_417_346_000_000_000  # a UNIX time on the step grid, as on two hosts


def _consumed(offsets: np.ndarray, values: np.ndarray) -> np.ndarray:
    """What a site consumed at steps 0..n-1: the estimate seq ``k + offsets[k]``."""
    k = np.arange(offsets.size)
    return values[np.clip(k + offsets, 1, values.size) - 1]


@pytest.mark.parametrize(
    'offsets',
    [
        np.zeros(300, np.int64),  # the estimate for t_k at step k, as the engine
        np.r_[np.zeros(100), -np.minimum(np.arange(40), 18), np.zeros(160)].astype(np.int64),
        np.tile([0, 1], 150),  # the observer stepped first every other step
    ],
    ids=['on_time', 'taken_late_by_a_busy_executor', 'one_step_early'],
)
def test_consumed_estimate_is_found_by_its_value(offsets):
    rng = np.random.default_rng(1)
    seq = np.arange(1, 303)
    values = np.cumsum(rng.normal(0.0, 1.0, seq.size))  # distinct values
    offsets = np.maximum.accumulate(np.arange(offsets.size) + offsets) - np.arange(offsets.size)
    k = np.arange(offsets.size)
    used = consumed_estimates(seq, values, k, _consumed(offsets, values))
    assert_array_equal(used, np.clip(k + offsets, 1, None))


def test_equal_estimates_are_taken_as_the_one_for_the_step():
    """A car at rest: every estimate the same; the seq nearest the step is taken."""
    seq = np.arange(1, 102)
    values = np.zeros(seq.size)
    k = np.arange(100)
    assert_array_equal(consumed_estimates(seq, values, k, np.zeros(k.size)), np.maximum(k, 1))


#: Samples of :func:`_arrivals_and_estimates`.
N_SAMPLES = 300


def _arrivals_and_estimates() -> tuple[np.ndarray, ...]:
    """Arrivals of :data:`N_SAMPLES` samples 256 ms after their stamps, the seq and log time
    of the observer's estimates (published 2 ms after each step) and the steps."""
    stamp = T0_NS + np.arange(N_SAMPLES) * DT_NS
    arrival = stamp + 256_000_000
    est_seq = np.arange(1, N_SAMPLES + 30)
    est_log = T0_NS + (est_seq - 1) * DT_NS + 2_000_000
    return arrival, est_seq, est_log, np.arange(N_SAMPLES + 28)


def test_a_site_that_took_its_estimates_late_uses_the_samples_late():
    """Samples arrive 256 ms after their stamps; the observer publishes 2 ms after each
    step; the site consumed the estimate for t_k at step k, except for steps 100-139,
    when it fell behind by up to 18 estimates."""
    arrival, est_seq, est_log, k = _arrivals_and_estimates()
    behind = np.zeros(k.size, np.int64)
    behind[100:140] = np.minimum(np.arange(40), 18)
    consumed = np.maximum.accumulate(np.maximum(k - behind, 1))
    first = first_use_steps(arrival, est_seq, est_log, k, consumed)
    # on time: the sample is fed at step j + 26 (the first after its arrival) and its
    # estimate (seq j + 27) is used at step j + 27
    j = np.arange(N_SAMPLES)
    on_time = (first < 100) | (first > 160)
    assert_array_equal(first[on_time], (j + 27)[on_time])
    assert np.all(first >= j + 27)
    assert np.max(first - (j + 27)) == 18


def test_states_on_a_coarser_grid_give_the_steps_of_use_of_every_step():
    """Consumed inputs recorded every 10th step only: the lag of each record holds until
    the next one, so a site on time (or one step early throughout) keeps its steps."""
    arrival, est_seq, est_log, k = _arrivals_and_estimates()
    for lead in (0, 1):
        consumed = np.maximum(k + lead, 1)
        full = first_use_steps(arrival, est_seq, est_log, k, consumed)
        coarse = first_use_steps(arrival, est_seq, est_log, k[::10], consumed[::10])
        assert_array_equal(coarse[full <= k[::10][-1]], full[full <= k[::10][-1]])
        assert_array_equal(full, np.arange(N_SAMPLES) + 27 - lead)


@pytest.mark.parametrize(
    ('arrival_offset_ns', 'expected_delay_ns'),
    [
        (256_000_000, 256_000_000),  # inside the window of its step: kept as measured
        (242_000_000, 250_000_001),  # a step that used it later: moved up to the window
        (271_000_000, 260_000_000),  # the site used it earlier (its estimate one step early)
    ],
    ids=['kept', 'moved_later', 'moved_earlier'],
)
def test_replayed_delay_makes_the_engine_use_the_sample_at_its_step(
    arrival_offset_ns, expected_delay_ns
):
    j = np.arange(50)
    stamp = T0_NS + j * DT_NS
    first = j + 27  # t_{K-2} < a <= t_{K-1}: (250, 260] ms after the stamp
    delays = replay_delays(stamp, stamp + arrival_offset_ns, first, T0_NS, DT_NS)
    assert_array_equal(delays, np.full(j.size, expected_delay_ns))
    assert_array_equal(usable_step(j * DT_NS + delays, DT_NS, 0), first)


def test_replayed_delays_of_random_steps_reproduce_them_in_the_engine():
    rng = np.random.default_rng(7)
    n = 2000
    j = np.arange(n)
    stamp = T0_NS + j * DT_NS
    arrival = stamp + 250_000_000 + rng.gamma(2.0, 3e6, n).astype(np.int64)
    first = np.maximum.accumulate(j + 26 + rng.integers(0, 4, n))
    delays = replay_delays(stamp, np.maximum.accumulate(arrival), first, T0_NS, DT_NS)
    assert np.all(delays >= 0)
    assert_array_equal(usable_step(j * DT_NS + delays, DT_NS, 0), first)


def test_written_traces_replay_to_the_nanosecond(tmp_path):
    rng = np.random.default_rng(3)
    delays = {d: 250_000_000 + rng.integers(0, 30_000_000, 500) for d in DIRECTION_NAMES}
    link = trace_link(delays, tmp_path / 'link')
    for d in DIRECTION_NAMES:
        config = LinkConfig.from_dict(link[d], name=f'link.{d}')
        assert config.model == 'trace' and not config.trace.loop
        arrival = Channel(config).schedule(500, DT_NS)
        # in order: the replayed arrival of each sample, held behind an earlier one
        expected = np.maximum.accumulate(np.arange(500) * DT_NS + delays[d])
        assert_array_equal(arrival, expected)


@pytest.mark.parametrize(
    ('call', 'name'),
    [
        (lambda: replay_delays([0, 1], [0], [1, 2], 0, DT_NS), 'stamp_ns/arrival_ns/first_step'),
        (lambda: replay_delays([0], [0], [1], 0, 0), 'dt_ns'),
        (lambda: consumed_estimates([1, 1], [0.0, 0.0], [0], [0.0]), 'estimate_seq'),
        (lambda: consumed_estimates([1, 2], [0.0], [0], [0.0]), 'estimate_values'),
        (lambda: first_use_steps([0], [1], [0], [], []), 'estimate_log_ns/consumed_seq'),
    ],
    ids=['shapes', 'step', 'seq_not_increasing', 'values_shape', 'no_steps'],
)
def test_bad_input_names_the_parameter(call, name):
    with pytest.raises(ParameterError, match=name):
        call()

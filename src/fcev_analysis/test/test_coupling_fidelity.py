# SPDX-License-Identifier: Apache-2.0
"""Reference-free coupling fidelity: analytic cases of the figures, and real bags.

The normalised RMS coupling error of a sine received late by ``d`` is ``2 |sin(w d / 2)|``
over whole periods, and 0 for a perfect estimate; a pure delay moves energy in time but
creates none, so the DC bus mismatch of a delayed pulse is 0. On the engine's bags the
figures come from the estimate topics, and without them from the held received samples.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from fcev_analysis.bags import TopicData
from fcev_analysis.coupling_fidelity import (
    ABSOLUTE,
    COUPLING_SIGNALS,
    ENERGY_MISMATCH,
    RELATIVE,
    USED_ESTIMATE,
    USED_INCOMING,
    FidelityRow,
    energy_mismatch,
    held,
    normalized_rms_error,
    rank_correlations,
    read_fidelity,
    run_fidelity,
    spearman,
)
from fcev_analysis.indicators import IndicatorRow
from fcev_analysis.runs import load_run_specs

STEP_S = 0.01
PERIOD_S = 2.0
OMEGA = 2 * math.pi / PERIOD_S
#: 20 whole periods, 200 samples per period.
TIME_S = np.arange(0, int(round(20 * PERIOD_S / STEP_S))) * STEP_S


@pytest.mark.parametrize(
    'delay_s',
    [0.01, 0.1, PERIOD_S / 6, PERIOD_S / 4, PERIOD_S / 2],
    ids=['one-step', '0.1s', 'sixth-period', 'quarter-period', 'half-period'],
)
def test_a_sine_received_late_has_the_rms_error_of_twice_the_sine_of_half_the_phase(delay_s):
    sent = 3.0 * np.sin(OMEGA * TIME_S)
    used = 3.0 * np.sin(OMEGA * (TIME_S - delay_s))
    expected = 2 * abs(math.sin(OMEGA * delay_s / 2))
    assert normalized_rms_error(sent, used) == pytest.approx(expected, rel=1e-9)


def test_a_perfect_estimate_has_no_coupling_error_and_an_unknown_one_none_at_all():
    sent = np.sin(OMEGA * TIME_S) + 0.3
    assert normalized_rms_error(sent, sent.copy()) == 0.0
    assert math.isnan(normalized_rms_error(sent, np.full_like(sent, np.nan)))
    assert math.isnan(normalized_rms_error(np.zeros(5), np.ones(5)))


def test_held_values_are_the_newest_sample_at_or_before_each_time_and_nan_before_the_first():
    times = np.array([10, 20, 30])
    values = np.array([1.0, 2.0, 3.0])
    out = held(np.array([5, 10, 15, 20, 29, 30, 99]), times, values)
    np.testing.assert_array_equal(out[1:], [1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    assert math.isnan(out[0])


def test_a_delayed_pulse_moves_energy_in_time_but_creates_none():
    t = np.arange(0.0, 100.0, 0.1)
    pulse = np.where((t > 20) & (t < 60), np.sin(np.pi * (t - 20) / 40) ** 2, 0.0) * 5e3
    late = np.interp(t - 0.5, t, pulse)
    assert energy_mismatch(t, pulse, t, late) == pytest.approx(0.0, abs=1e-12)
    assert energy_mismatch(t, pulse, t, 1.1 * pulse) == pytest.approx(0.1, rel=1e-12)
    # Site 2 sampled on its own grid: interpolated onto site 1's sample times.
    t2 = np.arange(0.05, 100.0, 0.1)
    assert energy_mismatch(t, pulse, t2, np.interp(t2, t, pulse)) == pytest.approx(0.0, abs=1e-3)
    assert math.isnan(energy_mismatch(t, pulse, np.array([200.0, 300.0]), np.ones(2)))


def _topic(
    name: str, stamp_ns: np.ndarray, fields: dict[str, np.ndarray], log_ns: np.ndarray | None = None
) -> TopicData:
    return TopicData(name, 'test', stamp_ns, stamp_ns if log_ns is None else log_ns, fields)


@pytest.mark.parametrize('with_estimate', [True, False], ids=['estimate', 'held-in'])
def test_run_fidelity_pairs_each_sent_sample_with_what_the_receiver_used(with_estimate):
    """Every coupling field ``2 + sin``: a perfect estimate, or the samples arriving 0.1 s late.

    The late samples were sent 0.1 s before each sent sample (the sender ran before), so
    every sample has a received value; site 2 uses 2 % more source power plus 1 W.
    """
    delay_s = 0.1
    stamp = np.round(TIME_S * 1e9).astype(np.int64)
    sent_before = stamp - np.int64(round(delay_s * 1e9))
    topics = {}
    for k, sig in enumerate(COUPLING_SIGNALS):
        wave = 2.0 + np.sin(OMEGA * TIME_S + k)
        topics.setdefault(sig.topic_out, _topic(sig.topic_out, stamp, {})).fields[sig.name] = wave
        late = 2.0 + np.sin(OMEGA * (TIME_S - delay_s) + k)
        topics.setdefault(sig.topic_in, _topic(sig.topic_in, sent_before, {}, stamp)).fields[
            sig.name
        ] = late
        if with_estimate:
            topics.setdefault(sig.topic_estimate, _topic(sig.topic_estimate, stamp, {})).fields[
                sig.name
            ] = wave
    source = next(s for s in COUPLING_SIGNALS if s.name == 'source_power')
    wave = topics[source.topic_out].fields['source_power']
    topics['/site2/motor/state'] = _topic(
        '/site2/motor/state', stamp, {'supply_power': 1.02 * wave + 1.0}
    )
    row = run_fidelity('r', '100 ms', 'none', topics)
    # RMS of the error 2 |sin(w d / 2)| sqrt(1/2), of the sent signal sqrt(2^2 + 1/2)
    expected = 0.0 if with_estimate else 2 * abs(math.sin(OMEGA * delay_s / 2)) / 3.0
    for sig in COUPLING_SIGNALS:
        assert row.nrms[sig.name] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert row.used[sig.name] == (USED_ESTIMATE if with_estimate else USED_INCOMING)
    e1 = np.trapezoid(wave, TIME_S)
    assert row.energy_mismatch == pytest.approx((0.02 * e1 + TIME_S[-1]) / e1, rel=1e-9)


def _rows(values: dict[str, float]) -> list[FidelityRow]:
    names = [s.name for s in COUPLING_SIGNALS]
    return [
        FidelityRow(rid, '', '', dict.fromkeys(names, v), dict.fromkeys(names, 'estimate'), -v / 10)
        for rid, v in values.items()
    ]


def _p_n(values: dict[str, float]) -> list[IndicatorRow]:
    return [IndicatorRow(rid, '', '', 'battery_power', 1.0, v, '') for rid, v in values.items()]


def test_rank_correlation_uses_the_compensated_runs_and_normalises_by_the_plain_run():
    """Two delays: the absolute figure ranks the runs by delay, the relative one by p_n."""
    figure = {
        'a_none': 0.2,
        'a1': 0.1,
        'a2': 0.3,
        'a3': 0.25,
        'b_none': 1.0,
        'b1': 0.6,
        'b2': 1.4,
        'b3': 1.2,
    }
    p_n = {
        'a1': 0.5,
        'a2': 1.5,
        'a3': 1.25,
        'b1': 0.6,
        'b2': 1.4,
        'b3': 1.2,
        'a_none': 1.0,
        'b_none': 1.0,
    }
    plain = {rid: rid[0] + '_none' for rid in figure}
    out = {
        (c.figure, c.variant): c
        for c in rank_correlations(_rows(figure), _p_n(p_n), plain)
        if c.signal == 'battery_power'
    }
    rel = out[('vehicle_speed', RELATIVE)]
    assert (rel.n, rel.rho) == (6, pytest.approx(1.0))
    absolute = out[('vehicle_speed', ABSOLUTE)]
    # by hand, runs a1 a2 a3 b1 b2 b3: figure ranks 1 3 2 4 6 5, p_n ranks 1 6 4 2 5 3
    assert absolute.rho == pytest.approx(1 - 6 * (0 + 9 + 4 + 4 + 1 + 4) / (6 * 35))
    # |eps_E| = figure / 10 ranks like the figure
    assert out[(ENERGY_MISMATCH, ABSOLUTE)].rho == pytest.approx(absolute.rho)
    few = rank_correlations(
        _rows({'a_none': 0.2, 'a1': 0.1, 'a2': 0.3}),
        _p_n({'a1': 0.5, 'a2': 1.5}),
        {'a1': 'a_none', 'a2': 'a_none'},
    )
    assert all(c.n == 2 and math.isnan(c.rho) for c in few if c.signal == 'battery_power')
    assert all(c.n == 0 for c in few if c.signal != 'battery_power')  # no p_n of those


@pytest.mark.parametrize(
    ('x', 'y', 'p'),
    [
        ([1, 2, 3, 4], [10, 20, 30, 40], 2 / 24),
        ([1, 2, 3, 4, 5], [5, 4, 3, 2, 1], 2 / 120),
        (list(range(9)), [0, 1, 2, 3, 4, 5, 6, 8, 7], 2 * 9 / math.factorial(9)),
    ],
    ids=['four-in-order', 'five-reversed', 'nine-one-swap'],
)
def test_the_p_value_of_few_runs_is_the_share_of_pairings_at_least_as_extreme(x, y, p):
    """Nine runs one swap from order: the identity and the 8 single swaps, either sign."""
    assert spearman(x, y)[2] == pytest.approx(p, rel=1e-12)


def test_the_exact_p_value_with_ties_is_scipys_permutation_test():
    x, y = [1, 2, 3, 4, 5, 6], [2, 1, 4, 4, 6, 5]
    ref = stats.permutation_test(
        (x,), lambda a: stats.spearmanr(a, y).statistic, permutation_type='pairings'
    )
    n, rho, p = spearman(x, y)
    assert (n, rho) == (6, pytest.approx(stats.spearmanr(x, y).statistic))
    assert p == pytest.approx(ref.pvalue, rel=1e-12)


@pytest.fixture(scope='module')
def engine_rows(results):
    return {s.run_id: read_fidelity(s) for s in load_run_specs(results)}


def test_the_engine_bags_give_coupling_errors_that_grow_with_the_delay(engine_rows):
    """Uncompensated runs: no delay leaves only the loop's one-step latency; 400 ms > 250 ms."""
    for sig in ('source_power', 'vehicle_speed', 'power_request'):
        assert engine_rows['d0_none'].nrms[sig] < 0.01
        assert engine_rows['d250_none'].nrms[sig] > 3 * engine_rows['d0_none'].nrms[sig]
        assert engine_rows['d400_none'].nrms[sig] > engine_rows['d250_none'].nrms[sig]
    assert all(set(r.used.values()) == {USED_ESTIMATE} for r in engine_rows.values())
    assert all(abs(r.energy_mismatch) < 0.05 for r in engine_rows.values())


def test_without_estimates_the_held_received_samples_stand_in(
    results, bag_tools, tmp_path, engine_rows
):
    """At 400 ms, four recording periods, the held samples lag by the delay; the receiver's
    zero-order hold by one step more (the loop's latency), so the errors of the slowly
    varying speed stand as 0.40 s to 0.41 s."""
    spec = next(s for s in load_run_specs(results) if s.run_id == 'd400_none')
    drop = [s.topic_estimate for s in COUPLING_SIGNALS]
    bag = bag_tools.copy_bag(spec.bag, tmp_path / 'no_estimates', drop=drop)
    row = read_fidelity(dataclasses.replace(spec, bag=bag))
    assert set(row.used.values()) == {USED_INCOMING}
    ratio = row.nrms['vehicle_speed'] / engine_rows['d400_none'].nrms['vehicle_speed']
    assert ratio == pytest.approx(0.40 / 0.41, rel=0.02)

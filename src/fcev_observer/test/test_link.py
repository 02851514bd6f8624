# SPDX-License-Identifier: Apache-2.0
"""Link model: delay shift, jitter statistics, loss, order, trace replay, both faces."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

from fcev_observer.errors import ParameterError, TraceError
from fcev_observer.link import (
    BLOCK_SIZE,
    LOST_NS,
    Channel,
    LinkConfig,
    delivery_order,
    newest_usable,
    usable_step,
)
from fcev_observer.trace import load_trace, parse_trace

DT_NS = 10_000_000  # 10 ms
N_STAT = 100_000


def _link(**kw):
    return Channel(LinkConfig.from_dict(kw))


@pytest.mark.parametrize('delay_s', [0.0, 0.25, 0.4, 0.5])
def test_constant_delay_shifts_signal_by_exactly_d(delay_s):
    n = 4000
    rng = np.random.default_rng(7)
    x = rng.standard_normal(n)
    arrival = _link(model='constant', delay_s=delay_s).schedule(n, DT_NS)
    stamps = np.arange(n) * DT_NS
    assert_array_equal(arrival - stamps, round(delay_s * 1e9))
    # signal as it appears on .../coupling/in at time t_k: newest sample with a_j <= t_k
    idx_in = newest_usable(arrival, n + 1, DT_NS)[1:]
    received = np.where(idx_in >= 0, x[np.maximum(idx_in, 0)], 0.0)
    lags = np.arange(0, 100)
    xc = [np.dot(received[lag:], x[: n - lag]) for lag in lags]
    d_steps = round(delay_s / 0.01)
    assert lags[int(np.argmax(xc))] == d_steps
    # what the site uses at step k (exchange rule a_j <= t_{k-1}): one more step
    idx_use = newest_usable(arrival, n, DT_NS)
    k = np.arange(d_steps + 1, n)
    assert_array_equal(idx_use[k], k - 1 - d_steps)
    assert np.all(idx_use[: d_steps + 1] == -1)


@pytest.mark.parametrize(
    ('jitter', 'mean_s', 'std_s'),
    [
        ({'distribution': 'normal', 'std_s': 0.02}, 0.25, 0.02),
        ({'distribution': 'uniform', 'low_s': -0.05, 'high_s': 0.05}, 0.25, 0.1 / np.sqrt(12)),
        ({'distribution': 'uniform', 'std_s': 0.03}, 0.25, 0.03),
        ({'distribution': 'shifted_gamma', 'shape': 2.0, 'scale_s': 0.01}, 0.27, np.sqrt(2) * 0.01),
        ({'distribution': 'shifted_gamma', 'shape': 4.0, 'std_s': 0.02}, 0.25 + 4 * 0.01, 0.02),
    ],
    ids=['normal', 'uniform_bounds', 'uniform_std', 'gamma_scale', 'gamma_std'],
)
def test_jitter_mean_and_std(jitter, mean_s, std_s):
    ch = _link(model='jitter', delay_s=0.25, jitter=jitter, seed=11)
    d = ch.delays_ns(N_STAT) * 1e-9
    assert_allclose(d.mean(), mean_s, rtol=0.03)
    assert_allclose(d.std(), std_s, rtol=0.03)
    assert ch.config.nominal_delay_s() == pytest.approx(mean_s)


def test_jitter_never_below_zero():
    d = _link(
        model='jitter', delay_s=0.01, jitter={'distribution': 'normal', 'std_s': 0.02}
    ).delays_ns(N_STAT)
    assert d.min() == 0
    assert np.mean(d == 0) == pytest.approx(stats.norm.cdf(-0.5), abs=0.01)


@pytest.mark.parametrize('rate', [0.01, 0.05, 0.2])
def test_bernoulli_loss_inside_binomial_interval(rate):
    arrival = _link(
        model='constant', delay_s=0.25, loss={'model': 'bernoulli', 'rate': rate}, seed=3
    ).schedule(N_STAT, DT_NS)
    lost = int(np.sum(arrival == LOST_NS))
    lo, hi = stats.binom.ppf([0.005, 0.995], N_STAT, rate)
    assert lo <= lost <= hi


def _runs(mask):
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_gilbert_elliott_burst_length_and_rate():
    p_gb, p_bg = 0.01, 0.25
    ch = _link(
        model='constant',
        delay_s=0.4,
        seed=5,
        loss={'model': 'gilbert_elliott', 'p_good_to_bad': p_gb, 'p_bad_to_good': p_bg},
    )
    lost = ch.schedule(4 * N_STAT, DT_NS) == LOST_NS
    runs = _runs(lost)
    mean_burst = 1.0 / p_bg
    se = np.sqrt(1 - p_bg) / p_bg / np.sqrt(runs.size)
    assert abs(runs.mean() - mean_burst) < 3 * se
    assert_allclose(lost.mean(), ch.config.loss.mean_loss_rate, rtol=0.1)
    # bursts are longer than for Bernoulli loss of the same rate (mean 1/(1-rate))
    assert runs.mean() > 3.0


def test_order_kept_unless_reordering():
    jitter = {'distribution': 'normal', 'std_s': 0.05}
    kept = _link(
        model='jitter', delay_s=0.3, jitter=jitter, seed=2, loss={'model': 'bernoulli', 'rate': 0.1}
    ).schedule(20_000, DT_NS)
    ok = kept != LOST_NS
    assert np.all(np.diff(kept[ok]) >= 0)
    free = _link(
        model='jitter',
        delay_s=0.3,
        jitter=jitter,
        seed=2,
        reorder=True,
        loss={'model': 'bernoulli', 'rate': 0.1},
    ).schedule(20_000, DT_NS)
    assert np.any(np.diff(free[free != LOST_NS]) < 0)
    # same draws: order keeping only ever delays a sample, to the previous arrival
    assert np.all(kept[ok] >= free[ok])
    held = kept[ok] > free[ok]
    assert_array_equal(kept[ok][1:][held[1:]], kept[ok][:-1][held[1:]])
    assert_array_equal(delivery_order(kept), np.flatnonzero(ok))


def test_trace_replays_delays_exactly(tmp_path):
    delays_ms = np.array([250.0, 262.5, 301.25, 249.0, 255.5, 400.0])
    f = tmp_path / 'oneway.csv'
    f.write_text(
        '# measured\ntime_s,delay_ms\n' + '\n'.join(f'{i},{d}' for i, d in enumerate(delays_ms))
    )
    ch = _link(
        model='trace', trace={'file': str(f), 'format': 'one_way', 'unit': 'ms'}, reorder=True
    )
    n = 3 * delays_ms.size + 2
    arrival = ch.schedule(n, DT_NS)
    expected = np.rint(np.resize(delays_ms, n) * 1e6).astype(np.int64)
    assert_array_equal(arrival - np.arange(n) * DT_NS, expected)
    rtt = tmp_path / 'rtt.txt'
    rtt.write_text('\n'.join(str(2 * d / 1000) for d in delays_ms))
    ch = _link(model='trace', trace={'file': str(rtt), 'format': 'rtt'}, reorder=True)
    assert_array_equal(ch.schedule(6, DT_NS) - np.arange(6) * DT_NS, expected[:6])
    hold = _link(
        model='trace',
        trace={'file': str(f), 'format': 'one_way', 'unit': 'ms', 'loop': False},
        reorder=True,
    )
    assert_array_equal(hold.schedule(8, DT_NS)[6:] - np.arange(6, 8) * DT_NS, [400_000_000] * 2)


PING = """PING example.org (93.184.216.34) 56(84) bytes of data.
64 bytes from 93.184.216.34: icmp_seq=1 ttl=56 time=501 ms
64 bytes from 93.184.216.34: icmp_seq=2 ttl=56 time=498.4 ms
Request timeout for icmp_seq 3
64 bytes from 93.184.216.34: icmp_seq=4 ttl=56 time=512.25 ms

--- example.org ping statistics ---
4 packets transmitted, 3 received, 25% packet loss, time 3004ms
rtt min/avg/max/mdev = 498.400/503.883/512.250/5.900 ms
"""


def test_ping_output_is_rtt_halved(tmp_path):
    f = tmp_path / 'ping.txt'
    f.write_text(PING)
    assert_array_equal(load_trace(f, 'ping'), [250_500_000, 249_200_000, 256_125_000])
    ch = _link(model='trace', trace={'file': str(f), 'format': 'ping'})
    assert ch.config.nominal_delay_s() == pytest.approx((501 + 498.4 + 512.25) / 2 / 3 / 1000)


def test_trace_errors_name_the_file(tmp_path):
    with pytest.raises(TraceError, match='missing.txt'):
        load_trace(tmp_path / 'missing.txt', 'one_way')
    with pytest.raises(TraceError, match='no delay values'):
        parse_trace('PING x\n', 'ping', source='empty.txt')
    with pytest.raises(TraceError, match='line 3'):
        parse_trace('0.2\n0.3\nabc\n', 'one_way')
    with pytest.raises(TraceError, match='negative'):
        parse_trace('0.2\n-0.3\n', 'one_way')


CONFIGS = {
    'constant': {'model': 'constant', 'delay_s': 0.25},
    'normal_ge': {
        'model': 'jitter',
        'delay_s': 0.4,
        'jitter': {'distribution': 'normal', 'std_s': 0.03},
        'loss': {'model': 'gilbert_elliott', 'p_good_to_bad': 0.02, 'p_bad_to_good': 0.3},
        'seed': 9,
    },
    'gamma_bernoulli': {
        'model': 'jitter',
        'delay_s': 0.3,
        'jitter': {'distribution': 'shifted_gamma', 'shape': 1.5, 'scale_s': 0.02},
        'loss': {'model': 'bernoulli', 'rate': 0.05},
        'seed': 4,
    },
    'uniform_reorder': {
        'model': 'jitter',
        'delay_s': 0.5,
        'jitter': {'distribution': 'uniform', 'std_s': 0.04},
        'reorder': True,
        'seed': 21,
    },
}


@pytest.mark.parametrize('name', list(CONFIGS))
def test_event_face_equals_grid_face(name):
    n = 2 * BLOCK_SIZE + 123  # crosses block boundaries
    t0 = 5_000_000_000
    grid = Channel(LinkConfig.from_dict(CONFIGS[name])).schedule(n, DT_NS, t0)
    ch = Channel(LinkConfig.from_dict(CONFIGS[name]))
    event = np.array([LOST_NS if (a := ch.send(t0 + j * DT_NS)) is None else a for j in range(n)])
    assert_array_equal(event, grid)
    # the grid face in chunks continues the same streams
    ch2 = Channel(LinkConfig.from_dict(CONFIGS[name]))
    chunks = np.concatenate(
        [ch2.schedule(1000, DT_NS, t0), ch2.schedule(n - 1000, DT_NS, t0 + 1000 * DT_NS)]
    )
    assert_array_equal(chunks, grid)
    ch2.reset()
    assert_array_equal(ch2.schedule(n, DT_NS, t0), grid)
    # a different seed gives different delays (except constant)
    other = dict(CONFIGS[name], seed=CONFIGS[name].get('seed', 1) + 1)
    if name != 'constant':
        assert np.any(Channel(LinkConfig.from_dict(other)).schedule(n, DT_NS, t0) != grid)


def test_usable_step_exchange_rule():
    arrival = np.array([0, 5, 10, 11, LOST_NS, 30], dtype=np.int64)
    # usable at step k iff a_j <= (k-1)*10
    assert_array_equal(usable_step(arrival, 10), [1, 2, 2, 3, np.iinfo(np.int64).max, 4])
    assert_array_equal(newest_usable(arrival, 6, 10), [-1, 0, 2, 3, 5, 5])


@pytest.mark.parametrize(
    ('config', 'key'),
    [
        ({'model': 'fast'}, 'link.model'),
        ({'delay_s': -0.1}, 'link.delay_s'),
        ({'delay': 0.1}, 'link.delay'),
        ({'model': 'jitter', 'delay_s': 0.2}, 'link.jitter'),
        (
            {'model': 'jitter', 'jitter': {'distribution': 'normal', 'std_s': -1}},
            'link.jitter.std_s',
        ),
        ({'model': 'jitter', 'jitter': {'distribution': 'cauchy'}}, 'link.jitter.distribution'),
        (
            {'model': 'jitter', 'jitter': {'distribution': 'shifted_gamma', 'shape': 0}},
            'link.jitter.shape',
        ),
        ({'loss': {'model': 'bernoulli', 'rate': 1.5}}, 'link.loss.rate'),
        (
            {'loss': {'model': 'gilbert_elliott', 'p_good_to_bad': 0.1, 'p_bad_to_good': 0}},
            'link.loss.p_bad_to_good',
        ),
        ({'seed': -1}, 'link.seed'),
        ({'reorder': 'yes'}, 'link.reorder'),
        ({'model': 'trace', 'trace': {'file': 'x', 'format': 'pcap'}}, 'link.trace.format'),
    ],
)
def test_config_errors_name_key_and_range(config, key):
    with pytest.raises(ParameterError) as info:
        LinkConfig.from_dict(config)
    assert str(info.value).startswith(key + ' = ')
    assert 'must be' in str(info.value)

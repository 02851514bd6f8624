# SPDX-License-Identifier: Apache-2.0
"""Wall-clock run with a 250 ms relay: every sample arrives, in order, none early, ~250 ms.

site1, site2, delay_relay (0.25 s constant both ways) and one observer per site run on
the wall clock for 20 s, as on real rigs (``relay_delay.py``); a probe measures the
one-way delay ``arrival (its wall clock) - header.stamp`` of every relayed sample.
The assertions hold on a loaded 2-core machine: nothing is lost from the first sample
on and the samples arrive in order (the relay's statistics agree); none arrives before
its 250 ms are up (the relay starts a publish at most 2 ms early, by its running
duration); the median delay is within 5 ms of 250 ms; and no delay exceeds 1.25 s.

The timing error's distribution is a benchmark, not a pass/fail figure: the tail depends
on what else the machine runs (on this 2-core machine with nothing else running, the
p99 of |delay - 250 ms| is 1.5-2.1 ms at the middleware and 2.4-3.5 ms in the probe's
callback; under load 5-8 ms, and 20-57 ms were seen). ``bench/paced_delay.py`` prints
p50/p90/p99/max; this test prints the same figures (``pytest -s``).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.realtime(28)

_spec = importlib.util.spec_from_file_location(
    'relay_delay', Path(__file__).with_name('relay_delay.py')
)
relay = sys.modules.setdefault('relay_delay', importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(relay)  # registered first: its dataclass looks its module up

MEASURE_S = 20.0
STEP_NS = 10_000_000
EARLY_S = 0.002  # the relay starts a publish at most this early (its lead cap)
MEDIAN_S = 0.005  # |median delay - 0.25 s|
LATEST_S = 1.0  # delay - 0.25 s, any sample once the link is up


@pytest.fixture(scope='module')
def relayed(tmp_path_factory, ros_env_factory):
    tmp_path = tmp_path_factory.mktemp('paced_delay')
    directions, cpu = relay.run_relay(tmp_path, ros_env_factory(tmp_path / 'ros_log'), MEASURE_S)
    lines = []
    for d in directions.values():
        error = np.abs(d.delay_s[~d.startup] - relay.DELAY_S) * 1e3
        p50, p90, p99 = np.percentile(error, [50, 90, 99])
        lines.append(
            f'{d.topic}: n={error.size} |delay - {relay.DELAY_S:g} s| p50={p50:.3f} '
            f'p90={p90:.3f} p99={p99:.3f} max={error.max():.3f} ms'
        )
    print('\n' + '\n'.join(lines) + f'\nCPU of one core: {cpu}')
    return directions


@pytest.mark.parametrize('topic', list(relay.IN_TOPICS))
def test_every_sample_arrives_once_and_in_order(relayed, topic):
    d = relayed[topic]
    assert d.seq.size > MEASURE_S * 100 * 0.9
    np.testing.assert_array_equal(np.diff(d.seq), 1, err_msg=f'{topic}: seq not contiguous')
    np.testing.assert_array_equal(np.diff(d.stamp), STEP_NS, err_msg=f'{topic}: stamps off grid')
    assert np.all(np.diff(d.arrival) >= 0)
    last = d.statistics
    assert (last['lost'], last['invalid'], last['gaps'], last['late']) == (0, 0, 0, 0), last
    assert last['delivered'] == last['received'] == d.seq.size, (last, d.seq.size)


@pytest.mark.parametrize('topic', list(relay.IN_TOPICS))
def test_no_sample_is_early_and_the_median_delay_is_250ms(relayed, topic):
    d = relayed[topic]
    delay_s = d.delay_s
    assert delay_s.min() >= relay.DELAY_S - EARLY_S, delay_s.min()
    window = ~d.startup
    assert (d.stamp[window][-1] - d.stamp[window][0]) * 1e-9 >= MEASURE_S - 1.0
    assert abs(np.median(delay_s[window]) - relay.DELAY_S) <= MEDIAN_S
    assert np.median(d.middleware_delay_s[window]) <= np.median(delay_s[window])
    assert delay_s[window].max() <= relay.DELAY_S + LATEST_S

# SPDX-License-Identifier: Apache-2.0
"""One ``/diagnostics`` for both engines: the offline engine reports what the live nodes report.

The same situation (a 400 ms link that loses 5 % of the samples; no compensation, the
sliding observer with a stable gain and with an unstable one) is reported twice:

* by the offline engine (:func:`fcev_bringup.engine.bags.diagnostic_statuses`, from the
  link schedule and the compensator status its loop records);
* the way the live nodes count it: the delay relay's counters of the samples it relays
  (the link's event face, :meth:`fcev_observer.link.Channel.send`, delivered at step
  boundaries as in lock-step mode) and the observer node's compensators
  (:class:`fcev_observer.compensators.Compensator`, through
  :func:`fcev_common.diagnostics.observer_counts`) fed the arrived samples step by step.

Both go through the builders of :mod:`fcev_common.diagnostics`; the statuses must have the
same name, level, message and keys, and the same values where both count the same thing.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from fcev_bringup.engine import simulate
from fcev_bringup.engine.bags import diagnostic_statuses
from fcev_bringup.experiment import parse_experiment
from fcev_common.codec import encode_diagnostic_array
from fcev_common.contract import DIRECTIONS
from fcev_common.diagnostics import (
    ERROR,
    LINK_KEYS,
    OBSERVER_KEYS,
    OK,
    WARN,
    LinkCounts,
    link_status,
    observer_counts,
    observer_status,
    to_message,
)
from fcev_common.typestore import fcev_typestore
from fcev_observer.compensators import make_compensator
from fcev_observer.link import Channel, delivery_order
from fcev_observer.link_statistics import link_statistics

pytestmark = pytest.mark.realtime(15)

DOC = {
    'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 597.0},
    'step_s': 0.01,
    'diagnostics_period_s': 1.0,
    'link': {'model': 'constant', 'delay_s': 0.4, 'loss': {'model': 'bernoulli', 'rate': 0.05}},
    'compensation': [
        {'compensator': 'none'},
        {'compensator': 'sliding', 'lambda': 1.0},
        {'compensator': 'sliding', 'lambda': 5.0, 'allow_unstable': True},  # 5 * 0.4 > pi/2
    ],
    'reference': False,  # the lossy runs only
}
UNSTABLE = 'd400_sliding_l5'


@pytest.fixture(scope='module')
def situation():
    """The offline engine's result and statuses, and the report steps."""
    experiment = parse_experiment(DOC)
    result = simulate(experiment)
    n_diag = result.status.shape[1]
    t_diag = np.arange(n_diag, dtype=np.int64) * (result.diag_every * result.dt_ns)
    offline = {}
    for b, run in enumerate(result.runs):
        stats = [
            link_statistics(arrival, result.dt_ns, t_diag)
            for arrival in (result.arrival12[b], result.arrival21[b])
        ]
        offline[run.id] = diagnostic_statuses(run, stats, result.status[b])
    return result, offline, [i * result.diag_every for i in range(n_diag)]


def _relay(run, direction: str, n_steps: int, dt_ns: int, report_steps) -> list[LinkCounts]:
    """The delay relay's counts of one direction at the report steps (lock-step delivery)."""
    channel = Channel(run.links[direction])
    pending: list[tuple[int, int, int]] = []
    received = delivered = lost = late = 0
    newest = -1
    delays: list[float] = []
    out = []
    for k in range(n_steps):
        t = k * dt_ns
        received += 1  # the sender's sample of step k
        arrival = channel.send(t)
        if arrival is None:
            lost += 1
        else:
            heapq.heappush(pending, (arrival, k, t))
        while pending and pending[0][0] <= t:  # delivered in the first step at or after arrival
            _, _, stamp = heapq.heappop(pending)
            late += stamp < newest
            newest = max(newest, stamp)
            delivered += 1
            delays.append((t - stamp) * 1e-9)
        if k in report_steps:
            d = np.asarray(delays)
            nan = math.nan
            out.append(
                LinkCounts(
                    received,
                    delivered,
                    lost,
                    0,
                    0,
                    late,
                    d[-1] if d.size else nan,
                    d.mean() if d.size else nan,
                    float(np.percentile(d, 99)) if d.size else nan,
                )
            )
    return out


def _observer(run, d: int, result, b: int, report_steps) -> list:
    """The observer node's counts at the receiving site of direction ``d``."""
    direction = DIRECTIONS[d]
    comps = [
        make_compensator(run.compensator.observer_config(f'{direction.receiver}.{f}'), result.dt_s)
        for f in direction.fields
    ]
    arrival = (result.arrival12, result.arrival21)[d][b]
    values = (result.coupling12, result.coupling21)[d][b]
    order = delivery_order(arrival)
    dt_ns = result.dt_ns
    q, last_seq, gaps = 0, -1, 0
    out = []
    for k in range(max(report_steps) + 1):
        t = k * dt_ns
        while q < order.size and arrival[order[q]] <= t:
            j = int(order[q])
            if last_seq >= 0 and j > last_seq + 1:  # the observer node's gap count
                gaps += j - last_seq - 1
            last_seq = max(last_seq, j)
            for c, comp in enumerate(comps):
                comp.receive(values[j, c], j * dt_ns, int(arrival[j]))
            q += 1
        for comp in comps:
            comp.estimate(t + dt_ns)
        if k in report_steps:
            out.append(observer_counts([c.status() for c in comps], direction.fields, gaps))
    return out


def _run(result, run_id):
    b = result.index(run_id)
    return b, result.runs[b]


@pytest.mark.parametrize('run_id', ['d400_none', 'd400_sliding_l1', UNSTABLE])
def test_link_statuses_of_both_engines_agree(situation, run_id):
    result, offline, report_steps = situation
    b, run = _run(result, run_id)
    levels = []
    for d, direction in enumerate(DIRECTIONS):
        live = _relay(run, direction.name, result.n_steps, result.dt_ns, report_steps)
        previous = None
        for i, counts in enumerate(live):
            relay = link_status(direction.name, counts, previous)
            previous = counts
            engine = offline[run_id][i][d]
            assert (engine.name, engine.level, engine.message) == (
                relay.name,
                relay.level,
                relay.message,
            ), f'{direction.name} at report {i}'
            assert [k for k, _ in engine.values] == [k for k, _ in relay.values] == list(LINK_KEYS)
            # gaps: the relay counts them at its input (from the sender), the engine at the
            # receiver; every other value is the same count
            same = [k for k in LINK_KEYS if k != 'gaps']
            assert [engine.value(k) for k in same] == [relay.value(k) for k in same]
            levels.append(engine.level)
    assert WARN in levels and OK in levels  # the losses were reported, and the quiet periods


@pytest.mark.parametrize('run_id', ['d400_none', 'd400_sliding_l1', UNSTABLE])
def test_observer_statuses_of_both_engines_agree(situation, run_id):
    result, offline, report_steps = situation
    b, run = _run(result, run_id)
    for d, direction in enumerate(DIRECTIONS):
        live = _observer(run, d, result, b, report_steps)
        for i, counts in enumerate(live[1:], start=1):  # from the first report with samples
            node = observer_status(direction.receiver, counts)
            engine = offline[run_id][i][2 + d]
            assert engine == node, f'{direction.receiver} at report {i}'
            assert [k for k, _ in engine.values] == list(OBSERVER_KEYS)


def test_an_unstable_gain_is_an_error_and_a_stable_one_is_not(situation):
    _, offline, _ = situation
    last = {run_id: statuses[-1][2:] for run_id, statuses in offline.items()}
    assert [s.level for s in last[UNSTABLE]] == [ERROR, ERROR]
    assert all(s.value('stable') == 'false' for s in last[UNSTABLE])
    assert float(last[UNSTABLE][0].value('gain_delay_product')) == pytest.approx(2.0, rel=1e-3)
    assert ERROR not in [s.level for s in last['d400_sliding_l1']]
    assert [s.name for s in last['d400_sliding_l1']] == [
        'fcev/observer/site2',
        'fcev/observer/site1',
    ]


def test_the_engines_diagnostic_payloads_are_rosbags_bytes(situation):
    """The engine writes /diagnostics with the codec's encoder: the bytes rosbags writes."""
    ts = fcev_typestore()
    types = ts.types
    status_t = types['diagnostic_msgs/msg/DiagnosticStatus']
    kv_t = types['diagnostic_msgs/msg/KeyValue']
    _, offline, _ = situation
    rows = [row for statuses in offline.values() for row in statuses]
    for i, row in enumerate(rows):
        stamp_ns = i * 1_000_000_007  # nanoseconds not a multiple of a second
        msg = types['diagnostic_msgs/msg/DiagnosticArray'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](
                    sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
                ),
                frame_id='',
            ),
            status=[to_message(st, status_t, kv_t) for st in row],
        )
        expected = bytes(ts.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))
        assert encode_diagnostic_array(stamp_ns, row) == expected, i

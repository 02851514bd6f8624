# SPDX-License-Identifier: Apache-2.0
"""Stepping protocol: the step grid, overrun counting, and lock-step release of inputs.

A :class:`~fcev_common.lockstep.Stepper` runs in a node of the test's own. In paced mode
the node clock follows ``/clock`` (``use_sim_time``): step 0 is the clock's first tick
and wake-ups fall on chosen times; in lock-step mode the test plays the clock and an
upstream node: it publishes ``/clock``, the upstream's step reports and its messages in
any order, and checks which messages each step is given.
"""

from __future__ import annotations

import pytest
from builtin_interfaces.msg import Time

from fcev_common import qos
from fcev_common.lockstep import StepInput, Stepper, ns_to_time, step_topic, time_to_ns
from fcev_msgs.msg import Site1Coupling, StepDone

MS = 1_000_000
S = 1_000_000_000
DT = 10 * MS
TOPIC = '/site2/coupling/in'
UPSTREAM = '/relay'


@pytest.mark.parametrize(
    't_ns',
    [0, 1, 999_999_999, 1_000_000_000, 1_234_567_890_123],
    ids=['zero', 'one_ns', 'below_1s', 'one_s', 'large'],
)
def test_time_conversion_round_trips_to_the_nanosecond(t_ns):
    stamp = ns_to_time(t_ns)
    assert 0 <= stamp.nanosec < S and stamp.sec == t_ns // S
    assert time_to_ns(stamp) == t_ns
    assert time_to_ns(Time(sec=2, nanosec=5)) == 2 * S + 5


def test_step_input_releases_up_to_a_total_count_in_arrival_order():
    item = StepInput(TOPIC, (UPSTREAM,), lag=1)
    for i in range(5):
        item.push(i)
    assert item.release(2) == [0, 1]
    assert item.release(2) == []  # the count is a running total
    assert item.release(4) == [2, 3]
    assert item.release(None) == [4]  # paced: whatever has arrived
    assert (item.received, item.released) == (5, 5)


class _Steps:
    """Records the steps a stepper runs: (k, t_ns, seq of the released samples).

    With ``publish`` set, every step publishes one sample of its own.
    """

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, list[int]]] = []
        self.publish = None

    def __call__(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        self.rows.append((k, t_ns, [m.seq for m in released.get(TOPIC, [])]))
        if self.publish is not None:
            self.publish(_sample(k))


def test_paced_steps_lie_on_the_grid_and_a_late_wake_up_runs_the_due_steps_as_overruns(graph):
    node = graph.node('paced', sim_time=True)
    steps = _Steps()
    stepper = Stepper(node, step_period_ns=DT, lockstep=False, step=steps)
    t0 = 100 * S + 3 * MS
    graph.clock(t0, wait_for=node)
    stepper.ready()  # no start time: step 0 at the first tick
    graph.spin_until(lambda: steps.rows, what='step 0')
    assert stepper.start_time_ns == t0 and steps.rows == [(0, t0, [])]
    graph.clock(t0 + DT)  # on time
    graph.spin_until(lambda: len(steps.rows) == 2, what='step 1')
    assert (stepper.overruns, stepper.max_lateness_ns) == (0, 0)
    graph.clock(t0 + 6 * DT)  # the node wakes 50 ms late
    graph.spin_until(lambda: len(steps.rows) == 7, what='steps 2-6')
    assert [row[:2] for row in steps.rows] == [(k, t0 + k * DT) for k in range(7)]
    # steps 2..6 ran at t0 + 60 ms: late by 40, 30, 20, 10 and 0 ms; more than one
    # period late are 2, 3 and 4
    assert (stepper.overruns, stepper.max_lateness_ns) == (3, 4 * DT)
    assert stepper.next_step == 7


def test_paced_start_time_in_the_past_is_refused(graph):
    node = graph.node('late_start', sim_time=True)
    graph.clock(50 * S, wait_for=node)
    stepper = Stepper(node, step_period_ns=DT, lockstep=False, step=_Steps(), start_time_ns=49 * S)
    with pytest.raises(ValueError, match=r'start_time_s = 49\.000: the start time has passed'):
        stepper.ready()


def _report(step: int, count: int) -> StepDone:
    return StepDone(node=UPSTREAM, step=step, topics=[TOPIC], counts=[count])


def _sample(seq: int) -> Site1Coupling:
    msg = Site1Coupling(seq=seq)
    msg.header.stamp = ns_to_time(seq * DT)
    return msg


def _lockstep_site2(graph) -> tuple[object, _Steps, Stepper]:
    """A lock-step node ``site2`` whose input ``TOPIC`` comes from ``UPSTREAM`` with lag 1."""
    node = graph.node('site2')
    steps = _Steps()
    stepper = Stepper(node, step_period_ns=DT, lockstep=True, step=steps)
    stepper.add_input(TOPIC, UPSTREAM, lag=1)
    node.create_subscription(
        Site1Coupling, TOPIC, lambda m: stepper.receive(TOPIC, m), qos.COUPLING
    )
    return node, steps, stepper


def test_lockstep_step_k_gets_exactly_what_upstream_published_in_step_k_minus_lag(graph):
    """Step k waits for the upstream's report of step k-1 and for the messages it counts."""
    node, steps, stepper = _lockstep_site2(graph)
    steps.publish = stepper.counted(
        node.create_publisher(Site1Coupling, '/site2/coupling/out', qos.COUPLING)
    )
    reports: list[StepDone] = []
    graph.feeder.create_subscription(StepDone, step_topic('/site2'), reports.append, qos.STEP)
    stepper.ready()
    graph.spin_until(lambda: reports, what='READY report')
    assert reports[0].step == StepDone.READY

    graph.clock(0)  # step 0: nothing can be due before it
    graph.spin_until(lambda: len(steps.rows) == 1, what='step 0')
    # step 1: the clock and two samples, but no report of upstream step 0 yet: it waits
    graph.publish(TOPIC, _sample(0))
    graph.publish(TOPIC, _sample(1))
    graph.clock(DT)
    graph.spin_for(0.2)
    assert len(steps.rows) == 1
    graph.publish(step_topic(UPSTREAM), _report(0, 2), qos.STEP)
    graph.spin_until(lambda: len(steps.rows) == 2, what='step 1')
    # step 2: the report counts 3 before the third sample has arrived: it waits for it
    graph.publish(step_topic(UPSTREAM), _report(1, 3), qos.STEP)
    graph.clock(2 * DT)
    graph.spin_for(0.2)
    assert len(steps.rows) == 2
    graph.publish(TOPIC, _sample(2))
    graph.spin_until(lambda: len(steps.rows) == 3, what='step 2')
    # step 3: samples of upstream step 3 come early; they are kept for step 4
    for seq in (3, 4, 5):
        graph.publish(TOPIC, _sample(seq))
    graph.publish(step_topic(UPSTREAM), _report(2, 5), qos.STEP)
    graph.clock(3 * DT)
    graph.spin_until(lambda: len(steps.rows) == 4, what='step 3')
    graph.publish(step_topic(UPSTREAM), _report(3, 6), qos.STEP)
    graph.clock(4 * DT)
    graph.spin_until(lambda: len(steps.rows) == 5, what='step 4')

    assert steps.rows == [
        (0, 0, []),
        (1, DT, [0, 1]),
        (2, 2 * DT, [2]),
        (3, 3 * DT, [3, 4]),
        (4, 4 * DT, [5]),
    ]
    graph.spin_until(lambda: len(reports) == 6, what='reports of steps 0-4')
    done = [(r.step, list(r.topics), list(r.counts)) for r in reports[1:]]
    # each report counts the messages published up to the end of its step
    assert done == [(k, ['/site2/coupling/out'], [k + 1]) for k in range(5)]


def test_a_clock_horizon_runs_every_step_up_to_it_and_each_still_waits_for_its_inputs(graph):
    """``/clock`` at t_4 right after step 0 makes steps 1-4 due at once; each runs only when
    the upstream's report of the step before and the samples it counts are there, and gets
    exactly the samples of the one-step-at-a-time run above."""
    _, steps, stepper = _lockstep_site2(graph)
    stepper.ready()
    graph.clock(0)
    graph.spin_until(lambda: len(steps.rows) == 1, what='step 0')
    graph.clock(4 * DT)  # the horizon: steps 1-4 are due
    graph.spin_for(0.2)
    assert len(steps.rows) == 1  # no report of upstream step 0: step 1 waits
    graph.publish(TOPIC, _sample(0))
    graph.publish(TOPIC, _sample(1))
    graph.publish(step_topic(UPSTREAM), _report(0, 2), qos.STEP)
    graph.publish(step_topic(UPSTREAM), _report(1, 3), qos.STEP)
    graph.spin_until(lambda: len(steps.rows) == 2, what='step 1')
    graph.spin_for(0.2)
    assert len(steps.rows) == 2  # step 2 waits for the third sample its report counts
    for seq in (2, 3, 4, 5):
        graph.publish(TOPIC, _sample(seq))
    graph.publish(step_topic(UPSTREAM), _report(2, 5), qos.STEP)
    graph.publish(step_topic(UPSTREAM), _report(3, 6), qos.STEP)
    graph.spin_until(lambda: len(steps.rows) == 5, what='steps 2-4')
    graph.spin_for(0.2)
    assert steps.rows == [
        (0, 0, []),
        (1, DT, [0, 1]),
        (2, 2 * DT, [2]),
        (3, 3 * DT, [3, 4]),
        (4, 4 * DT, [5]),
    ]  # and nothing beyond the horizon
    assert stepper.next_step == 5


def test_a_report_period_reports_every_nth_step_and_the_last_step_due(graph):
    """With ``report_period_steps`` 3 and no inputs, a horizon of t_7 runs steps 0-7 and
    reports 2 and 5 (k + 1 a multiple of 3) and 7 (the last step due); a horizon of t_8
    then runs step 8, which is the last due: reported too."""
    node = graph.node('recorder')
    steps = _Steps()
    stepper = Stepper(node, step_period_ns=DT, lockstep=True, step=steps, report_period_steps=3)
    reports: list[int] = []
    graph.feeder.create_subscription(
        StepDone, step_topic('/recorder'), lambda m: reports.append(m.step), qos.STEP
    )
    stepper.ready()
    graph.spin_until(lambda: reports, what='READY report')
    graph.clock(0)
    graph.spin_until(lambda: len(reports) == 2, what='report of step 0')
    graph.clock(7 * DT)
    graph.spin_until(lambda: len(steps.rows) == 8 and len(reports) == 5, what='steps 1-7')
    graph.clock(8 * DT)
    graph.spin_until(lambda: len(steps.rows) == 9 and len(reports) == 6, what='step 8')
    graph.spin_for(0.2)
    assert reports == [StepDone.READY, 0, 2, 5, 7, 8]


@pytest.mark.parametrize('period', [0, -3], ids=['zero', 'negative'])
def test_a_report_period_below_one_is_refused(graph, period):
    with pytest.raises(ValueError, match=rf'report_period_steps = {period}: must be >= 1'):
        Stepper(
            graph.node('bad'),
            step_period_ns=DT,
            lockstep=True,
            step=_Steps(),
            report_period_steps=period,
        )

# SPDX-License-Identifier: Apache-2.0
"""Hostile input cannot move the site 2, observer and relay nodes (issue 14, "Forged
samples", "Huge values"; docs/design.md, "Hostile input on the coupling topics").

The findings of issue 14, repeated against the nodes' own callbacks: each node class is
built and configured in this process, on a DDS domain of its own and on simulated time
that does not run (nothing is spun), and fed coupling messages directly. The receivers
are the shared :class:`fcev_common.coupling.CouplingReceiver`, with the physical ranges
of the receiving site (:func:`fcev_common.link_health.coupling_ranges`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from fcev_common.coupling import ANY_VALUE, CouplingReceiver
from fcev_common.lockstep import ns_to_time
from fcev_common.managed import ManagedNode
from fcev_msgs.msg import Site1Coupling
from fcev_observer.observer_node import ObserverNode
from fcev_observer.relay_node import DIRECTIONS, DelayRelayNode
from fcev_site2.params import load_site2_params
from fcev_site2.site import NO2, site2_step
from fcev_site2.site2_node import Site2Node

MS = 1_000_000
HOUR = 3600 * 1000 * MS
DT = 10 * MS
DELAY = 250 * MS
SUCCESS = TransitionCallbackReturn.SUCCESS
DIRECTION = 'site1_to_site2'
TOPIC_IN = DIRECTIONS[DIRECTION][1]  # the relay's input of site 1's samples
#: Keyword of each field of site 1's sample in :func:`_sample`.
KEYWORD = {'torque_demand': 'torque', 'source_power': 'power'}
#: Physically absurd but finite values of the signals site 2 receives (field, value).
ABSURD = [
    pytest.param('torque_demand', 1e6, id='torque demand 1e6 N m'),
    pytest.param('source_power', 1e9, id='source power 1e9 W'),
]


def _sample(seq: int, stamp_ns: int, torque: float = 100.0, power: float = 2e4, status=0):
    msg = Site1Coupling(seq=seq, torque_demand=torque, source_power=power, status=status)
    msg.header.stamp = ns_to_time(stamp_ns)
    return msg


def _genuine(seq: int) -> Site1Coupling:
    """Genuine sample ``seq`` of site 1 (stamped ``seq * DT``), a smooth signal."""
    return _sample(seq, seq * DT, 100.0 + 5.0 * math.sin(0.1 * seq), 2e4 + 100.0 * seq)


@pytest.fixture(scope='module')
def default_context(ros_env_factory, tmp_path_factory):
    """The default rclpy context on a domain of its own, with the nodes' parameters:
    paced, on simulated time (the site node takes no context of its own)."""
    env = ros_env_factory(tmp_path_factory.mktemp('ros_log'))
    args = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'lockstep:=false']
    rclpy.init(args=args, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        yield
    finally:
        rclpy.try_shutdown()


@pytest.fixture
def context(ros_env_factory, tmp_path):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env_factory(tmp_path / 'ros_log')['ROS_DOMAIN_ID']))
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


class _Observer(ObserverNode):
    """The observer node in a context of the test's own (ObserverNode takes none)."""

    def __init__(self, context, name: str = 'observer', **params) -> None:
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        ManagedNode.__init__(self, name, context=context, parameter_overrides=overrides)


class _Relay(DelayRelayNode):
    """The delay relay in a context of the test's own, lock-step, no delay."""

    def __init__(self, context) -> None:
        overrides = [Parameter('use_sim_time', value=True), Parameter('lockstep', value=True)]
        ManagedNode.__init__(self, 'delay_relay', context=context, parameter_overrides=overrides)
        self._thread = None


@pytest.fixture
def observer(context):
    node = _Observer(
        context,
        use_sim_time=True,
        lockstep=False,
        site='site2',
        **{'compensator.type': 'sliding', 'compensator.lambda': 0.5},
    )
    try:
        assert node.trigger_configure() == SUCCESS
        yield node
    finally:
        node.destroy_node()


@pytest.fixture
def relay(context):
    node = _Relay(context)
    try:
        assert node.trigger_configure() == SUCCESS
        assert node.trigger_activate() == SUCCESS
        yield node
    finally:
        node.destroy_node()


@pytest.fixture(scope='module')
def site2(default_context):
    node = Site2Node()
    try:
        assert node.trigger_configure() == SUCCESS
        yield node
    finally:
        node.destroy_node()


def _feed_observer(node: ObserverNode, msgs) -> None:
    for msg in msgs:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        node._feed(msg, max(stamp, 0) % HOUR + DELAY)


def _estimates(node: ObserverNode, target_ns: int) -> list[float]:
    return [c.estimate(target_ns) for c in node.compensators]


def _relay_steps(node: DelayRelayNode, steps) -> dict[str, int]:
    """Step the relay through ``(t_ns, samples)``; the counters of site 1's direction."""
    for k, (t_ns, msgs) in enumerate(steps):
        node._on_step(k, t_ns, {TOPIC_IN: list(msgs)})
    return node.counts()[DIRECTION]


# ------------------------------------------------------------------ site 2 node
@pytest.mark.parametrize(('field', 'value'), ABSURD)
def test_a_physically_absurd_sample_is_dropped_by_the_site_2_node_and_the_site_does_not_move(
    site2, field, value
):
    """The site node's receiver holds site 2's physical ranges: a finite but absurd value
    is counted out of range and dropped, so the site steps on the genuine values, as with
    the sample absent; the receivers' former default range (+-1e9) would have taken it."""
    inp = site2.coupling_input
    rx = inp.input
    before = rx.out_of_range
    for seq in range(5):
        inp._on_input(_sample(seq, seq * DT, 100.0 + seq, 2e4))
    genuine = list(rx.values)
    absurd = _sample(5, 5 * DT, **{'torque': 100.0, 'power': 2e4, KEYWORD[field]: value})
    inp._on_input(absurd)
    assert rx.out_of_range == before + 1 and rx.dropped == 'out_of_range'
    assert rx.values == genuine
    unranged = CouplingReceiver('unranged', rx.fields, (ANY_VALUE,) * 2)
    assert unranged.accept(absurd, 5 * DT)  # the former default range takes it

    params = load_site2_params()
    kernel = params.kernel()

    def stepped(values) -> np.ndarray:
        state, out = params.initial_state(1), np.zeros((1, NO2))
        for _ in range(50):
            site2_step(kernel, state, np.array(values[:1]), np.array(values[1:]), 0.01, out)
        return state

    assert np.array_equal(stepped(rx.values), stepped(genuine))
    assert not np.array_equal(stepped(unranged.values), stepped(genuine))


# ------------------------------------------------------------------ observer node
def test_a_forged_seq_of_1e19_does_not_switch_the_observers_gap_counting_off(observer):
    forged = _sample(10**19, 20 * DT)
    _feed_observer(observer, [*map(_genuine, range(20)), forged])
    _feed_observer(observer, [_genuine(k) for k in range(20, 40) if k != 30])
    assert observer.gaps == 1  # seq 30
    assert observer.receiver.seq_jumps == 1
    assert [c.status()['samples'] for c in observer.compensators] == [39, 39]


def test_a_sample_stamped_an_hour_ahead_does_not_lock_the_observer(observer):
    """Neither the newest sample it holds (published while inactive), nor the coupling
    status it forwards, nor the compensators follow a sample stamped one hour ahead."""
    _feed_observer(observer, map(_genuine, range(10)))
    forged = _sample(10, 10 * DT + HOUR, 999.0, 9e5, status=Site1Coupling.STATUS_ESTOP)
    observer._feed(forged, 10 * DT + DELAY)
    _feed_observer(observer, map(_genuine, range(10, 30)))
    last = _genuine(29)
    assert observer.receiver.values == [last.torque_demand, last.source_power]
    assert observer.receiver.sender_status == Site1Coupling.STATUS_RUNNING
    assert observer.receiver.ahead == 1 and observer.gaps == 0
    assert [c.status()['samples'] for c in observer.compensators] == [30, 30]


@pytest.mark.parametrize(('field', 'value'), ABSURD)
def test_a_physically_absurd_sample_is_dropped_by_the_observer_and_its_estimate_does_not_move(
    context, field, value
):
    nodes = [
        _Observer(
            context,
            name,
            use_sim_time=True,
            lockstep=False,
            site='site2',
            **{'compensator.type': 'sliding', 'compensator.lambda': 0.5},
        )
        for name in ('observer', 'observer_without')
    ]
    try:
        for node in nodes:
            assert node.trigger_configure() == SUCCESS
        attacked, plain = nodes
        absurd = _genuine(20)
        setattr(absurd, field, value)
        i = attacked.receiver.fields.index(field)
        for k in range(40):
            if k != 20:
                _feed_observer(plain, [_genuine(k)])
            _feed_observer(attacked, [absurd if k == 20 else _genuine(k)])
            target = k * DT + DELAY + DT
            assert _estimates(attacked, target)[i] == _estimates(plain, target)[i], k
        assert attacked.receiver.out_of_range == 1 and plain.receiver.out_of_range == 0
        assert attacked.compensators[i].status()['out_of_range'] == 1
    finally:
        for node in nodes:
            node.destroy_node()


# ------------------------------------------------------------------ relay node
def test_a_forged_seq_of_1e19_does_not_switch_the_relays_gap_counting_off(relay):
    steps = [(k * DT, [_genuine(k)]) for k in range(20)]
    steps.append((20 * DT, [_sample(10**19, 20 * DT)]))
    steps += [(k * DT, [_genuine(k)] if k != 30 else []) for k in range(20, 40)]
    counts = _relay_steps(relay, steps)
    assert counts['gaps'] == 1  # seq 30
    assert (counts['received'], counts['delivered'], counts['invalid']) == (40, 39, 1)


def test_a_sample_stamped_an_hour_ahead_is_not_relayed_and_makes_no_later_sample_late(relay):
    steps = [(k * DT, [_genuine(k)]) for k in range(10)]
    steps.append((10 * DT, [_sample(10, 10 * DT + HOUR, 999.0)]))
    steps += [(k * DT, [_genuine(k)]) for k in range(10, 20)]
    steps.append((HOUR + 20 * DT, []))  # past the forged sample's arrival
    steps.append((HOUR + 21 * DT, [_sample(20, HOUR + 5 * DT)]))  # older than the forged one
    counts = _relay_steps(relay, steps)
    assert (counts['delivered'], counts['invalid'], counts['late']) == (21, 1, 0)

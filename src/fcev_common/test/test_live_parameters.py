# SPDX-License-Identifier: Apache-2.0
"""Run-time parameter changes: fixed parameters say so, dynamic ones are checked as at start.

:func:`fcev_common.parameters.check_change` and :func:`with_defaults` are pure;
:class:`fcev_common.parameters.LiveParameters` is exercised on a real node of the test's
own context, through the node's ``set_parameters`` (the same callbacks as the parameter
service): an accepted change is applied, logged and published on ``parameter_changes``, a
refused one changes nothing and returns the reason.
"""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter

from fcev_common import qos
from fcev_common.parameters import (
    DYNAMIC_NOTE,
    FIXED_NOTE,
    ConfigError,
    LiveParameters,
    Param,
    check_change,
    declare,
    model_params,
    with_defaults,
)

PARAMS = (
    Param('step_period_s', 0.01, 'Step period [s].', low=1e-4, high=1.0),
    Param('gain', 1.0, 'Gain [1/s].', low=0.0, high=10.0, dynamic=True),
    Param('mode', 'a', 'Mode [-].', choices=('a', 'b'), dynamic=True),
)
TABLE = {p.name: p for p in PARAMS}


@pytest.mark.parametrize(
    ('name', 'value', 'expected'),
    [
        ('gain', 2.5, 2.5),
        ('gain', 3, 3.0),
        ('mode', 'b', 'b'),
    ],
    ids=['float', 'integer-for-float', 'choice'],
)
def test_a_dynamic_parameter_takes_a_value_of_its_type_in_its_range(name, value, expected):
    checked = check_change(TABLE, name, value)
    assert checked == expected and type(checked) is type(expected)


@pytest.mark.parametrize(
    ('name', 'value', 'message'),
    [
        ('gain', 10.5, r'parameter gain = 10\.5: must be in \[0, 10\]'),
        ('gain', 'x', r"parameter gain = 'x': must be in \[0, 10\]"),
        ('gain', True, r'parameter gain = True: must be in \[0, 10\]'),
        ('mode', 'c', r"parameter mode = 'c': must be one of 'a', 'b'"),
        (
            'step_period_s',
            0.02,
            r'parameter step_period_s: fixed while the node runs \(read-only\)',
        ),
        (
            'use_sim_time',
            True,
            r'parameter use_sim_time: not a parameter of this node that may be '
            r'changed while it runs',
        ),
    ],
    ids=[
        'above-range',
        'string-for-float',
        'bool-for-float',
        'unknown-choice',
        'fixed',
        'not-declared-here',
    ],
)
def test_a_change_outside_what_is_allowed_is_refused_naming_parameter_and_range(
    name, value, message
):
    with pytest.raises(ConfigError, match=message):
        check_change(TABLE, name, value)


def test_descriptors_are_read_only_unless_dynamic_and_the_description_says_which():
    fixed, dynamic = PARAMS[0].descriptor(), PARAMS[1].descriptor()
    assert fixed.read_only and fixed.description.endswith(FIXED_NOTE)
    assert not dynamic.read_only and dynamic.description.endswith(DYNAMIC_NOTE)


def test_model_parameters_get_the_preset_values_in_their_own_types():
    rows = [
        ('mass_kg', 1600.0, 'kg', 'a number in (0, 1e4]', 'vehicle mass'),
        ('n_cells', 24, '-', 'an integer in [1, 1000]', 'cells'),
        ('cycle', 'wltc', '-', 'non-empty string', 'drive cycle'),
    ]
    declared = with_defaults(model_params(rows), {'mass_kg': 1750, 'n_cells': 30})
    assert [(p.default, p.value_type()) for p in declared] == [
        (1750.0, float),
        (30, int),
        (None, str),
    ]
    assert all(not p.dynamic for p in declared)
    assert type(declared[0].default) is float  # an integer preset value of a float stays float


class _Node:
    """A node with PARAMS and live changes; ``applied`` lists what reached ``apply``."""

    def __init__(self, graph, check=None) -> None:
        self.node = graph.node('live')
        self.values = declare(self.node, PARAMS)
        self.applied: list[dict] = []
        self.live = LiveParameters(self.node, PARAMS, self.values, self.applied.append, check)

    def set(self, **values):
        return self.node.set_parameters([Parameter(k, value=v) for k, v in values.items()])


def test_an_accepted_change_is_applied_published_and_held(graph):
    node = _Node(graph)
    events: list[ParameterEvent] = []
    graph.feeder.create_subscription(ParameterEvent, 'parameter_changes', events.append, qos.STATE)
    graph.spin_for(0.5)  # discovery
    [result] = node.set(gain=4)
    assert result.successful, result.reason
    assert node.applied == [{'gain': 4.0}]
    assert node.live.values['gain'] == 4.0
    assert node.node.get_parameter('gain').value == 4.0  # the integer became a float
    graph.spin_until(lambda: events, what='the parameter change on parameter_changes')
    [event] = events
    assert event.node == '/live'
    assert [(p.name, p.value.double_value) for p in event.changed_parameters] == [('gain', 4.0)]


@pytest.mark.parametrize(
    ('values', 'reason'),
    [
        ({'step_period_s': 0.02}, 'Trying to set a read-only parameter: step_period_s'),
        ({'gain': 11.0}, 'gain'),
        ({'mode': 'c'}, "parameter mode = 'c': must be one of 'a', 'b'"),
    ],
    ids=['read-only', 'out-of-range', 'unknown-choice'],
)
def test_a_refused_change_changes_nothing_and_gives_the_reason(graph, values, reason):
    node = _Node(graph)
    results = node.set(**values)
    assert not any(r.successful for r in results)
    assert all(reason in r.reason for r in results), [r.reason for r in results]
    assert node.applied == []
    assert node.live.values == {'gain': 1.0, 'mode': 'a'}


def test_the_node_check_sees_the_values_after_the_change_and_can_refuse_it(graph):
    seen = []

    def check(changes, values):
        seen.append((changes, values))
        if values['mode'] == 'b' and values['gain'] > 2.0:
            raise ConfigError('parameter gain: at most 2 in mode b')

    node = _Node(graph, check)
    [accepted] = node.set(mode='b')
    [refused] = node.set(gain=3.0)
    assert accepted.successful and not refused.successful
    assert refused.reason == 'parameter gain: at most 2 in mode b'
    assert seen[-1] == ({'gain': 3.0}, {'gain': 3.0, 'mode': 'b'})
    assert node.applied == [{'mode': 'b'}]
    assert node.node.get_parameter('gain').value == 1.0


def test_parameters_declared_after_the_live_changes_are_not_refused(graph):
    node = _Node(graph)
    value = node.node.declare_parameter('declared_later', 3).value
    assert value == 3

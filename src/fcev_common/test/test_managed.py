# SPDX-License-Identifier: Apache-2.0
"""Managed nodes: what configure builds, cleanup releases, and a failed configure reports.

A small :class:`~fcev_common.managed.ManagedNode` (one parameter, a publisher, a timer
and a parameter callback built in configure) is driven through its transitions in the
tests' own rclpy context; no other process.
"""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from std_msgs.msg import Bool

from fcev_common import qos
from fcev_common.managed import ManagedNode
from fcev_common.parameters import ConfigError, Param, declare

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
PARAMS = (Param('gain', 1.0, 'A gain [-].', low=0.0, high=10.0, dynamic=True),)


class Probe(ManagedNode):
    """Builds a publisher, a timer and an on-set parameter callback in configure."""

    def __init__(self, context, overrides=()) -> None:
        super().__init__('probe', context=context, parameter_overrides=list(overrides))
        self.calls: list[str] = []

    def configure(self) -> None:
        p = declare(self, PARAMS)
        if p['gain'] > 5.0:
            raise ConfigError(f'parameter gain = {p["gain"]}: too high for this probe')
        self.create_publisher(Bool, 'probe/out', qos.STATE)
        self.create_timer(1.0, lambda: None)
        self.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, parameters):
        self.calls.append(parameters[0].name)
        return SetParametersResult(successful=True)

    def release(self) -> None:
        self.calls.append('release')


def _counts(node) -> tuple[int, int]:
    return len(list(node.publishers)), len(list(node.timers))


@pytest.fixture
def context(graph):
    return graph.ctx


def test_cleanup_destroys_what_configure_built_and_a_second_configure_builds_it_again(context):
    node = Probe(context)
    try:
        before = _counts(node)
        assert node.trigger_configure() == SUCCESS
        assert _counts(node) == (before[0] + 1, before[1] + 1)
        assert node.trigger_activate() == SUCCESS and node.active and node.started
        assert node.trigger_deactivate() == SUCCESS and not node.active and node.started
        assert node.trigger_cleanup() == SUCCESS
        assert _counts(node) == before and node.calls == ['release'] and not node.started
        assert node.trigger_configure() == SUCCESS  # parameters declared once, read again
        node.set_parameters([Parameter('gain', value=2.0)])
        assert node.calls == ['release', 'gain']  # one callback: the first one was removed
        assert node.trigger_shutdown() == SUCCESS and node.finalized
        assert _counts(node) == before
    finally:
        node.destroy_node()


def test_a_failed_configure_keeps_the_node_unconfigured_with_the_reason(context):
    node = Probe(context, [Parameter('gain', value=7.0)])
    try:
        before = _counts(node)
        assert node.trigger_configure() == FAILURE
        assert node.transition_error == 'parameter gain = 7.0: too high for this probe'
        assert node.state == 'unconfigured'
        assert _counts(node) == before
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ('gain', 'error'),
    [
        (7.0, 'parameter gain = 7.0: too high for this probe'),
        (11.0, 'parameter gain = 11.0: must be in [0, 10]'),
    ],
    ids=['node_check', 'declared_range'],
)
def test_autostart_raises_the_configure_error_for_the_entry_point(context, gain, error):
    node = Probe(context, [Parameter('gain', value=gain)])
    try:
        with pytest.raises(ConfigError) as info:
            node.autostart()
        assert str(info.value).startswith(error)
    finally:
        node.destroy_node()


def test_autostart_false_leaves_the_node_unconfigured(context):
    node = Probe(context, [Parameter('autostart', value=False)])
    try:
        node.autostart()
        assert node.state == 'unconfigured'
        assert node.trigger_configure() == SUCCESS
    finally:
        node.destroy_node()

# SPDX-License-Identifier: Apache-2.0
"""A site node's side of the rig seam: parameters, command publisher, measurement input.

One :class:`RigInput` per component a site runs as a rig (docs/design.md, "Rig seam"):
it publishes the component's command, subscribes to its measurement (QoS overrides
allowed: a bench's driver may publish best effort), passes the measurements released to
each step through a :class:`fcev_common.rig_seam.MeasurementGate` into an array the
site's kernel reads, logs when the rig goes down or comes back and gives its
``/diagnostics`` status. In lock-step the measurement of the rig's step ``k-1`` (node
``rig.<component>.upstream``) is used at step ``k``: a bench answers the previous command.
In paced mode each step first takes the measurements queued on the subscription
(:func:`fcev_common.coupling.take_queued`): a site behind its clock would otherwise get
one measurement per executor wake-up and work through a backlog of ever older ones, drop
them as stale and declare the rig down (docs/design.md, "Step hand-off in paced mode").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos_overriding_options import QoSOverridingOptions

from fcev_common import qos
from fcev_common.contract import relative
from fcev_common.coupling import take_queued
from fcev_common.diagnostics import to_message
from fcev_common.lockstep import time_to_ns
from fcev_common.parameters import ConfigError, Param
from fcev_common.rig_seam import COMPONENTS, SOURCES, MeasurementGate, RigComponent

__all__ = ['RigInput', 'rig_parameters']


def rig_parameters(*components: str) -> tuple[Param, ...]:
    """The site node parameters of the components that may be rigs: ``<component>.source``
    and the lock-step upstream ``rig.<component>.upstream`` of each, and the site's
    ``rig.timeout_s`` and ``rig.max_age_s`` (one pair for all its rigs)."""
    sources, upstreams = [], []
    for name in components:
        c = COMPONENTS[name]
        sources.append(
            Param(
                f'{c.name}.source',
                'model',
                f'The {c.title}: the in-process model, or a rig process (a bench, or '
                f'fcev_rig) on {c.command_topic} and {c.state_topic} [-].',
                choices=SOURCES,
            )
        )
        upstreams.append(
            Param(
                f'rig.{c.name}.upstream',
                'rig',
                f'Lock-step: node of the {c.title} rig; relative to the node namespace '
                'unless it starts with / [-].',
            )
        )
    return (
        *sources,
        Param(
            'rig.timeout_s',
            0.5,
            'Rig: safe state after this long without a valid measurement [s].',
            low=1e-3,
            high=3600.0,
        ),
        Param('rig.max_age_s', 0.05, 'Rig: oldest usable measurement [s].', low=1e-4, high=60.0),
        *upstreams,
    )


class RigInput:
    """Command out, measurements in, for one rig component of a site node.

    Parameters
    ----------
    node : SiteNode
        The site node (its stepper is built).
    component : RigComponent
        The component.
    p : dict
        The node's declared parameters (``rig.*``, ``rig.<component>.upstream``).
    command_type, state_type : type
        Message classes of the command and the measurement.
    values : callable
        Measurement message -> its values in the order of ``component.fields``.

    Attributes
    ----------
    gate : MeasurementGate
        Checks, counts and holds the measurements.
    measured : numpy.ndarray
        What the site's kernel uses at this step, ``(1, len(component.fields))``.
    """

    def __init__(
        self,
        node: Any,
        component: RigComponent,
        p: dict,
        command_type: type,
        state_type: type,
        values: Callable[[Any], Sequence[float]],
    ) -> None:
        try:
            self.gate = MeasurementGate(
                component, round(p['rig.max_age_s'] * 1e9), round(p['rig.timeout_s'] * 1e9)
            )
        except ValueError as err:
            raise ConfigError(f'parameter {err}') from None
        self.component = component
        self.measured = np.zeros((1, len(component.fields)))
        self._node = node
        self._values = values
        self.publish_command = node.stepper.counted(
            node.create_publisher(command_type, relative(component.command_topic), qos.STATE)
        )
        topic = relative(component.state_topic)
        self._topic = topic
        upstream = p[f'rig.{component.name}.upstream']
        node.stepper.add_input(topic, upstream, 1)  # answers the previous command
        self._sub = node.create_subscription(
            state_type,
            topic,
            lambda msg: node.stepper.receive(topic, msg),
            qos.STATE,
            # a bench's driver may publish best effort: qos_overrides.<topic>.subscription.*
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )
        self._paced = not node.stepper.lockstep

    def step(self, t_ns: int, released: dict[str, list]) -> bool:
        """Take the measurements released to the step at ``t_ns``; False while the rig is
        down."""
        gate = self.gate
        messages = list(released.get(self._topic, ()))
        if self._paced:  # what has arrived, not one message per executor wake-up
            take_queued(self._sub, messages.append, self._sub.qos_profile.depth)
        samples = [(time_to_ns(m.header.stamp), self._values(m)) for m in messages]
        changed = gate.step(t_ns, samples)
        self.measured[0] = gate.values
        if changed:
            name = self.component.title
            if gate.down:
                self._node.get_logger().error(f'{name} rig down: no valid measurement')
            else:
                self._node.get_logger().info(f'{name} rig up again')
        return not gate.down

    def status(self) -> DiagnosticStatus:
        """The rig's ``/diagnostics`` status."""
        return to_message(self.gate.status(self.component.site), DiagnosticStatus, KeyValue)

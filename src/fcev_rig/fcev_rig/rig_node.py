# SPDX-License-Identifier: Apache-2.0
"""Rig emulator: one powertrain component as a bench process on its own clock.

The node plays the component the way a real bench appears on the network
(docs/design.md, "Rig seam"): it subscribes only to the component's command topic and
publishes only its measurement topic, every step of its own clock, with its own
parameters (:class:`fcev_rig.model.RigParams`: actuator lag and rate limit, sensor noise
and quantisation, the bench's stack). For ``component:=fuel_cell``: commands on
``/site1/fuel_cell/command`` (``fcev_msgs/FuelCellCommand``), measurements on
``/site1/fuel_cell/state`` (``fcev_msgs/FuelCellState``), both relative to the node
namespace. The newest command received is held; before the first one the rig idles.

In lock-step mode (``lockstep:=true``) the rig's step ``k`` takes the command the site
published in its step ``k`` (``command_upstream``, lag 0) and reports its steps like
every stepping node, so a lock-step run is reproducible.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions

from fcev_common import qos
from fcev_common.contract import relative
from fcev_common.entry import run_nodes
from fcev_common.lockstep import Stepper, ns_to_time
from fcev_common.parameters import ConfigError, Param, declare, model_params, with_defaults
from fcev_common.rig_seam import COMPONENTS
from fcev_msgs.msg import FuelCellCommand, FuelCellState
from fcev_rig.errors import FcevRigError
from fcev_rig.model import RigParams, Sensor, rig_step
from fcev_site1.errors import FcevSite1Error

__all__ = ['RigNode', 'main']

NODE_PARAMETERS = (
    Param('component', 'fuel_cell', 'Component this rig plays [-].', choices=tuple(COMPONENTS)),
    Param('step_period_s', 0.01, 'Step period of the rig [s].', low=1e-4, high=1.0),
    Param('lockstep', False, 'Step with the lock-step clock [-].'),
    Param(
        'command_upstream',
        'site1',
        'Lock-step: node that publishes the commands; relative to the node namespace '
        'unless it starts with / [-].',
    ),
)
MODEL_PARAMETERS = model_params(RigParams.parameter_rows())
PARAMETERS = NODE_PARAMETERS + MODEL_PARAMETERS


class RigNode(Node):
    """Steps the rig model and publishes its measurements."""

    def __init__(self) -> None:
        super().__init__('rig')
        p = declare(self, NODE_PARAMETERS)
        defaults = RigParams().to_flat()
        p.update(declare(self, with_defaults(MODEL_PARAMETERS, defaults)))
        try:
            self.params = RigParams.from_flat({q.name: p[q.name] for q in MODEL_PARAMETERS})
        except (FcevRigError, FcevSite1Error) as err:
            raise ConfigError(str(err)) from None
        self.component = COMPONENTS[p['component']]
        self._dt = p['step_period_s']
        self._kernel = self.params.kernel()
        self._state = self.params.initial_state(1)
        self._out = np.zeros((1, len(self.component.fields)))
        fc = self.params.fuel_cell
        self._command = np.full(1, fc.min_power_w)
        self._power_command = fc.min_power_w
        self._command_seq = -1
        self._sensor = Sensor(self.params.sensor, fc.h2_lower_heating_value_j_per_kg)
        rig_step(self._kernel, self.params.initial_state(1), self._command, self._dt, self._out)
        self._stepper = Stepper(
            self, step_period_ns=round(self._dt * 1e9), lockstep=p['lockstep'], step=self._on_step
        )
        topic = relative(self.component.command_topic)
        self._stepper.add_input(topic, p['command_upstream'], 0)
        self._command_topic = topic
        self.create_subscription(
            FuelCellCommand,
            topic,
            lambda msg: self._stepper.receive(topic, msg),
            qos.STATE,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )
        self._pub = self._stepper.counted(
            self.create_publisher(FuelCellState, relative(self.component.state_topic), qos.STATE)
        )
        self._stepper.ready()

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        for msg in released.get(self._command_topic, ()):
            if msg.seq > self._command_seq or self._command_seq < 0:
                self._command_seq = msg.seq
                self._command[0] = msg.power_setpoint
                self._power_command = msg.power_command
        rig_step(self._kernel, self._state, self._command, self._dt, self._out)
        u, i, pw, mdot, h2, eff = self._sensor.measure(self._out[0])
        msg = FuelCellState(
            stack_voltage=u,
            current=i,
            power=pw,
            power_command=float(self._power_command),
            h2_mass_flow=mdot,
            h2_consumed=h2,
            efficiency=eff,
        )
        msg.header.stamp = ns_to_time(t_ns)
        self._pub(msg)


def main(argv=None) -> int:
    return run_nodes('rig', __doc__.split('\n\n')[0], PARAMETERS, lambda: [RigNode()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

# SPDX-License-Identifier: Apache-2.0
"""Rig emulator: one powertrain component as a bench process on its own clock.

The node plays the component the way a real bench appears on the network
(docs/design.md, "Rig seam"): it subscribes only to the component's command topic and
publishes only its measurement topic, every step of its own clock, with its own
parameters (:data:`fcev_rig.components.RIG_MODELS`: actuator lag and rate limit, sensor
noise and quantisation, the bench's component). Topics are relative to the node
namespace:

* ``component:=fuel_cell``: commands on ``/site1/fuel_cell/command``
  (``fcev_msgs/FuelCellCommand``), measurements on ``/site1/fuel_cell/state``
  (``fcev_msgs/FuelCellState``); parameters :class:`fcev_rig.model.RigParams`;
* ``component:=battery`` (a battery cycler): commands on ``/site1/battery/command``
  (``fcev_msgs/BatteryCommand``: power set-point), measurements on
  ``/site1/battery/state`` (``sensor_msgs/BatteryState``, current < 0 discharging);
  parameters :class:`fcev_rig.battery.BatteryRigParams`;
* ``component:=motor``: commands on ``/site2/motor/command`` (``fcev_msgs/MotorCommand``),
  measurements on ``/site2/motor/measurement`` (``fcev_msgs/MotorMeasurement``);
  parameters :class:`fcev_rig.motor.MotorRigParams` (the ``actuator`` and ``sensor``
  sections have the motor's names; ``--help`` lists the fuel cell's).
* ``component:=road_load`` (a chassis dynamometer): commands on
  ``/site2/road_load/command`` (``fcev_msgs/RoadLoadCommand``: wheel torque),
  measurements on ``/site2/road_load/measurement`` (``geometry_msgs/TwistStamped``,
  ``twist.linear.x`` the vehicle speed [m/s]); parameters
  :class:`fcev_rig.road_load.RoadLoadRigParams`.

The newest command received is held; before the first one the rig idles.

In lock-step mode (``lockstep:=true``) the rig's step ``k`` takes the command the site
published in its step ``k`` (``command_upstream``, lag 0) and reports its steps like
every stepping node, so a lock-step run is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import BatteryState

from fcev_common import qos
from fcev_common.contract import relative
from fcev_common.entry import run_nodes
from fcev_common.errors import FcevError
from fcev_common.lockstep import Stepper, ns_to_time
from fcev_common.parameters import ConfigError, Param, declare, model_params, with_defaults
from fcev_common.rig_seam import COMPONENTS
from fcev_msgs.msg import (
    BatteryCommand,
    FuelCellCommand,
    FuelCellState,
    MotorCommand,
    MotorMeasurement,
    RoadLoadCommand,
)
from fcev_rig.battery import battery_measurement_fields
from fcev_rig.components import RIG_MODELS

__all__ = ['RIG_IO', 'RigIO', 'RigNode', 'main']


class RigIO(NamedTuple):
    """How one component's rig speaks: message types and their conversions.

    Attributes
    ----------
    command_type, state_type : type
        Message classes of the command and the measurement.
    read_command : callable
        ``read_command(msg, command)``: the command message into the rig's command row
        ``command[0]`` (the kernel's command array, batch of one).
    measurement : callable
        ``measurement(params, measured, command_msg)``: the measurement message of the
        sensor's reading ``measured``; ``command_msg`` is the last command (None before
        the first).
    """

    command_type: type
    state_type: type
    read_command: Callable[[Any, np.ndarray], None]
    measurement: Callable[[Any, Any, Any], Any]


def _fuel_cell_command(msg: FuelCellCommand, command: np.ndarray) -> None:
    command[0] = msg.power_setpoint


def _fuel_cell_state(params: Any, measured: tuple, last: FuelCellCommand | None):
    u, i, pw, mdot, h2, eff = measured
    power_command = params.fuel_cell.min_power_w if last is None else last.power_command
    return FuelCellState(
        stack_voltage=u,
        current=i,
        power=pw,
        power_command=float(power_command),
        h2_mass_flow=mdot,
        h2_consumed=h2,
        efficiency=eff,
    )


def _battery_command(msg: BatteryCommand, command: np.ndarray) -> None:
    command[0] = msg.power_setpoint


def _battery_state(params: Any, measured: tuple, last: BatteryCommand | None):
    fields = battery_measurement_fields(params.battery, *measured)
    return BatteryState(
        present=True,
        location='site1',
        **{k: (int(v) if k.startswith('power_supply') else float(v)) for k, v in fields.items()},
    )


def _motor_command(msg: MotorCommand, command: np.ndarray) -> None:
    command[0, 0] = float(sum(msg.torque_setpoint))
    command[0, 1] = msg.speed_setpoint


def _motor_measurement(params: Any, measured: tuple, last: MotorCommand | None):
    torques, speeds, power = measured
    return MotorMeasurement(torque=torques, speed=speeds, electrical_power=power)


def _road_load_command(msg: RoadLoadCommand, command: np.ndarray) -> None:
    command[0] = msg.wheel_torque


def _road_load_measurement(params: Any, measured: tuple, last: RoadLoadCommand | None):
    msg = TwistStamped()
    msg.header.frame_id = 'base_link'  # the car's body frame: x forward
    msg.twist.linear.x = float(measured[0])
    return msg


#: The messages of every component, by component name.
RIG_IO: dict[str, RigIO] = {
    'fuel_cell': RigIO(FuelCellCommand, FuelCellState, _fuel_cell_command, _fuel_cell_state),
    'battery': RigIO(BatteryCommand, BatteryState, _battery_command, _battery_state),
    'motor': RigIO(MotorCommand, MotorMeasurement, _motor_command, _motor_measurement),
    'road_load': RigIO(RoadLoadCommand, TwistStamped, _road_load_command, _road_load_measurement),
}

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
#: The model parameters of each component's rig.
MODEL_PARAMETERS: dict[str, tuple[Param, ...]] = {
    name: model_params(model.params.parameter_rows()) for name, model in RIG_MODELS.items()
}


def _every_parameter() -> tuple[Param, ...]:
    """The node's and every component's parameters, once each: the fuel cell's, then the
    other components' own (a name two components share is listed with the first one's
    description)."""
    unique: dict[str, Param] = {}
    for rows in MODEL_PARAMETERS.values():
        for q in rows:
            unique.setdefault(q.name, q)
    return NODE_PARAMETERS + tuple(unique.values())


#: Every parameter, for ``--help``.
PARAMETERS = _every_parameter()


class RigNode(Node):
    """Steps the rig model and publishes its measurements."""

    def __init__(self) -> None:
        super().__init__('rig')
        p = declare(self, NODE_PARAMETERS)
        name = p['component']
        model, self._io = RIG_MODELS[name], RIG_IO[name]
        rows = MODEL_PARAMETERS[name]
        p.update(declare(self, with_defaults(rows, model.params().to_flat())))
        try:
            self.params = model.params.from_flat({q.name: p[q.name] for q in rows})
        except FcevError as err:
            raise ConfigError(str(err)) from None
        self.component = COMPONENTS[name]
        self._step_kernel = model.step
        self._dt = p['step_period_s']
        self._kernel = self.params.kernel()
        self._state = self.params.initial_state(1)
        self._out = np.zeros((1, len(self.component.fields)))
        self._command = self.params.initial_command(1)
        self._last_command = None
        self._command_seq = -1
        self._sensor = self.params.sensor_model()
        # load the compiled kernel now, not at the first step
        model.step(self._kernel, self.params.initial_state(1), self._command, self._dt, self._out)
        self._stepper = Stepper(
            self, step_period_ns=round(self._dt * 1e9), lockstep=p['lockstep'], step=self._on_step
        )
        topic = relative(self.component.command_topic)
        self._stepper.add_input(topic, p['command_upstream'], 0)
        self._command_topic = topic
        self.create_subscription(
            self._io.command_type,
            topic,
            lambda msg: self._stepper.receive(topic, msg),
            qos.STATE,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )
        self._pub = self._stepper.counted(
            self.create_publisher(
                self._io.state_type, relative(self.component.state_topic), qos.STATE
            )
        )
        self._stepper.ready()

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        for msg in released.get(self._command_topic, ()):
            if msg.seq > self._command_seq or self._command_seq < 0:
                self._command_seq = msg.seq
                self._io.read_command(msg, self._command)
                self._last_command = msg
        self._step_kernel(self._kernel, self._state, self._command, self._dt, self._out)
        measured = self._sensor.measure(self._out[0])
        msg = self._io.measurement(self.params, measured, self._last_command)
        msg.header.stamp = ns_to_time(t_ns)
        self._pub(msg)


def main(argv=None) -> int:
    return run_nodes('rig', __doc__.split('\n\n')[0], PARAMETERS, lambda: [RigNode()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

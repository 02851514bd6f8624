# SPDX-License-Identifier: Apache-2.0
"""Site 2 of the FCEV test: four in-wheel e-motors and the longitudinal vehicle.

One node steps :func:`fcev_site2.site.site2_step` (the kernel the offline engine runs)
once per step on the ROS clock. It consumes the torque demand and source power of
site 1 from ``input_topic``: ``/site2/coupling/in`` (the remote samples), or
``/site2/coupling/estimate`` to use the observer's reconstruction. It publishes
``/site2/coupling/out`` (vehicle speed, power request; stamp = sample time, seq = step
index), ``/site2/motor/state`` and ``/site2/vehicle/state`` every step. Invalid
(NaN/inf) and late coupling samples are dropped and counted, sequence gaps counted;
all of it is reported on ``/diagnostics``.

Link health (paced mode): when no sample of ``/site2/coupling/in`` has arrived for
``link.timeout_s``, the node reports ERROR on ``/diagnostics`` and enters the safe state
(:mod:`fcev_site2.safe_state`: brake to a stop at ``safe_state.deceleration_mps2``); it
follows the torque demand again once samples have flowed for ``link.resume_s``.

The same safe state holds while the e-stop of either site is engaged and while the node
is inactive (:mod:`fcev_common.estop`): the latched e-stop input is ``/site2/estop``
(std_msgs/Bool, true latches) and the services ``/site2/estop/engage`` and
``/site2/estop/reset`` (std_srvs/Trigger; reset refused while the link is down). Every
coupling sample carries the site's status (running, safe state, e-stop); a sample from
site 1 whose status is e-stop puts site 2 in its safe state. The node is managed
(:mod:`fcev_common.managed`): configure builds it, activate starts stepping,
deactivate enters the safe state; with ``autostart`` (default) it does both at start.

Topics are relative to the node namespace (``/a/site2/coupling/out`` under ``/a``).
``link.timeout_s``, ``link.resume_s`` and ``safe_state.deceleration_mps2`` may be changed
while the node runs (:class:`fcev_common.parameters.LiveParameters`; a new deceleration
applies at once); every other parameter is read-only, and the model parameters hold the
values in force (the preset's where the user set none).

Motors as a rig (``motor.source:=rig``, docs/design.md "Rig seam"): the node publishes
each motor's torque set-point and the shaft speed of its vehicle model on
``/site2/motor/command`` every step and takes the motors' torque, speed and electrical
power from the rig's measurements on ``/site2/motor/measurement`` through
:class:`fcev_common.rig_input.RigInput` (the newest not older than ``rig.max_age_s``;
non-finite, out-of-range, stale and incomplete ones, without one torque and speed per
motor, are counted and dropped); the vehicle is driven by the measured torque and the
power request is the measured electrical power. After ``rig.timeout_s`` without a valid
measurement the site is in its safe state as for a silent link, with ERROR in
``site2: rig motor`` on ``/diagnostics``.

The road load as a rig (``road_load.source:=rig``, a chassis dynamometer): the node
publishes the wheel torque of each step on ``/site2/road_load/command`` and takes the
vehicle speed from the measurements on ``/site2/road_load/measurement``
(``geometry_msgs/TwistStamped``, ``twist.linear.x``) the same way
(:func:`fcev_site2.site.site2_road_load_step`; ``site2: rig road_load``). With both rigs
the motors' speed set-point is the measured speed's.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import TwistStamped

from fcev_common.entry import run_nodes
from fcev_common.lockstep import ns_to_time
from fcev_common.node_parameters import safe_state_parameter, site_node_parameters
from fcev_common.parameters import ConfigError, declare, model_params, with_defaults
from fcev_common.rig_input import RigInput, rig_parameters
from fcev_common.rig_seam import COMPONENTS
from fcev_common.site_node import SiteNode
from fcev_msgs.msg import (
    MotorCommand,
    MotorMeasurement,
    MotorState,
    RoadLoadCommand,
    Site1Coupling,
    Site2Coupling,
    VehicleState,
)
from fcev_site2 import params as p2
from fcev_site2 import site as s2
from fcev_site2.errors import FcevSite2Error
from fcev_site2.safe_state import safe_torque_demand

__all__ = ['Site2Node', 'main', 'motor_values', 'road_load_values']

NODE_PARAMETERS = site_node_parameters(
    'site2',
    p2.PRESETS,
    safe_state=safe_state_parameter(
        'deceleration_mps2',
        2.0,
        'deceleration of the brake to a stop [m/s^2].',
        bounds=(0.1, 10.0),
    ),
) + rig_parameters('motor', 'road_load')
MODEL_PARAMETERS = model_params(p2.parameter_rows())
PARAMETERS = NODE_PARAMETERS + MODEL_PARAMETERS


class Site2Node(SiteNode):
    """Steps the site-2 kernel and publishes its coupling sample and states (managed)."""

    def __init__(self, **node_options: object) -> None:
        super().__init__('site2', 'brake to a stop', **node_options)

    def configure(self) -> None:
        """Read and check the parameters; build the model, the input and the publishers."""
        p = declare(self, NODE_PARAMETERS)
        try:
            # the model parameters are declared with the preset's values, so that a query
            # returns the value in force whether the user set it or not
            preset = p2.load_site2_params(preset=p['preset']).to_flat()
            p.update(declare(self, with_defaults(MODEL_PARAMETERS, preset)))
            self.params = p2.load_site2_params(
                preset=p['preset'], overrides={q.name: p[q.name] for q in MODEL_PARAMETERS}
            )
        except FcevSite2Error as err:
            raise ConfigError(str(err)) from None
        self._dt = p['step_period_s']
        self._kernel = self.params.kernel()
        self._state = self.params.initial_state(1)
        self._out = np.zeros((1, s2.NO2))
        self._rx_torque = np.zeros(1)
        self._rx_power = np.zeros(1)
        self._safe_torque_nm = safe_torque_demand(self._kernel, p['safe_state.deceleration_mps2'])
        self._measured = np.zeros((1, len(COMPONENTS['motor'].fields)))
        self._command = np.zeros((1, 2))  # total torque set-point [N*m], shaft speed [rad/s]
        self._speed_measured = np.zeros((1, len(COMPONENTS['road_load'].fields)))
        self._wheel_command = np.zeros(1)  # wheel torque [N*m]
        # load the compiled kernels now, not at the first step (a few hundred ms)
        state = self.params.initial_state(1)
        for motor_rig, road_load_rig in ((False, False), (True, False), (False, True)):
            self._kernel_step(state, motor_rig, road_load_rig)
        self._out[:] = 0.0
        self.wire(p, PARAMETERS, Site1Coupling, Site2Coupling, s2.SITE2_OUTPUTS)
        self._rig = self._road_load = None
        if p['motor.source'] == 'rig':
            n = self.params.motor.n_motors
            self._rig = RigInput(
                self,
                COMPONENTS['motor'],
                p,
                MotorCommand,
                MotorMeasurement,
                lambda m: motor_values(m, n),
            )
            self._measured = self._rig.measured
        if p['road_load.source'] == 'rig':
            self._road_load = RigInput(
                self, COMPONENTS['road_load'], p, RoadLoadCommand, TwistStamped, road_load_values
            )
            self._speed_measured = self._road_load.measured
        self._rigs = [r for r in (self._rig, self._road_load) if r is not None]
        self._pub_motor = self.state_filler(MotorState, 'motor')
        self._pub_vehicle = self.state_filler(VehicleState, 'vehicle')

    def _kernel_step(self, state: np.ndarray, rig: bool, road_load: bool = False) -> None:
        """Advance ``state`` by one step from the received inputs into ``self._out``: the
        motor model (:func:`fcev_site2.site.site2_step`) or, with ``rig``, the motor rig's
        measurement (:func:`fcev_site2.site.site2_rig_step`, the set-point into
        ``self._command``); with ``road_load`` the dynamometer's speed
        (:func:`fcev_site2.site.site2_road_load_step`, the wheel torque into
        ``self._wheel_command``)."""
        if road_load:
            s2.site2_road_load_step(
                self._kernel,
                state,
                self._rx_torque,
                self._rx_power,
                self._speed_measured,
                self._dt,
                self._out,
                self._wheel_command,
                rig,
                self._measured,
                self._command,
            )
        elif rig:
            s2.site2_rig_step(
                self._kernel,
                state,
                self._rx_torque,
                self._rx_power,
                self._measured,
                self._dt,
                self._out,
                self._command,
            )
        else:
            s2.site2_step(self._kernel, state, self._rx_torque, self._rx_power, self._dt, self._out)

    def step_rigs(self, t_ns: int, released: dict[str, list]) -> bool:
        up = [rig.step(t_ns, released) for rig in self._rigs]  # every gate, every step
        return all(up)

    def rig_statuses(self) -> list:
        return [rig.status() for rig in self._rigs]

    def apply_changes(self, changes: dict) -> None:
        """A new deceleration applies at once."""
        if 'safe_state.deceleration_mps2' in changes:
            self._safe_torque_nm = safe_torque_demand(
                self._kernel, changes['safe_state.deceleration_mps2']
            )

    def step_model(self, k: int, t_ns: int, values: list, safety_changed: bool) -> None:
        self._rx_torque[0], self._rx_power[0] = values
        if self.safety.supervisor.safe:
            self._rx_torque[0] = self._safe_torque_nm
        self._kernel_step(self._state, self._rig is not None, self._road_load is not None)
        y, stamp = self._out[0], ns_to_time(t_ns)
        if self._road_load is not None:
            command = RoadLoadCommand(seq=k, wheel_torque=float(self._wheel_command[0]))
            command.header.stamp = stamp
            self._road_load.publish_command(command)
        if self._rig is not None:
            # the motors are the rig's: each motor's share of the set-point, and the speed
            n = self.params.motor.n_motors
            command = MotorCommand(
                seq=k,
                torque_setpoint=[float(self._command[0, 0]) / n] * n,
                speed_setpoint=float(self._command[0, 1]),
            )
            command.header.stamp = stamp
            self._rig.publish_command(command)
        self.publish_sample(k, stamp, y)
        self._pub_motor(y, stamp)
        self._pub_vehicle(y, stamp)


def motor_values(msg: MotorMeasurement, n_motors: int) -> tuple[float, float, float]:
    """The gate's values of a motor measurement: total torque [N*m], mean speed [rad/s],
    electrical power [W]; NaN (dropped as non-finite) unless it has one torque and one
    speed for each of the site's ``n_motors`` motors."""
    if len(msg.torque) != n_motors or len(msg.speed) != n_motors:
        return (math.nan, math.nan, math.nan)
    return (float(sum(msg.torque)), float(sum(msg.speed)) / n_motors, msg.electrical_power)


def road_load_values(msg: TwistStamped) -> tuple[float]:
    """The gate's value of a dynamometer measurement: the vehicle speed [m/s], + forward
    (``twist.linear.x``)."""
    return (msg.twist.linear.x,)


def main(argv=None) -> int:
    return run_nodes('site2', __doc__.split('\n\n')[0], PARAMETERS, lambda: [Site2Node()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

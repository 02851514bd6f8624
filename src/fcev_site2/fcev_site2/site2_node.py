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
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from fcev_common import qos
from fcev_common.contract import DIAGNOSTICS_TOPIC, STATES, received_by, relative, sent_by
from fcev_common.coupling import SiteInput, site_input_parameters
from fcev_common.entry import run_nodes
from fcev_common.lockstep import Stepper, ns_to_time
from fcev_common.managed import AUTOSTART, ManagedNode
from fcev_common.parameters import (
    ConfigError,
    LiveParameters,
    Param,
    declare,
    model_params,
    with_defaults,
)
from fcev_common.site_safety import SiteSafety
from fcev_msgs.msg import MotorState, Site1Coupling, Site2Coupling, VehicleState
from fcev_site2 import params as p2
from fcev_site2 import site as s2
from fcev_site2.errors import FcevSite2Error
from fcev_site2.safe_state import safe_torque_demand

__all__ = ['Site2Node', 'main']

NODE_PARAMETERS = (
    AUTOSTART,
    Param(
        'preset',
        'default',
        'Model preset; parameters set below override it [-].',
        choices=tuple(p2.PRESETS),
    ),
    Param('step_period_s', 0.01, 'Step period [s].', low=1e-4, high=1.0),
    Param('lockstep', False, 'Step with the lock-step clock [-].'),
    Param(
        'input_upstream',
        'observer_site2',
        'Lock-step: node that publishes the coupling '
        'input this node consumes (the observer, or delay_relay without one); relative to '
        'the node namespace unless it starts with / [-].',
    ),
    Param(
        'coupling_reliability',
        'reliable',
        'QoS reliability of the coupling topics [-].',
        choices=('reliable', 'best_effort'),
    ),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics [s].', low=0.01, high=3600.0),
    *site_input_parameters('site2'),
    Param(
        'safe_state.deceleration_mps2',
        2.0,
        'Safe state: deceleration of the brake to a stop [m/s^2].',
        low=0.1,
        high=10.0,
        dynamic=True,
    ),
)
MODEL_PARAMETERS = model_params(p2.parameter_rows())
PARAMETERS = NODE_PARAMETERS + MODEL_PARAMETERS


class Site2Node(ManagedNode):
    """Steps the site-2 kernel and publishes its coupling sample and states (managed)."""

    def __init__(self) -> None:
        super().__init__('site2')
        self.safety = SiteSafety(self, 'site2', 'brake to a stop')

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
        self._dt_ns = round(self._dt * 1e9)
        self._kernel = self.params.kernel()
        self._state = self.params.initial_state(1)
        self._out = np.zeros((1, s2.NO2))
        self._rx_torque = np.zeros(1)
        self._rx_power = np.zeros(1)
        self._safe_torque_nm = safe_torque_demand(self._kernel, p['safe_state.deceleration_mps2'])
        # load the compiled kernel now, not at the first step (a few hundred ms)
        s2.site2_step(
            self._kernel,
            self.params.initial_state(1),
            self._rx_torque,
            self._rx_power,
            self._dt,
            self._out,
        )
        self._out[:] = 0.0
        profile = qos.coupling_profile(p['coupling_reliability'])
        self._stepper = Stepper(
            self,
            step_period_ns=self._dt_ns,
            lockstep=p['lockstep'],
            step=self._on_step,
            start_time_ns=round(p['start_time_s'] * 1e9) or None,
        )
        self._input = SiteInput(
            self,
            self._stepper,
            'site2',
            Site1Coupling,
            received_by('site2').fields,
            p,
            profile,
            p['input_upstream'],
        )
        counted = self._stepper.counted
        self._pub_out = counted(
            self.create_publisher(Site2Coupling, relative(sent_by('site2').topic_out), profile)
        )
        self._pub_motor = counted(
            self.create_publisher(MotorState, relative(STATES.motor), qos.STATE)
        )
        self._pub_vehicle = counted(
            self.create_publisher(VehicleState, relative(STATES.vehicle), qos.STATE)
        )
        self._pub_diag = self.create_publisher(
            DiagnosticArray, relative(DIAGNOSTICS_TOPIC), qos.STATE
        )
        self.live = LiveParameters(
            self, PARAMETERS, p, self._apply_parameters, self._check_parameters
        )
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self.safety.link_up = lambda: self._input.link_up
        self.safety.stepping = lambda: self.started

    def activate(self) -> None:
        """Step from the common start (first activation); later, leave the safe state."""
        if not self.started:
            self._stepper.ready()

    def _check_parameters(self, changes: dict, values: dict) -> None:
        """Refuse link timing the link monitor cannot take (the reason in the error)."""
        if {'link.timeout_s', 'link.resume_s'} & set(changes):
            self._input.check_link_timing(values['link.timeout_s'], values['link.resume_s'])

    def _apply_parameters(self, changes: dict) -> None:
        """Take accepted run-time changes (:class:`fcev_common.parameters.LiveParameters`)."""
        values = {**self.live.values, **changes}
        if {'link.timeout_s', 'link.resume_s'} & set(changes):
            self._input.set_link_timing(values['link.timeout_s'], values['link.resume_s'])
        if 'safe_state.deceleration_mps2' in changes:
            self._safe_torque_nm = safe_torque_demand(
                self._kernel, changes['safe_state.deceleration_mps2']
            )

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        if k == 0:
            self._input.start(t_ns)
        values, link_changed = self._input.step(t_ns, released)
        self._rx_torque[0], self._rx_power[0] = values
        safety_changed = self.safety.update(
            t_ns, self._input.link_up, self._input.remote_status, self.active
        )
        if self.safety.supervisor.safe:
            self._rx_torque[0] = self._safe_torque_nm
        s2.site2_step(
            self._kernel, self._state, self._rx_torque, self._rx_power, self._dt, self._out
        )
        y = self._out[0]
        stamp = ns_to_time(t_ns)
        out = Site2Coupling(
            seq=k,
            vehicle_speed=float(y[s2.OUT_VEHICLE_SPEED]),
            power_request=float(y[s2.OUT_POWER_REQUEST]),
            status=self.safety.status,
        )
        out.header.stamp = stamp
        self._pub_out(out)
        motor = MotorState(
            torque=float(y[s2.OUT_MOTOR_TORQUE]),
            speed=float(y[s2.OUT_MOTOR_SPEED]),
            electrical_power=float(y[s2.OUT_MOTOR_ELECTRICAL_POWER]),
            efficiency=float(y[s2.OUT_MOTOR_EFFICIENCY]),
            supply_power=float(y[s2.OUT_SUPPLY_POWER]),
            bus_energy_error=float(y[s2.OUT_BUS_ENERGY_ERROR]),
        )
        motor.header.stamp = stamp
        self._pub_motor(motor)
        vehicle = VehicleState(
            speed=float(y[s2.OUT_VEHICLE_SPEED]),
            acceleration=float(y[s2.OUT_ACCELERATION]),
            distance=float(y[s2.OUT_DISTANCE]),
            brake_force=float(y[s2.OUT_BRAKE_FORCE]),
        )
        vehicle.header.stamp = stamp
        self._pub_vehicle(vehicle)
        # a log line costs milliseconds (rclpy finds its caller): after the samples are out
        if link_changed:
            if self._input.link_up:
                self.get_logger().info('link up again')
            else:
                self.get_logger().error('link down')
        self.safety.log_change()
        if link_changed or safety_changed:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        st = self._stepper
        diag.status.extend(
            self._input.statuses(
                (
                    ('safe_state', self.safety.supervisor.safe),
                    ('overruns', st.overruns),
                    ('max_lateness_s', f'{st.max_lateness_ns * 1e-9:.6f}'),
                )
            )
        )
        diag.status.append(self.safety.diagnostic())
        self._pub_diag.publish(diag)


def main(argv=None) -> int:
    return run_nodes('site2', __doc__.split('\n\n')[0], PARAMETERS, lambda: [Site2Node()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

# SPDX-License-Identifier: Apache-2.0
"""Site 1 of the FCEV test: drive cycle, driver, energy management, fuel cell, battery.

One node steps :func:`fcev_site1.site.site1_step` (the kernel the offline engine runs)
once per step on the ROS clock. It consumes the vehicle speed and power request of
site 2 from ``input_topic``: ``/site1/coupling/in`` (the remote samples), or
``/site1/coupling/estimate`` to use the observer's reconstruction. It publishes
``/site1/coupling/out`` (torque demand, source power; stamp = sample time, seq = step
index) and the site-1 state topics every step. Invalid (NaN/inf) and late coupling
samples are dropped and counted, sequence gaps counted; all of it is reported on
``/diagnostics``.

Link health (paced mode): when no sample of ``/site1/coupling/in`` has arrived for
``link.timeout_s``, the node reports ERROR on ``/diagnostics`` and enters the safe state
(:mod:`fcev_site1.safe_state`: torque demand and bus load ramped to zero over
``safe_state.ramp_s``, fuel cell to idle); it resumes normal operation once samples
have flowed again for ``link.resume_s``.

The same safe state holds while the e-stop of either site is engaged and while the node
is inactive (:mod:`fcev_common.estop`): the latched e-stop input is ``/site1/estop``
(std_msgs/Bool, true latches) and the services ``/site1/estop/engage`` and
``/site1/estop/reset`` (std_srvs/Trigger; reset refused while the link is down). Every
coupling sample carries the site's status (running, safe state, e-stop); a sample from
site 2 whose status is e-stop puts site 1 in its safe state. The node is managed
(:mod:`fcev_common.managed`): configure builds it, activate starts stepping,
deactivate enters the safe state; with ``autostart`` (default) it does both at start.

Topics are relative to the node namespace (``/a/site1/coupling/out`` under ``/a``).
``link.timeout_s``, ``link.resume_s`` and ``safe_state.ramp_s`` may be changed while the
node runs (:class:`fcev_common.parameters.LiveParameters`); every other parameter is
read-only, and the model parameters hold the values in force (the preset's where the
user set none).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import BatteryState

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
from fcev_msgs.msg import BatteryPower, DriverState, FuelCellState, Site1Coupling, Site2Coupling
from fcev_site1 import site as s1
from fcev_site1.cycle import load_cycle, reference_speed
from fcev_site1.errors import FcevSite1Error
from fcev_site1.safe_state import SafeState1

__all__ = ['Site1Node', 'main']

NODE_PARAMETERS = (
    AUTOSTART,
    Param(
        'preset',
        'default',
        'Model preset; parameters set below override it [-].',
        choices=tuple(s1.PRESETS),
    ),
    Param('step_period_s', 0.01, 'Step period [s].', low=1e-4, high=1.0),
    Param('lockstep', False, 'Step with the lock-step clock [-].'),
    Param(
        'input_upstream',
        'observer_site1',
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
    Param('cycle_start_s', 0.0, 'Start of the cycle segment to drive [s].', low=0.0),
    Param('cycle_end_s', 0.0, 'End of the cycle segment [s]; 0 drives to the cycle end.', low=0.0),
    Param('diagnostics_period_s', 1.0, 'Period of /diagnostics [s].', low=0.01, high=3600.0),
    *site_input_parameters('site1'),
    Param(
        'safe_state.ramp_s',
        1.0,
        'Safe state: time over which the torque demand and the '
        'bus load ramp to zero [s]; a change applies from the next entry.',
        low=0.01,
        high=60.0,
        dynamic=True,
    ),
)
MODEL_PARAMETERS = model_params(s1.Site1Params.parameter_rows())
PARAMETERS = NODE_PARAMETERS + MODEL_PARAMETERS


class Site1Node(ManagedNode):
    """Steps the site-1 kernel and publishes its coupling sample and states (managed)."""

    def __init__(self) -> None:
        super().__init__('site1')
        self.safety = SiteSafety(
            self, 'site1', 'torque demand and bus load ramped to zero, fuel cell to idle'
        )

    def configure(self) -> None:
        """Read and check the parameters; build the model, the input and the publishers."""
        p = declare(self, NODE_PARAMETERS)
        try:
            # the model parameters are declared with the preset's values, so that a query
            # returns the value in force whether the user set it or not
            preset = s1.load_site1_params(preset=p['preset']).to_flat()
            p.update(declare(self, with_defaults(MODEL_PARAMETERS, preset)))
            self.params = s1.load_site1_params(
                preset=p['preset'], overrides={q.name: p[q.name] for q in MODEL_PARAMETERS}
            )
            cycle = load_cycle(self.params.drive_cycle)
            v_grid = reference_speed(
                cycle,
                p['step_period_s'],
                p['cycle_start_s'],
                p['cycle_end_s'] or None,
                names=('cycle_start_s', 'cycle_end_s', 'step_period_s'),
            )
        except FcevSite1Error as err:
            raise ConfigError(str(err)) from None
        self._dt = p['step_period_s']
        self._dt_ns = round(self._dt * 1e9)
        self.n_steps = v_grid.size - 1
        self._v_ref = np.concatenate((v_grid, v_grid[-1:]))
        self._kernel = self.params.kernel()
        self._state = self.params.initial_state(1)
        self._out = np.zeros((1, s1.NO1))
        self._rx_speed = np.zeros(1)
        self._rx_preq = np.zeros(1)
        self._vnow = np.zeros(1)
        self._vnext = np.zeros(1)
        self._torque = np.zeros(1)
        self._load = np.zeros(1)
        self._safe = SafeState1(round(p['safe_state.ramp_s'] * 1e9))
        self._warm_up()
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
            'site1',
            Site2Coupling,
            received_by('site1').fields,
            p,
            profile,
            p['input_upstream'],
        )
        counted = self._stepper.counted
        self._pub_out = counted(
            self.create_publisher(Site1Coupling, relative(sent_by('site1').topic_out), profile)
        )
        self._pub_fc = counted(
            self.create_publisher(FuelCellState, relative(STATES.fuel_cell), qos.STATE)
        )
        self._pub_bat = counted(
            self.create_publisher(BatteryState, relative(STATES.battery), qos.STATE)
        )
        self._pub_bat_power = counted(
            self.create_publisher(BatteryPower, relative(STATES.battery_power), qos.STATE)
        )
        self._pub_driver = counted(
            self.create_publisher(DriverState, relative(STATES.driver), qos.STATE)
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
        if 'safe_state.ramp_s' in changes:
            self._safe.set_ramp(round(changes['safe_state.ramp_s'] * 1e9))

    def _warm_up(self) -> None:
        """Load the compiled kernels now, not at the first step (or the first outage),
        where it would cost a few hundred ms of real time."""
        state = self.params.initial_state(1)
        s1.site1_step(
            self._kernel,
            state,
            self._vnow,
            self._vnext,
            self._rx_speed,
            self._rx_preq,
            self._dt,
            self._out,
        )
        s1.site1_safe_step(
            self._kernel,
            state,
            self._vnow,
            self._torque,
            self._rx_speed,
            self._load,
            self._dt,
            self._out,
        )
        self._out[:] = 0.0

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        if k == 0:
            self._input.start(t_ns)
        values, link_changed = self._input.step(t_ns, released)
        kk = min(k, self.n_steps)
        self._vnow[0] = self._v_ref[kk]
        self._vnext[0] = self._v_ref[kk + 1]
        self._rx_speed[0], self._rx_preq[0] = values
        safety_changed = self.safety.update(
            t_ns, self._input.link_up, self._input.remote_status, self.active
        )
        if safety_changed:
            if self.safety.supervisor.safe:
                self._safe.enter(
                    t_ns,
                    float(self._out[0, s1.Y1_TORQUE_DEMAND]),
                    float(self._out[0, s1.Y1_POWER_REQUEST]),
                )
            else:
                self._safe.leave()
        if self._safe.active:
            self._torque[0], self._load[0] = self._safe.values(t_ns)
            s1.site1_safe_step(
                self._kernel,
                self._state,
                self._vnow,
                self._torque,
                self._rx_speed,
                self._load,
                self._dt,
                self._out,
            )
        else:
            s1.site1_step(
                self._kernel,
                self._state,
                self._vnow,
                self._vnext,
                self._rx_speed,
                self._rx_preq,
                self._dt,
                self._out,
            )
        self._publish(k, ns_to_time(t_ns), self._out[0])
        # a log line costs milliseconds (rclpy finds its caller): after the samples are out
        if link_changed:
            if self._input.link_up:
                self.get_logger().info('link up again')
            else:
                self.get_logger().error('link down')
        self.safety.log_change()
        if link_changed or safety_changed:
            self._publish_diagnostics()

    def _publish(self, k: int, stamp, y: np.ndarray) -> None:
        out = Site1Coupling(
            seq=k,
            torque_demand=float(y[s1.Y1_TORQUE_DEMAND]),
            source_power=float(y[s1.Y1_SOURCE_POWER]),
            status=self.safety.status,
        )
        out.header.stamp = stamp
        self._pub_out(out)
        fc = FuelCellState(
            stack_voltage=float(y[s1.Y1_FC_VOLTAGE]),
            current=float(y[s1.Y1_FC_CURRENT]),
            power=float(y[s1.Y1_FC_POWER]),
            power_command=float(y[s1.Y1_FC_POWER_COMMAND]),
            h2_mass_flow=float(y[s1.Y1_H2_MASS_FLOW]),
            h2_consumed=float(y[s1.Y1_H2_CONSUMED]),
            efficiency=float(y[s1.Y1_FC_EFFICIENCY]),
        )
        fc.header.stamp = stamp
        self._pub_fc(fc)
        self._pub_bat(battery_state(self.params, y, stamp))
        bp = BatteryPower(
            power=float(y[s1.Y1_BAT_POWER]),
            current=float(y[s1.Y1_BAT_CURRENT]),
            temperature=float(y[s1.Y1_BAT_TEMPERATURE]),
        )
        bp.header.stamp = stamp
        self._pub_bat_power(bp)
        drv = DriverState(
            reference_speed=float(y[s1.Y1_REFERENCE_SPEED]),
            torque_demand=float(y[s1.Y1_TORQUE_DEMAND]),
            feedback_speed=float(y[s1.Y1_FEEDBACK_SPEED]),
        )
        drv.header.stamp = stamp
        self._pub_driver(drv)

    def _publish_diagnostics(self) -> None:
        diag = DiagnosticArray()
        diag.header.stamp = self.get_clock().now().to_msg()
        st = self._stepper
        diag.status.extend(
            self._input.statuses(
                (
                    ('safe_state', self._safe.active),
                    ('overruns', st.overruns),
                    ('max_lateness_s', f'{st.max_lateness_ns * 1e-9:.6f}'),
                )
            )
        )
        diag.status.append(self.safety.diagnostic())
        self._pub_diag.publish(diag)


def battery_state(params: s1.Site1Params, y: np.ndarray, stamp) -> BatteryState:
    """``sensor_msgs/BatteryState`` of site-1 outputs ``y`` (current < 0 discharging)."""
    fields = s1.battery_state_fields(
        params, {name: float(y[i]) for i, name in enumerate(s1.SITE1_OUTPUTS)}
    )
    msg = BatteryState(
        present=True,
        location='site1',
        **{k: (int(v) if k.startswith('power_supply') else float(v)) for k, v in fields.items()},
    )
    msg.header.stamp = stamp
    return msg


def main(argv=None) -> int:
    return run_nodes('site1', __doc__.split('\n\n')[0], PARAMETERS, lambda: [Site1Node()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

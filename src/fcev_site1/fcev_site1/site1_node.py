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

Fuel cell as a rig (``fuel_cell.source:=rig``, docs/design.md "Rig seam"): the node
publishes the set-point on ``/site1/fuel_cell/command`` every step and takes the fuel
cell's outputs from the rig's measurements on ``/site1/fuel_cell/state`` (which it no
longer publishes itself) through :class:`fcev_common.rig_seam.MeasurementGate`: the
newest measurement not older than ``rig.max_age_s`` is used (the measurement
subscription takes QoS overrides, e.g.
``qos_overrides./site1/fuel_cell/state.subscription.reliability:=best_effort`` for a
best-effort driver); non-finite, out-of-range
and stale ones are counted and dropped; after ``rig.timeout_s`` without one the site is
in its safe state as for a silent link, with ERROR in ``site1: rig fuel_cell`` on
``/diagnostics``. In lock-step the measurement of the rig's step ``k-1`` (node
``rig.fuel_cell.upstream``) is used at step ``k``.

Battery as a rig (``battery.source:=rig``, a battery cycler): the node publishes the
power the bus needs from the pack (power request minus fuel cell power, + discharging) on
``/site1/battery/command`` (``fcev_msgs/BatteryCommand``) every step and takes the pack's
voltage, current, SOC and temperature from the rig's ``sensor_msgs/BatteryState`` on
``/site1/battery/state`` (which it no longer publishes itself) through the same gate
(``site1: rig battery`` on ``/diagnostics``, ``rig.battery.upstream`` in lock-step); the
bus balance takes the measured power and the ECU the measured SOC. Both components may
be rigs at once; ``rig.timeout_s`` and ``rig.max_age_s`` hold for both.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import BatteryState

from fcev_common.entry import run_nodes
from fcev_common.lockstep import ns_to_time
from fcev_common.node_parameters import safe_state_parameter, site_node_parameters
from fcev_common.parameters import (
    ConfigError,
    Param,
    declare,
    model_params,
    with_defaults,
)
from fcev_common.rig_input import RigInput, rig_parameters
from fcev_common.rig_seam import COMPONENTS
from fcev_common.site_node import SiteNode
from fcev_msgs.msg import (
    BatteryCommand,
    BatteryPower,
    DriverState,
    FuelCellCommand,
    FuelCellState,
    Site1Coupling,
    Site2Coupling,
)
from fcev_site1 import site as s1
from fcev_site1.cycle import load_cycle, reference_speed
from fcev_site1.errors import FcevSite1Error
from fcev_site1.safe_state import SafeState1

__all__ = ['Site1Node', 'main']

NODE_PARAMETERS = site_node_parameters(
    'site1',
    s1.PRESETS,
    safe_state=safe_state_parameter(
        'ramp_s',
        1.0,
        'time over which the torque demand and the bus load ramp to zero [s]; a change '
        'applies from the next entry.',
        bounds=(0.01, 60.0),
    ),
    segment=(
        Param('cycle_start_s', 0.0, 'Start of the cycle segment to drive [s].', low=0.0),
        Param(
            'cycle_end_s', 0.0, 'End of the cycle segment [s]; 0 drives to the cycle end.', low=0.0
        ),
    ),
)
RIG_PARAMETERS = rig_parameters('fuel_cell', 'battery')
NODE_PARAMETERS = NODE_PARAMETERS + RIG_PARAMETERS
MODEL_PARAMETERS = model_params(s1.Site1Params.parameter_rows())
PARAMETERS = NODE_PARAMETERS + MODEL_PARAMETERS


class Site1Node(SiteNode):
    """Steps the site-1 kernel and publishes its coupling sample and states (managed)."""

    def __init__(self, **node_options: object) -> None:
        super().__init__(
            'site1', 'torque demand and bus load ramped to zero, fuel cell to idle', **node_options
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
        self._fc_measured = np.zeros((1, len(COMPONENTS['fuel_cell'].fields)))
        self._bat_measured = np.zeros((1, len(COMPONENTS['battery'].fields)))
        self._bat_command = np.zeros(1)
        self._warm_up()
        self.wire(p, PARAMETERS, Site2Coupling, Site1Coupling, s1.SITE1_OUTPUTS)
        self._fc_rig = self._bat_rig = None
        # the kernels of the step, and the measurements (and command) they take with rigs
        self._kernels = (s1.site1_step, s1.site1_safe_step)
        self._measured: tuple = ()
        if p['fuel_cell.source'] == 'rig':
            self._fc_rig = self._wire_rig(p, 'fuel_cell', FuelCellCommand, FuelCellState)
            self._fc_measured = self._fc_rig.measured
            self._kernels = (s1.site1_rig_step, s1.site1_rig_safe_step)
            self._measured = (self._fc_measured,)
        else:
            self._pub_fc = self.state_filler(FuelCellState, 'fuel_cell')
        if p['battery.source'] == 'rig':
            self._bat_rig = self._wire_rig(p, 'battery', BatteryCommand, BatteryState)
            self._bat_measured = self._bat_rig.measured
            self._kernels = (s1.site1_battery_rig_step, s1.site1_battery_rig_safe_step)
            fc_rig = self._fc_rig is not None
            self._measured = (fc_rig, self._fc_measured, self._bat_measured, self._bat_command)
        else:
            self._pub_bat = self.state_publisher(BatteryState, 'battery')
        self._rigs = [r for r in (self._fc_rig, self._bat_rig) if r is not None]
        self._pub_bat_power = self.state_filler(BatteryPower, 'battery_power')
        self._pub_driver = self.state_filler(DriverState, 'driver')

    def _wire_rig(self, p: dict, name: str, command_type: type, state_type: type) -> RigInput:
        """Command publisher, measurement input and gate of the rig of component ``name``
        (the measured fields are the message's fields of the same names)."""
        component = COMPONENTS[name]
        fields = component.fields
        return RigInput(
            self,
            component,
            p,
            command_type,
            state_type,
            lambda m: tuple(getattr(m, f) for f in fields),
        )

    def step_rigs(self, t_ns: int, released: dict[str, list]) -> bool:
        up = [rig.step(t_ns, released) for rig in self._rigs]  # every gate sees its step
        return all(up)

    def rig_statuses(self) -> list:
        return [rig.status() for rig in self._rigs]

    def apply_changes(self, changes: dict) -> None:
        """A new ramp time applies from the next entry into the safe state."""
        if 'safe_state.ramp_s' in changes:
            self._safe.set_ramp(round(changes['safe_state.ramp_s'] * 1e9))

    @property
    def in_safe_state(self) -> bool:
        return self._safe.active

    def _warm_up(self) -> None:
        """Load the compiled kernels now, not at the first step (or the first outage),
        where it would cost a few hundred ms of real time."""
        state = self.params.initial_state(1)
        for kernel, inputs, measured in (
            (s1.site1_step, self._inputs(False), ()),
            (s1.site1_safe_step, self._inputs(True), ()),
            (s1.site1_rig_step, self._inputs(False), (self._fc_measured,)),
            (s1.site1_rig_safe_step, self._inputs(True), (self._fc_measured,)),
            (s1.site1_battery_rig_step, self._inputs(False), self._battery_rig_args()),
            (s1.site1_battery_rig_safe_step, self._inputs(True), self._battery_rig_args()),
        ):
            kernel(self._kernel, state, self._vnow, *inputs, *measured, self._dt, self._out)
        self._out[:] = 0.0

    def _battery_rig_args(self) -> tuple:
        """The battery rig kernels' arguments after the inputs (fuel cell a rig or not,
        measured fuel cell and battery, the battery's command)."""
        return (False, self._fc_measured, self._bat_measured, self._bat_command)

    def _inputs(self, safe: bool) -> tuple:
        """The step kernel's inputs after ``v_ref_now``: (``v_ref_next``, received speed,
        received power request) in normal operation, (torque demand, held speed, bus
        load) in the safe state."""
        if safe:
            return (self._torque, self._rx_speed, self._load)
        return (self._vnext, self._rx_speed, self._rx_preq)

    def step_model(self, k: int, t_ns: int, values: list, safety_changed: bool) -> None:
        kk = min(k, self.n_steps)
        self._vnow[0] = self._v_ref[kk]
        self._vnext[0] = self._v_ref[kk + 1]
        self._rx_speed[0], self._rx_preq[0] = values
        if safety_changed:
            if self.safety.supervisor.safe:
                self._safe.enter(
                    t_ns,
                    float(self._out[0, s1.Y1_TORQUE_DEMAND]),
                    float(self._out[0, s1.Y1_POWER_REQUEST]),
                )
            else:
                self._safe.leave()
        safe = self._safe.active
        if safe:
            self._torque[0], self._load[0] = self._safe.values(t_ns)
        kernel = self._kernels[1] if safe else self._kernels[0]
        kernel(
            self._kernel,
            self._state,
            self._vnow,
            *self._inputs(safe),
            *self._measured,
            self._dt,
            self._out,
        )
        y, stamp = self._out[0], ns_to_time(t_ns)
        if self._fc_rig is not None:
            # the fuel cell is the rig's: its set-point out, its state published by the rig
            command = FuelCellCommand(
                seq=k,
                power_setpoint=float(y[s1.Y1_FC_POWER_SETPOINT]),
                power_command=float(y[s1.Y1_FC_POWER_COMMAND]),
            )
            command.header.stamp = stamp
            self._fc_rig.publish_command(command)
        if self._bat_rig is not None:
            # the battery is the rig's: the power the bus needs from it out, its state
            # published by the rig
            command = BatteryCommand(seq=k, power_setpoint=float(self._bat_command[0]))
            command.header.stamp = stamp
            self._bat_rig.publish_command(command)
        self.publish_sample(k, stamp, y)
        if self._fc_rig is None:
            self._pub_fc(y, stamp)
        if self._bat_rig is None:
            self._pub_bat(battery_state(self.params, y, stamp))
        self._pub_bat_power(y, stamp)
        self._pub_driver(y, stamp)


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

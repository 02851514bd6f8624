# SPDX-License-Identifier: Apache-2.0
"""Site-1 composite: driver, ECU, fuel cell and battery on one DC bus, one step kernel.

Notes
-----
Step semantics (docs/design.md): at step ``k`` the site reads its coupling inputs
``u_k`` (received vehicle speed and power request), computes its outputs
``y_k = g(x_k, u_k)`` and integrates ``x_k -> x_{k+1}`` over ``dt``. Within a step:

1. driver: torque demand from ``v_ref(t_k)``, ``v_ref(t_{k+1})`` and the received
   speed (:mod:`fcev_site1.driver`);
2. ECU: fuel cell command and rate-limited set-point from the received power
   request and the battery SOC at ``t_k`` (:mod:`fcev_site1.ecu`);
3. fuel cell: current and power for the set-point (:mod:`fcev_site1.fuel_cell`);
4. battery: the rest ``p_req - P_fc`` within its limits (:mod:`fcev_site1.battery`);
5. bus: ``source_power = P_fc + P_bat`` (p_ist), ``unserved_power = p_req - p_ist``.

Stateful outputs (``h2_consumed``, ``soc``, ``bat_temperature``) are the values at
``t_k``; flows (currents, powers, ``h2_mass_flow``) hold over ``[t_k, t_{k+1})``.

Fuel cell as a rig (docs/design.md, "Rig seam"): :func:`site1_rig_step` and
:func:`site1_rig_safe_step` skip step 3 and take the rig's measured outputs instead;
the battery and the bus (steps 4 and 5) are the same code as for the model. Battery as a
rig (a battery cycler): :func:`site1_battery_rig_step` and
:func:`site1_battery_rig_safe_step` skip the model of step 4, send the battery its power
``p_req - P_fc`` and take its measured outputs (the ECU the measured SOC) into the bus.

The step kernels and their per-run helpers allocate nothing and return no array, so they
are compiled without the numba runtime's reference counting (``_nrt=False``): with it,
every call increfs and decrefs each array argument (atomic operations; docs/performance.md,
"Offline engine").
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numba
import numpy as np

from fcev_common.kernels import store_row

from .battery import (
    ZERO_CELSIUS_K,
    BatteryKernel,
    BatteryParams,
    battery_core,
    cell_open_circuit_voltage,
)
from .driver import DriverKernel, DriverParams, driver_core
from .ecu import EcuKernel, EcuParams, ecu_core
from .errors import ParameterError
from .fuel_cell import FuelCellKernel, FuelCellParams, fuel_cell_core
from .params import (
    ROS_IGNORED_KEYS,
    check_known,
    field_docs,
    flatten,
    param,
    read_ros_parameter_file,
    text_param,
    validate_fields,
)

__all__ = [
    'Site1Params',
    'Site1Kernel',
    'PRESETS',
    'SITE1_STATE',
    'SITE1_OUTPUTS',
    'NS1',
    'NO1',
    'load_site1_params',
    'site1_parameter_file',
    'site1_step',
    'site1_safe_step',
    'site1_rig_step',
    'site1_rig_safe_step',
    'site1_battery_rig_step',
    'site1_battery_rig_safe_step',
    'battery_state_fields',
]

#: Names of the state columns.
SITE1_STATE: tuple[str, ...] = (
    'driver_integral',
    'fc_power_setpoint',
    'fc_rc_voltage',
    'h2_consumed',
    'soc',
    'bat_temperature',
)
(
    S1_DRIVER_INTEGRAL,
    S1_FC_SETPOINT,
    S1_FC_RC_VOLTAGE,
    S1_H2_CONSUMED,
    S1_SOC,
    S1_BAT_TEMPERATURE,
) = range(6)
NS1 = len(SITE1_STATE)

#: Names of the output columns (units in the README and in :data:`SITE1_OUTPUT_UNITS`).
SITE1_OUTPUTS: tuple[str, ...] = (
    'torque_demand',
    'source_power',
    'reference_speed',
    'feedback_speed',
    'power_request',
    'fc_voltage',
    'fc_current',
    'fc_power',
    'fc_power_command',
    'fc_power_setpoint',
    'h2_mass_flow',
    'h2_consumed',
    'fc_efficiency',
    'bat_voltage',
    'bat_current',
    'bat_power',
    'soc',
    'bat_temperature',
    'bat_ocv',
    'unserved_power',
)
(
    Y1_TORQUE_DEMAND,
    Y1_SOURCE_POWER,
    Y1_REFERENCE_SPEED,
    Y1_FEEDBACK_SPEED,
    Y1_POWER_REQUEST,
    Y1_FC_VOLTAGE,
    Y1_FC_CURRENT,
    Y1_FC_POWER,
    Y1_FC_POWER_COMMAND,
    Y1_FC_POWER_SETPOINT,
    Y1_H2_MASS_FLOW,
    Y1_H2_CONSUMED,
    Y1_FC_EFFICIENCY,
    Y1_BAT_VOLTAGE,
    Y1_BAT_CURRENT,
    Y1_BAT_POWER,
    Y1_SOC,
    Y1_BAT_TEMPERATURE,
    Y1_BAT_OCV,
    Y1_UNSERVED_POWER,
) = range(20)
NO1 = len(SITE1_OUTPUTS)

#: Unit of every output column.
SITE1_OUTPUT_UNITS: dict[str, str] = {
    'torque_demand': 'N*m',
    'source_power': 'W',
    'reference_speed': 'm/s',
    'feedback_speed': 'm/s',
    'power_request': 'W',
    'fc_voltage': 'V',
    'fc_current': 'A',
    'fc_power': 'W',
    'fc_power_command': 'W',
    'fc_power_setpoint': 'W',
    'h2_mass_flow': 'kg/s',
    'h2_consumed': 'kg',
    'fc_efficiency': '-',
    'bat_voltage': 'V',
    'bat_current': 'A',
    'bat_power': 'W',
    'soc': '-',
    'bat_temperature': 'K',
    'bat_ocv': 'V',
    'unserved_power': 'W',
}

__all__ += ['SITE1_OUTPUT_UNITS']
__all__ += [n for n in tuple(globals()) if n.startswith(('S1_', 'Y1_'))]

#: Named parameter presets (dotted overrides of the dataclass defaults).
PRESETS: dict[str, dict[str, Any]] = {
    # follows WLTC class 3: 4 x 25 kW peak (4 x 8 kW rated at site 2)
    'default': {},
    # the study's motor table: 4 x 2.5 kW peak (4 x 0.8 kW rated at site 2)
    'paper_literal': {'driver.motor_peak_power_w': 2500.0},
}

_SECTIONS: dict[str, type] = {
    'driver': DriverParams,
    'ecu': EcuParams,
    'fuel_cell': FuelCellParams,
    'battery': BatteryParams,
}


class Site1Kernel(NamedTuple):
    """Kernel parameters of the site composite (built by :meth:`Site1Params.kernel`)."""

    driver: DriverKernel
    ecu: EcuKernel
    fuel_cell: FuelCellKernel
    battery: BatteryKernel
    ambient_temperature_k: float


@dataclass(frozen=True)
class Site1Params:
    """All site-1 parameters (node ``site1`` in ROS parameter files).

    Parameters
    ----------
    driver, ecu, fuel_cell, battery : dataclass
        Sub-models (sections of the same name).
    ambient_temperature_k : float
        Ambient temperature of the battery cooling, also the initial cell
        temperature [K].
    drive_cycle : str
        ``wltc_class3b`` or the path of a CSV cycle (time s, speed km/h).
    """

    driver: DriverParams = field(default_factory=DriverParams)
    ecu: EcuParams = field(default_factory=EcuParams)
    fuel_cell: FuelCellParams = field(default_factory=FuelCellParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    ambient_temperature_k: float = param(
        298.15, 'K', 200.0, 400.0, 'ambient temperature; initial battery temperature'
    )
    drive_cycle: str = text_param(
        'wltc_class3b', 'drive cycle: wltc_class3b or a CSV path (time s, speed km/h)'
    )

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(name, getattr(self, name), '-', f'a {cls.__name__}')
        validate_fields(self, '')

    @classmethod
    def known_names(cls) -> list[str]:
        """Dotted names of every parameter."""
        return [row[0] for row in cls.parameter_rows()]

    @classmethod
    def parameter_rows(cls) -> list[tuple[str, Any, str, str, str]]:
        """Rows ``(name, default, unit, allowed, description)`` of every parameter."""
        rows = field_docs(cls, '')
        for name, sub in _SECTIONS.items():
            rows.extend(field_docs(sub, name))
        return rows

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], source: str = 'parameters') -> Site1Params:
        """Build from dotted names (unknown names raise :class:`UnknownParameterError`)."""
        names = [n for n in flat if n not in ROS_IGNORED_KEYS]
        check_known(names, cls.known_names(), source)
        top: dict[str, Any] = {}
        subs: dict[str, dict[str, Any]] = {name: {} for name in _SECTIONS}
        for name in names:
            head, _, tail = name.partition('.')
            if tail:
                subs[head][tail] = flat[name]
            else:
                top[name] = flat[name]
        built = {name: sub_cls(**subs[name]) for name, sub_cls in _SECTIONS.items()}
        return cls(**built, **top)

    def to_flat(self) -> dict[str, Any]:
        """Dotted names and values of every parameter (for manifests and files)."""
        flat: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _SECTIONS:
                for sf in fields(value):
                    flat[f'{f.name}.{sf.name}'] = getattr(value, sf.name)
            else:
                flat[f.name] = value
        return flat

    def kernel(self) -> Site1Kernel:
        """Kernel parameters for :func:`site1_step`."""
        return Site1Kernel(
            driver=self.driver.kernel(),
            ecu=self.ecu.kernel(self.fuel_cell),
            fuel_cell=self.fuel_cell.kernel(),
            battery=self.battery.kernel(),
            ambient_temperature_k=self.ambient_temperature_k,
        )

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State at ``t = 0``: car at rest, fuel cell idling at ``min_power_w`` in
        steady state, battery at ``initial_soc`` and ambient temperature.

        Parameters
        ----------
        batch : int
            Batch size.

        Returns
        -------
        ndarray, shape (batch, NS1)
        """
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ParameterError('batch', batch, '-', 'an integer in [1, inf)')
        state = np.zeros((int(batch), NS1))
        state[:, S1_FC_SETPOINT] = self.fuel_cell.min_power_w
        state[:, S1_FC_RC_VOLTAGE] = self.fuel_cell.steady_rc_voltage_v(self.fuel_cell.min_power_w)
        state[:, S1_SOC] = self.battery.initial_soc
        state[:, S1_BAT_TEMPERATURE] = self.ambient_temperature_k
        return state


def load_site1_params(
    path: str | Path | None = None,
    preset: str = 'default',
    overrides: Mapping[str, Any] | None = None,
) -> Site1Params:
    """Load site-1 parameters: preset, then parameter file, then overrides.

    Parameters
    ----------
    path : str or Path, optional
        ROS 2 parameter file (``site1: {ros__parameters: {...}}``, nested keys
        flattened with dots). Values in the file override the preset.
    preset : str
        ``default`` (WLTC-capable motors) or ``paper_literal`` (the study's motor
        values), see :data:`PRESETS`.
    overrides : mapping, optional
        Last-word values, nested (``{"fuel_cell": {"n_cells": 24}}``) or dotted
        (``{"fuel_cell.n_cells": 24}``).

    Returns
    -------
    Site1Params

    Raises
    ------
    ParameterError
        For a value outside its range or an unknown preset.
    UnknownParameterError
        For a name site 1 does not have.
    ConfigFileError
        If the file cannot be read or lacks the ``site1`` section.
    """
    if preset not in PRESETS:
        allowed = 'one of ' + ', '.join(repr(p) for p in PRESETS)
        raise ParameterError('preset', preset, '-', allowed)
    known = Site1Params.known_names()
    flat: dict[str, Any] = dict(PRESETS[preset])
    if path is not None:
        from_file = read_ros_parameter_file(path, 'site1')
        check_known(from_file, known, str(path))
        flat.update(from_file)
    if overrides:
        extra = flatten(overrides)
        check_known(extra, known, 'overrides')
        flat.update(extra)
    return Site1Params.from_flat(flat, source='parameters')


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, str):
        plain = value.strip() == value and not any(c in value for c in ':#{}[],&*!|>\'"%@`')
        return value if plain else json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def site1_parameter_file(params: Site1Params, header: str = '') -> str:
    """ROS 2 parameter file text (nested sections, one commented line per parameter).

    Parameters
    ----------
    params : Site1Params
        Values to write.
    header : str
        Comment lines put at the top (without ``#``).
    """
    docs = {row[0]: row for row in Site1Params.parameter_rows()}
    flat = params.to_flat()
    lines = [f'# {line}'.rstrip() for line in header.splitlines()]
    lines += ['site1:', '  ros__parameters:']
    current = None
    for name, value in flat.items():
        head, _, tail = name.partition('.')
        _, _, unit, allowed, doc = docs[name]
        comment = f'  # [{unit}] {doc}; {allowed}'
        if tail:
            if head != current:
                lines.append(f'    {head}:')
                current = head
            lines.append(f'      {tail}: {_yaml_scalar(value)}{comment}')
        else:
            lines.append(f'    {name}: {_yaml_scalar(value)}{comment}')
    return '\n'.join(lines) + '\n'


@numba.njit(cache=True, _nrt=False)
def _drive(p, state, b, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt):
    """Driver and ECU of run ``b`` in normal operation.

    Returns the control tuple of the sources' step: torque demand [N*m], the driver's
    next integrator, reference and received speed [m/s], power request [W], the ECU's
    command and its rate-limited set-point [W].
    """
    torque, _t_ff, integral_next = driver_core(
        p.driver, state[b, S1_DRIVER_INTEGRAL], v_ref_now[b], v_ref_next[b], rx_speed[b], dt
    )
    p_req = rx_power_request[b]
    command, setpoint = ecu_core(p.ecu, state[b, S1_FC_SETPOINT], p_req, state[b, S1_SOC], dt)
    return (torque, integral_next, v_ref_now[b], rx_speed[b], p_req, command, setpoint)


@numba.njit(cache=True, _nrt=False)
def _hold(p, state, b, v_ref_now, torque_demand, rx_speed, bus_load, dt):
    """Control tuple (see :func:`_drive`) of run ``b`` in the safe state: the given torque
    demand, the integrator frozen, the fuel cell commanded to idle through its rate limit,
    the sources serving ``bus_load``."""
    idle = p.ecu.fc_min_power_w
    step = p.ecu.fc_rate_limit_w_per_s * dt
    previous = state[b, S1_FC_SETPOINT]
    setpoint = previous + min(max(idle - previous, -step), step)
    integral = state[b, S1_DRIVER_INTEGRAL]
    return (torque_demand[b], integral, v_ref_now[b], rx_speed[b], bus_load[b], idle, setpoint)


@numba.njit(cache=True, _nrt=False)
def site1_step(p, state, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt, out):
    """Step a batch of site-1 models (outputs ``y_k``, state ``x_k -> x_{k+1}``).

    Parameters
    ----------
    p : Site1Kernel
        Kernel parameters (:meth:`Site1Params.kernel`).
    state : ndarray, shape (batch, NS1)
        State (columns ``S1_*``), updated in place.
    v_ref_now, v_ref_next : ndarray, shape (batch,)
        Cycle reference speed at ``t_k`` and ``t_{k+1}`` [m/s].
    rx_speed : ndarray, shape (batch,)
        Received (or estimated) vehicle speed [m/s].
    rx_power_request : ndarray, shape (batch,)
        Received (or estimated) electrical power request of the motors [W].
    dt : float
        Step [s].
    out : ndarray, shape (batch, NO1)
        Receives the outputs (columns ``Y1_*``, names :data:`SITE1_OUTPUTS`).
    """
    for b in range(state.shape[0]):
        control = _drive(p, state, b, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt)
        _sources_step(p, state, b, control, dt, out)


@numba.njit(cache=True, _nrt=False)
def site1_safe_step(p, state, v_ref_now, torque_demand, rx_speed, bus_load, dt, out):
    """Step a batch of site-1 models in the safe state (link down).

    The driver is bypassed: the torque demand sent is ``torque_demand`` (ramped to zero
    by the caller, :mod:`fcev_site1.safe_state`) and its integrator is frozen, so that
    it resumes without wind-up. The fuel cell is commanded to idle (``min_power_w``)
    through its rate limit. The sources serve ``bus_load``.

    Parameters
    ----------
    p : Site1Kernel
        Kernel parameters.
    state : ndarray, shape (batch, NS1)
        State, updated in place.
    v_ref_now : ndarray, shape (batch,)
        Cycle reference speed at ``t_k`` (reported only) [m/s].
    torque_demand : ndarray, shape (batch,)
        Torque demand to send [N*m].
    rx_speed : ndarray, shape (batch,)
        Vehicle speed held from the last sample (reported only) [m/s].
    bus_load : ndarray, shape (batch,)
        Electrical power the sources serve [W].
    dt : float
        Step [s].
    out : ndarray, shape (batch, NO1)
        Receives the outputs.
    """
    for b in range(state.shape[0]):
        control = _hold(p, state, b, v_ref_now, torque_demand, rx_speed, bus_load, dt)
        _sources_step(p, state, b, control, dt, out)


@numba.njit(cache=True, _nrt=False)
def _sources_step(p, state, b, control, dt, out):
    """Fuel cell, battery and bus of run ``b`` for the control tuple ``control``
    (:func:`_drive` or :func:`_hold`)."""
    h2 = state[b, S1_H2_CONSUMED]
    u_fc, i_fc, p_fc, mdot, eff, rc_next, h2_next = fuel_cell_core(
        p.fuel_cell, state[b, S1_FC_RC_VOLTAGE], h2, control[6], dt
    )
    _bus_step(p, state, b, control, (u_fc, i_fc, p_fc, mdot, h2, eff), rc_next, h2_next, dt, out)


@numba.njit(cache=True, _nrt=False)
def _bus_step(p, state, b, control, fc, rc_next, h2_next, dt, out):
    """Battery and bus of run ``b`` with the fuel cell's outputs ``fc`` (model or rig):
    ``(voltage, current, power, h2_mass_flow, h2_consumed, efficiency)``."""
    p_req, p_fc = control[4], fc[2]
    soc = state[b, S1_SOC]
    temp = state[b, S1_BAT_TEMPERATURE]
    u_bat, i_bat, p_bat, ocv, soc_next, temp_next = battery_core(
        p.battery, soc, temp, p_req - p_fc, p.ambient_temperature_k, dt
    )
    bat = (u_bat, i_bat, p_bat, soc, temp, ocv)
    _store_bus(state, b, control, fc, bat, (rc_next, h2_next, soc_next, temp_next), out)


@numba.njit(cache=True, _nrt=False)
def _store_bus(state, b, control, fc, bat, next_state, out):
    """Outputs and next state of run ``b``: the bus ``p_ist = P_fc + P_bat`` of the fuel
    cell's outputs ``fc`` and the battery's ``bat`` (voltage, current, power, SOC,
    temperature, OCV), ``next_state`` the RC voltage, H2, SOC and temperature at
    ``t_{k+1}``."""
    torque, integral_next, v_ref_now, rx_speed, p_req, command, setpoint = control
    u_fc, i_fc, p_fc, mdot, h2, eff = fc
    u_bat, i_bat, p_bat, soc, temp, ocv = bat
    rc_next, h2_next, soc_next, temp_next = next_state
    p_ist = p_fc + p_bat
    store_row(
        out,
        b,
        (  # SITE1_OUTPUTS
            torque,
            p_ist,
            v_ref_now,
            rx_speed,
            p_req,
            u_fc,
            i_fc,
            p_fc,
            command,
            setpoint,
            mdot,
            h2,
            eff,
            u_bat,
            i_bat,
            p_bat,
            soc,
            temp,
            ocv,
            p_req - p_ist,
        ),
    )
    store_row(
        state, b, (integral_next, setpoint, rc_next, h2_next, soc_next, temp_next)
    )  # SITE1_STATE


@numba.njit(cache=True, _nrt=False)
def _measured_step(p, state, b, control, fc, dt, out):
    """Battery and bus of run ``b`` with the fuel cell's measured outputs ``fc[b]``."""
    measured = (fc[b, 0], fc[b, 1], fc[b, 2], fc[b, 3], fc[b, 4], fc[b, 5])
    _bus_step(p, state, b, control, measured, state[b, S1_FC_RC_VOLTAGE], fc[b, 4], dt, out)


@numba.njit(cache=True, _nrt=False)
def site1_rig_step(p, state, v_ref_now, v_ref_next, rx_speed, rx_power_request, fc, dt, out):
    """:func:`site1_step` with the fuel cell as a rig: its measurement replaces the model.

    Driver and ECU step as in :func:`site1_step`; the ECU's set-point is the command
    sent to the rig (output ``fc_power_setpoint``); the fuel cell outputs are the
    measurement ``fc`` and the battery serves ``p_req - P_fc,meas``. The state's RC
    voltage is held (the model does not run) and its hydrogen column takes the measured
    cumulative consumption.

    Parameters
    ----------
    p, state, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt, out
        As for :func:`site1_step`.
    fc : ndarray, shape (batch, 6)
        Measured fuel cell outputs in the order of
        ``fcev_common.rig_seam.COMPONENTS['fuel_cell'].fields``: stack voltage [V],
        current [A], power [W], H2 mass flow [kg/s], H2 consumed [kg], efficiency [-].
    """
    for b in range(state.shape[0]):
        control = _drive(p, state, b, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt)
        _measured_step(p, state, b, control, fc, dt, out)


@numba.njit(cache=True, _nrt=False)
def site1_rig_safe_step(p, state, v_ref_now, torque_demand, rx_speed, bus_load, fc, dt, out):
    """:func:`site1_safe_step` with the fuel cell as a rig (measurement ``fc``, see
    :func:`site1_rig_step`): the idle set-point is the command sent to the rig."""
    for b in range(state.shape[0]):
        control = _hold(p, state, b, v_ref_now, torque_demand, rx_speed, bus_load, dt)
        _measured_step(p, state, b, control, fc, dt, out)


@numba.njit(cache=True, _nrt=False)
def _take_battery(state, b, bat):
    """The state's SOC and cell temperature of run ``b`` become the measured ones
    ``bat[b]``; held while there is none (the gate's zeros before the first measurement and
    while the rig is down: a pack's terminal voltage is never 0)."""
    if bat[b, 0] > 0.0:
        state[b, S1_SOC] = bat[b, 2]
        state[b, S1_BAT_TEMPERATURE] = bat[b, 3] + ZERO_CELSIUS_K


@numba.njit(cache=True, _nrt=False)
def _battery_rig_sources(p, state, b, control, fc_rig, fc, bat, command, dt, out):
    """Fuel cell (model, or measured ``fc[b]`` with ``fc_rig``), measured battery ``bat[b]``
    and bus of run ``b``; ``command[b]`` is the battery's power set-point ``p_req - P_fc``."""
    if fc_rig:
        fc_out = (fc[b, 0], fc[b, 1], fc[b, 2], fc[b, 3], fc[b, 4], fc[b, 5])
        rc_next, h2_next = state[b, S1_FC_RC_VOLTAGE], fc[b, 4]
    else:
        h2 = state[b, S1_H2_CONSUMED]
        u_fc, i_fc, p_fc, mdot, eff, rc_next, h2_next = fuel_cell_core(
            p.fuel_cell, state[b, S1_FC_RC_VOLTAGE], h2, control[6], dt
        )
        fc_out = (u_fc, i_fc, p_fc, mdot, h2, eff)
    command[b] = control[4] - fc_out[2]
    soc = state[b, S1_SOC]
    temp = state[b, S1_BAT_TEMPERATURE]
    u_bat, i_bat = bat[b, 0], -bat[b, 1]  # BatteryState: current < 0 discharging
    ocv = p.battery.n_series * cell_open_circuit_voltage(p.battery, soc)
    battery = (u_bat, i_bat, u_bat * i_bat, soc, temp, ocv)
    _store_bus(state, b, control, fc_out, battery, (rc_next, h2_next, soc, temp), out)


@numba.njit(cache=True, _nrt=False)
def site1_battery_rig_step(
    p, state, v_ref_now, v_ref_next, rx_speed, rx_power_request, fc_rig, fc, bat, command, dt, out
):
    """:func:`site1_step` with the battery pack as a rig (a battery cycler).

    The ECU takes the measured SOC (the state's SOC and temperature columns take the
    measured ones, held while there is no measurement); the fuel cell is the model (or,
    with ``fc_rig``, the measurement ``fc`` as in :func:`site1_rig_step`); the battery's
    outputs are the measurement ``bat``: ``bat_voltage`` the measured voltage,
    ``bat_current`` minus the measured current (the site's sign: + discharging),
    ``bat_power`` their product, ``soc`` and ``bat_temperature`` the measured ones and
    ``bat_ocv`` the site's OCV curve at the measured SOC (a cycler does not measure it).
    The bus balance holds with the measured power, ``source_power = P_fc + P_bat,meas``;
    the battery's command ``command[b] = p_req - P_fc`` [W, + discharging] is what the bus
    needs from it (the cycler's power set-point, ``fcev_msgs/BatteryCommand``).

    Parameters
    ----------
    p, state, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt, out
        As for :func:`site1_step`.
    fc_rig : bool
        The fuel cell is a rig too (its measurement ``fc``).
    fc : ndarray, shape (batch, 6)
        Measured fuel cell outputs (see :func:`site1_rig_step`); unused without ``fc_rig``.
    bat : ndarray, shape (batch, 4)
        Measured battery outputs in the order of
        ``fcev_common.rig_seam.COMPONENTS['battery'].fields``: voltage [V], current [A,
        < 0 discharging], percentage = SOC [-], temperature [deg C]; all zero: none.
    command : ndarray, shape (batch,)
        Receives the battery's power set-point [W].
    """
    for b in range(state.shape[0]):
        _take_battery(state, b, bat)
        control = _drive(p, state, b, v_ref_now, v_ref_next, rx_speed, rx_power_request, dt)
        _battery_rig_sources(p, state, b, control, fc_rig, fc, bat, command, dt, out)


@numba.njit(cache=True, _nrt=False)
def site1_battery_rig_safe_step(
    p, state, v_ref_now, torque_demand, rx_speed, bus_load, fc_rig, fc, bat, command, dt, out
):
    """:func:`site1_safe_step` with the battery pack as a rig (see
    :func:`site1_battery_rig_step`): the battery's command is ``bus_load - P_fc``."""
    for b in range(state.shape[0]):
        _take_battery(state, b, bat)
        control = _hold(p, state, b, v_ref_now, torque_demand, rx_speed, bus_load, dt)
        _battery_rig_sources(p, state, b, control, fc_rig, fc, bat, command, dt, out)


#: ``sensor_msgs/BatteryState`` constants used by :func:`battery_state_fields`.
POWER_SUPPLY_STATUS_CHARGING, POWER_SUPPLY_STATUS_DISCHARGING, POWER_SUPPLY_STATUS_NOT_CHARGING = (
    1,
    2,
    3,
)
POWER_SUPPLY_HEALTH_GOOD, POWER_SUPPLY_HEALTH_OVERHEAT = 1, 2
POWER_SUPPLY_TECHNOLOGY_LIFE = 4
#: Cell temperature above which the pack reports OVERHEAT [deg C].
OVERHEAT_C = 60.0
#: Current below which the pack counts as idle [A].
IDLE_CURRENT_A = 1e-6


def battery_state_fields(params: Site1Params, outputs: Mapping[str, Any]) -> dict[str, Any]:
    """Fields of ``sensor_msgs/BatteryState`` from site-1 outputs (arrays or floats).

    Parameters
    ----------
    params : Site1Params
        Site parameters (pack capacity and its temperature dependence).
    outputs : mapping
        ``bat_voltage`` [V], ``bat_current`` [A, + discharging], ``soc`` [-] and
        ``bat_temperature`` [K].

    Returns
    -------
    dict
        ``voltage`` [V], ``current`` [A, < 0 discharging: the message's convention],
        ``charge`` and ``capacity`` [A h] at the cell temperature, ``design_capacity``
        [A h], ``percentage`` (= SOC in [0, 1]), ``temperature`` [deg C], and the power
        supply status, health and technology codes.
    """
    battery = params.battery
    current = np.asarray(outputs['bat_current'])
    soc = np.asarray(outputs['soc'])
    temperature_c = np.asarray(outputs['bat_temperature']) - 273.15
    capacity_ah = battery.pack_capacity_ah(outputs['bat_temperature'])
    return {
        'voltage': outputs['bat_voltage'],
        'current': -current,
        'charge': soc * capacity_ah,
        'capacity': capacity_ah,
        'design_capacity': battery.design_capacity_ah,
        'percentage': soc,
        'temperature': temperature_c,
        'power_supply_status': np.where(
            current > IDLE_CURRENT_A,
            POWER_SUPPLY_STATUS_DISCHARGING,
            np.where(
                current < -IDLE_CURRENT_A,
                POWER_SUPPLY_STATUS_CHARGING,
                POWER_SUPPLY_STATUS_NOT_CHARGING,
            ),
        ),
        'power_supply_health': np.where(
            temperature_c > OVERHEAT_C, POWER_SUPPLY_HEALTH_OVERHEAT, POWER_SUPPLY_HEALTH_GOOD
        ),
        'power_supply_technology': POWER_SUPPLY_TECHNOLOGY_LIFE,
    }

# SPDX-License-Identifier: Apache-2.0
"""Fuel cell system as a bench: actuator, stack with the rig's own parameters, sensor.

Notes
-----
The rig receives a power set-point ``c_k`` [W] at its step ``k`` and measures what its
stack delivers. Three parts:

1. Actuator (the system's power controller, air and hydrogen supply): a first-order lag
   with time constant ``tau`` whose rate is limited to ``r``,

       dP/dt = clip((c - P) / tau, -r, r),

   solved exactly over a step of constant ``c`` (no discretisation error). With
   ``e = c - P`` at the start of the step: if ``|e| <= r tau`` the lag alone acts,
   ``e(dt) = e exp(-dt / tau)``; otherwise ``P`` ramps at ``r`` for
   ``t_1 = (|e| - r tau) / r`` and the lag takes over after that,
   ``|e(dt)| = r tau exp(-(dt - t_1) / tau)`` when ``t_1 < dt``. ``tau = 0`` is a pure
   rate limit.
2. Stack: :func:`fcev_site1.fuel_cell.fuel_cell_core` with the rig's own
   :class:`~fcev_site1.fuel_cell.FuelCellParams` (e.g. 10 % more ohmic resistance than
   the site's model), commanded with the actuator output at the end of the step,
   ``P_{k+1}``. With ``tau = 0`` and an unbounded rate the rig delivers what the
   site's model would for the same set-point.
3. Sensor (:class:`Sensor`, the node only): Gaussian noise on voltage, current and
   hydrogen flow (seeded), then quantisation to the given steps; power and efficiency
   are computed from the measured values as a bench's data acquisition would. The
   offline engine runs parts 1 and 2 (noise off).

Rig outputs are the fields of ``fcev_common.rig_seam.COMPONENTS['fuel_cell']`` in order.

References
----------
.. [1] K. Ogata, *Modern Control Engineering*, 5th ed., Prentice Hall, 2010, ch. 5
   (first-order systems).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Mapping, NamedTuple

import numba
import numpy as np

from fcev_common.checks import ROS_IGNORED_KEYS, field_rows, flatten, param
from fcev_common.kernels import store_row
from fcev_common.rig_seam import COMPONENTS
from fcev_site1.fuel_cell import FuelCellKernel, FuelCellParams, fuel_cell_core

from .errors import CHECKS, ParameterError

__all__ = [
    'ActuatorKernel',
    'ActuatorParams',
    'RIG_OUTPUTS',
    'RIG_STATE',
    'R_ACTUATOR_POWER',
    'R_H2_CONSUMED',
    'R_RC_VOLTAGE',
    'RigKernel',
    'RigParams',
    'SectionedParams',
    'Sensor',
    'SensorParams',
    'actuator_core',
    'rig_core',
    'rig_step',
]

#: Rig state columns: actuator output [W], RC-branch voltage per cell [V], H2 used [kg].
RIG_STATE: tuple[str, ...] = ('actuator_power', 'rc_voltage', 'h2_consumed')
R_ACTUATOR_POWER, R_RC_VOLTAGE, R_H2_CONSUMED = range(3)
#: Rig output columns: the measured fields of the fuel cell component.
RIG_OUTPUTS: tuple[str, ...] = COMPONENTS['fuel_cell'].fields
N_RIG_OUT = len(RIG_OUTPUTS)


class ActuatorKernel(NamedTuple):
    """Kernel parameters of an actuator: time constant [s] and rate limit [unit of the
    actuated quantity per s: W/s for the fuel cell's power, N*m/s for a motor torque]."""

    lag_s: float
    rate_limit: float


class RigKernel(NamedTuple):
    """Kernel parameters of the rig (built by :meth:`RigParams.kernel`)."""

    actuator: ActuatorKernel
    fuel_cell: FuelCellKernel


@dataclass(frozen=True)
class ActuatorParams:
    """Actuator of the fuel cell bench (section ``actuator``)."""

    lag_s: float = param(
        0.1, 's', 0.0, 60.0, 'time constant of the first-order power response; 0: none'
    )
    rate_limit_w_per_s: float = param(
        5000.0, 'W/s', 0.0, 1.0e9, 'rate limit of the delivered power, up and down', low_open=True
    )

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'actuator')

    def kernel(self) -> ActuatorKernel:
        return ActuatorKernel(self.lag_s, self.rate_limit_w_per_s)


@dataclass(frozen=True)
class SensorParams:
    """Sensors of the fuel cell bench (section ``sensor``); zero noise and steps: ideal."""

    voltage_noise_v: float = param(0.0, 'V', 0.0, 100.0, 'standard deviation of the voltage')
    current_noise_a: float = param(0.0, 'A', 0.0, 1000.0, 'standard deviation of the current')
    h2_flow_noise_kg_per_s: float = param(
        0.0, 'kg/s', 0.0, 1.0, 'standard deviation of the hydrogen mass flow'
    )
    voltage_quantum_v: float = param(0.0, 'V', 0.0, 10.0, 'voltage resolution; 0: none')
    current_quantum_a: float = param(0.0, 'A', 0.0, 100.0, 'current resolution; 0: none')
    seed: int = param(1, '-', 0, 2**31 - 1, 'seed of the sensor noise', integer=True)

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'sensor')


class SectionedParams:
    """Parameters of a rig in named sections (a dataclass per section, :attr:`SECTIONS`):
    the checks, the dotted names and the conversions every rig's parameter set shares.

    A subclass is a frozen dataclass whose fields are the sections, in the order of
    :attr:`SECTIONS` (section name -> dataclass).
    """

    SECTIONS: ClassVar[dict[str, type]] = {}

    def __post_init__(self) -> None:
        for name, cls in self.SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(name, getattr(self, name), '-', f'a {cls.__name__}')

    @classmethod
    def parameter_rows(cls) -> list[tuple[str, Any, str, str, str]]:
        """Rows ``(name, default, unit, allowed, description)`` of every parameter."""
        rows: list[tuple[str, Any, str, str, str]] = []
        for name, sub in cls.SECTIONS.items():
            rows.extend(field_rows(sub, name))
        return rows

    @classmethod
    def known_names(cls) -> list[str]:
        """Dotted names of every parameter."""
        return [row[0] for row in cls.parameter_rows()]

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], source: str = 'rig parameters') -> Any:
        """Build from nested or dotted names (an unknown name raises
        :class:`~fcev_rig.errors.UnknownParameterError`)."""
        flat = flatten(flat)
        names = [n for n in flat if n not in ROS_IGNORED_KEYS]
        CHECKS.known(names, cls.known_names(), source)
        subs: dict[str, dict[str, Any]] = {name: {} for name in cls.SECTIONS}
        for name in names:
            head, _, tail = name.partition('.')
            subs[head][tail] = flat[name]
        return cls(**{name: sub(**subs[name]) for name, sub in cls.SECTIONS.items()})

    def to_flat(self) -> dict[str, Any]:
        """Dotted names and values of every parameter."""
        return {
            f'{name}.{f.name}': getattr(getattr(self, name), f.name)
            for name in self.SECTIONS
            for f in fields(getattr(self, name))
        }


@dataclass(frozen=True)
class RigParams(SectionedParams):
    """All parameters of a fuel cell rig: actuator, sensor and the rig's own stack.

    The ``fuel_cell`` section is the bench's stack, independent of the model the site
    would run (e.g. ``fuel_cell.ohmic_resistance_ohm: 0.00033`` for 10 % more ohmic
    resistance; with it, 22 cells reach 6.36 kW, so ``fuel_cell.peak_power_w`` must be
    lowered to at most that).
    """

    SECTIONS: ClassVar[dict[str, type]] = {
        'actuator': ActuatorParams,
        'sensor': SensorParams,
        'fuel_cell': FuelCellParams,
    }

    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    fuel_cell: FuelCellParams = field(default_factory=FuelCellParams)

    def initial_command(self, batch: int = 1) -> np.ndarray:
        """Command held before the first one arrives: idle power [W], ``(batch,)``."""
        return np.full(int(batch), self.fuel_cell.min_power_w)

    def sensor_model(self) -> Sensor:
        """The bench's data acquisition (:class:`Sensor`)."""
        return Sensor(self.sensor, self.fuel_cell.h2_lower_heating_value_j_per_kg)

    def kernel(self) -> RigKernel:
        """Kernel parameters for :func:`rig_step` / :func:`rig_core`."""
        return RigKernel(self.actuator.kernel(), self.fuel_cell.kernel())

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State at ``t = 0``: idling at ``fuel_cell.min_power_w`` in steady state,
        as the site's model starts; ``(batch, len(RIG_STATE))``."""
        fc = self.fuel_cell
        state = np.zeros((int(batch), len(RIG_STATE)))
        state[:, R_ACTUATOR_POWER] = fc.min_power_w
        state[:, R_RC_VOLTAGE] = fc.steady_rc_voltage_v(fc.min_power_w)
        return state


@numba.njit(cache=True)
def actuator_core(k, power_w, command_w, dt):
    """Actuator output at the end of a step of constant command (exact solution).

    Parameters
    ----------
    k : ActuatorKernel
        Kernel parameters.
    power_w : float
        Output at the start of the step [W].
    command_w : float
        Command held over the step [W].
    dt : float
        Step [s].

    Returns
    -------
    float
        Output at the end of the step [W].
    """
    e = command_w - power_w
    a = abs(e)
    sign = 1.0 if e > 0.0 else -1.0
    r = k.rate_limit
    tau = k.lag_s
    if a == 0.0:
        return command_w
    if tau <= 0.0:
        return command_w if a <= r * dt else power_w + sign * r * dt
    if a <= r * tau:
        return command_w - e * math.exp(-dt / tau)
    t_1 = (a - r * tau) / r
    if t_1 >= dt:
        return power_w + sign * r * dt
    return command_w - sign * r * tau * math.exp(-(dt - t_1) / tau)


@numba.njit(cache=True)
def rig_core(k, power_w, rc_voltage_v, h2_consumed_kg, command_w, dt):
    """One rig step: the measured outputs (ideal sensor) and the state at ``t_k + dt``.

    Returns
    -------
    voltage, current, power, h2_mass_flow, h2_consumed, efficiency : float
        Outputs at step ``k`` (:data:`RIG_OUTPUTS`).
    power_next, rc_next, h2_next : float
        State at ``t_k + dt`` (:data:`RIG_STATE`).
    """
    power_next = actuator_core(k.actuator, power_w, command_w, dt)
    u, i, p, mdot, eff, rc_next, h2_next = fuel_cell_core(
        k.fuel_cell, rc_voltage_v, h2_consumed_kg, power_next, dt
    )
    return u, i, p, mdot, h2_consumed_kg, eff, power_next, rc_next, h2_next


@numba.njit(cache=True)
def rig_step(k, state, command_w, dt, out):
    """Step a batch of rigs by ``dt`` [s]: :func:`rig_core` on each row of ``state``
    (``RIG_STATE`` columns of a ``RigKernel`` run, updated in place) with the power
    set-point ``command_w[b]`` [W] received for the step; the outputs at ``t_k`` go to
    the row of ``out`` (``RIG_OUTPUTS`` columns)."""
    for b in range(state.shape[0]):
        u, i, p, mdot, h2, eff, p_next, rc_next, h2_next = rig_core(
            k,
            state[b, R_ACTUATOR_POWER],
            state[b, R_RC_VOLTAGE],
            state[b, R_H2_CONSUMED],
            command_w[b],
            dt,
        )
        store_row(out, b, (u, i, p, mdot, h2, eff))  # RIG_OUTPUTS
        store_row(state, b, (p_next, rc_next, h2_next))  # RIG_STATE


class Sensor:
    """Noise and quantisation of a bench's data acquisition (seeded, deterministic).

    Parameters
    ----------
    params : SensorParams
        Noise levels, resolutions and seed.
    h2_lower_heating_value_j_per_kg : float
        For the efficiency computed from the measured values [J/kg].
    """

    def __init__(self, params: SensorParams, h2_lower_heating_value_j_per_kg: float) -> None:
        self.params = params
        self._lhv = h2_lower_heating_value_j_per_kg
        self._rng = np.random.default_rng(params.seed)

    @staticmethod
    def _quantise(value: float, quantum: float) -> float:
        return value if quantum <= 0.0 else quantum * round(value / quantum)

    def measure(self, true: np.ndarray) -> tuple[float, ...]:
        """Measured outputs from the true ones (both in :data:`RIG_OUTPUTS` order)."""
        s = self.params
        u, i, _p, mdot, h2, _eff = (float(v) for v in true)
        noise = self._rng.standard_normal(3)
        u = self._quantise(u + s.voltage_noise_v * noise[0], s.voltage_quantum_v)
        i = self._quantise(i + s.current_noise_a * noise[1], s.current_quantum_a)
        mdot = mdot + s.h2_flow_noise_kg_per_s * noise[2]
        p = u * i
        eff = p / (mdot * self._lhv) if mdot > 0.0 else 0.0
        return (u, i, p, mdot, h2, eff)

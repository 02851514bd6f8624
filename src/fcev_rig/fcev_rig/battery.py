# SPDX-License-Identifier: Apache-2.0
"""Battery pack on a battery cycler: power loop, the bench's own pack, climate chamber, sensor.

Notes
-----
The rig receives at its step ``k`` the terminal power set-point ``c_k`` [W, + discharging
into the DC bus] (``fcev_msgs/BatteryCommand``: site 1's bus balance, the power request
minus what the fuel cell delivers) and measures what its pack does. Three parts:

1. Actuator (the cycler's constant-power loop): the exact rate-limited first-order lag of
   :func:`fcev_rig.model.actuator_core` on the power, time constant ``tau``, rate limit
   ``r`` [W/s]; its output ``P_{k+1}`` is the power demanded of the pack.
2. Pack: :func:`fcev_site1.battery.battery_core` with the bench's own
   :class:`~fcev_site1.battery.BatteryParams` (e.g. 10 % more cell resistance than the
   site's model) at the demanded power ``P_{k+1}`` and the chamber temperature
   ``T_amb``: the current of the stable root of ``P = (OCV - I R) I``, clipped to the
   pack's current limits and SOC window, the terminal voltage ``U = OCV - I R``, SOC by
   coulomb counting ``SOC_{k+1} = SOC_k - I dt / (N_p Q(T))`` and the lumped cell
   temperature. With ``tau = 0``, an unbounded rate and the site's pack the rig
   delivers what the site's model would for the same power.
3. Sensor (:class:`BatterySensor`, the node only): Gaussian noise on voltage, current
   and temperature (seeded), then quantisation of voltage and current; the SOC is the
   cycler's ampere-hour counter (exact). The offline engine runs parts 1 and 2 (noise
   off).

Rig outputs are the fields of ``fcev_common.rig_seam.COMPONENTS['battery']`` in order,
in the convention of ``sensor_msgs/BatteryState``: terminal voltage [V], current [A,
**negative while discharging**, the opposite of the site's ``bat_current``],
``percentage`` = SOC at ``t_k`` [-, 0..1], cell temperature at ``t_k`` [deg C]. The
flows (voltage, current) hold over the step, as in the site's model.

References
----------
.. [1] O. Tremblay and L.-A. Dessaint, "Experimental validation of a battery dynamic
   model for EV applications", *World Electric Vehicle Journal* 3 (2009).
.. [2] K. Ogata, *Modern Control Engineering*, 5th ed., Prentice Hall, 2010, ch. 5
   (first-order systems).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numba
import numpy as np

from fcev_common.checks import param
from fcev_common.kernels import store_row
from fcev_common.rig_seam import COMPONENTS
from fcev_site1.battery import ZERO_CELSIUS_K, BatteryKernel, BatteryParams, battery_core
from fcev_site1.site import (
    IDLE_CURRENT_A,
    OVERHEAT_C,
    POWER_SUPPLY_HEALTH_GOOD,
    POWER_SUPPLY_HEALTH_OVERHEAT,
    POWER_SUPPLY_STATUS_CHARGING,
    POWER_SUPPLY_STATUS_DISCHARGING,
    POWER_SUPPLY_STATUS_NOT_CHARGING,
    POWER_SUPPLY_TECHNOLOGY_LIFE,
)

from .errors import CHECKS
from .model import ActuatorKernel, SectionedParams, actuator_core

__all__ = [
    'BATTERY_RIG_OUTPUTS',
    'BATTERY_RIG_STATE',
    'BatteryActuatorParams',
    'BatteryChamberParams',
    'BatteryRigKernel',
    'BatteryRigParams',
    'BatterySensor',
    'BatterySensorParams',
    'battery_measurement_fields',
    'battery_rig_core',
    'battery_rig_step',
]

#: Rig state columns: power demanded of the pack [W], SOC [-], cell temperature [K].
BATTERY_RIG_STATE: tuple[str, ...] = ('actuator_power', 'soc', 'temperature')
#: Rig output columns: the measured fields of the battery component.
BATTERY_RIG_OUTPUTS: tuple[str, ...] = COMPONENTS['battery'].fields


class BatteryRigKernel(NamedTuple):
    """Kernel parameters of the battery rig (built by :meth:`BatteryRigParams.kernel`)."""

    actuator: ActuatorKernel
    battery: BatteryKernel
    ambient_temperature_k: float


@dataclass(frozen=True)
class BatteryActuatorParams:
    """The cycler's constant-power loop (section ``actuator``)."""

    lag_s: float = param(
        0.02, 's', 0.0, 60.0, 'time constant of the first-order power response; 0: none'
    )
    rate_limit_w_per_s: float = param(
        1.0e6,
        'W/s',
        0.0,
        1.0e9,
        'rate limit of the pack power, up and down',
        low_open=True,
    )

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'actuator')

    def kernel(self) -> ActuatorKernel:
        return ActuatorKernel(self.lag_s, self.rate_limit_w_per_s)


@dataclass(frozen=True)
class BatterySensorParams:
    """Sensors of the battery cycler (section ``sensor``); zero noise and steps: ideal."""

    voltage_noise_v: float = param(0.0, 'V', 0.0, 100.0, 'standard deviation of the voltage')
    current_noise_a: float = param(0.0, 'A', 0.0, 1000.0, 'standard deviation of the current')
    temperature_noise_k: float = param(
        0.0, 'K', 0.0, 10.0, 'standard deviation of the cell temperature'
    )
    voltage_quantum_v: float = param(0.0, 'V', 0.0, 10.0, 'voltage resolution; 0: none')
    current_quantum_a: float = param(0.0, 'A', 0.0, 100.0, 'current resolution; 0: none')
    seed: int = param(1, '-', 0, 2**31 - 1, 'seed of the sensor noise', integer=True)

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'sensor')


@dataclass(frozen=True)
class BatteryChamberParams:
    """The bench's climate chamber (section ``chamber``)."""

    ambient_temperature_k: float = param(
        298.15, 'K', 200.0, 400.0, 'chamber temperature; initial cell temperature'
    )

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'chamber')


@dataclass(frozen=True)
class BatteryRigParams(SectionedParams):
    """All parameters of a battery rig: power loop, sensor, chamber and the bench's pack.

    The ``battery`` section is the bench's pack (:class:`fcev_site1.battery.BatteryParams`),
    independent of the model the site would run: ``battery.cell_resistance_ohm: 0.011`` is
    a pack with 10 % more internal resistance than the site's model (0.01 ohm per cell).
    """

    SECTIONS: ClassVar[dict[str, type]] = {
        'actuator': BatteryActuatorParams,
        'sensor': BatterySensorParams,
        'chamber': BatteryChamberParams,
        'battery': BatteryParams,
    }

    actuator: BatteryActuatorParams = field(default_factory=BatteryActuatorParams)
    sensor: BatterySensorParams = field(default_factory=BatterySensorParams)
    chamber: BatteryChamberParams = field(default_factory=BatteryChamberParams)
    battery: BatteryParams = field(default_factory=BatteryParams)

    def kernel(self) -> BatteryRigKernel:
        """Kernel parameters for :func:`battery_rig_step` / :func:`battery_rig_core`."""
        return BatteryRigKernel(
            self.actuator.kernel(), self.battery.kernel(), self.chamber.ambient_temperature_k
        )

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State at ``t = 0``: no power, ``battery.initial_soc``, at the chamber
        temperature; ``(batch, len(BATTERY_RIG_STATE))``."""
        state = np.zeros((int(batch), len(BATTERY_RIG_STATE)))
        state[:, 1] = self.battery.initial_soc
        state[:, 2] = self.chamber.ambient_temperature_k
        return state

    def initial_command(self, batch: int = 1) -> np.ndarray:
        """Command held before the first one arrives: no power [W], ``(batch,)``."""
        return np.zeros(int(batch))

    def sensor_model(self) -> BatterySensor:
        """The cycler's data acquisition (:class:`BatterySensor`)."""
        return BatterySensor(self.sensor)


@numba.njit(cache=True)
def battery_rig_core(k, power_w, soc, temperature_k, command_w, dt):
    """One battery rig step: the measured outputs (ideal sensor) and the next state.

    Parameters
    ----------
    k : BatteryRigKernel
        Kernel parameters.
    power_w : float
        Power demanded of the pack at the start of the step [W], + discharging.
    soc : float
        State of charge at ``t_k`` [-].
    temperature_k : float
        Cell temperature at ``t_k`` [K].
    command_w : float
        Power set-point held over the step [W], + discharging.
    dt : float
        Step [s].

    Returns
    -------
    voltage, current, percentage, temperature : float
        Outputs at step ``k`` (:data:`BATTERY_RIG_OUTPUTS`): terminal voltage [V],
        current [A, < 0 discharging], SOC [-] and cell temperature [deg C] at ``t_k``.
    power_next, soc_next, temperature_next : float
        State at ``t_k + dt`` (:data:`BATTERY_RIG_STATE`).
    """
    power_next = actuator_core(k.actuator, power_w, command_w, dt)
    u, i, _p, _ocv, soc_next, temp_next = battery_core(
        k.battery, soc, temperature_k, power_next, k.ambient_temperature_k, dt
    )
    return u, -i, soc, temperature_k - ZERO_CELSIUS_K, power_next, soc_next, temp_next


@numba.njit(cache=True)
def battery_rig_step(k, state, command_w, dt, out):
    """Step a batch of battery rigs by ``dt`` [s]: :func:`battery_rig_core` on each row of
    ``state`` (``BATTERY_RIG_STATE`` columns, updated in place) with the power set-point
    ``command_w[b]`` [W] received for the step; the outputs go to the row of ``out``
    (``BATTERY_RIG_OUTPUTS`` columns)."""
    for b in range(state.shape[0]):
        u, i, soc, temp_c, p_next, soc_next, temp_next = battery_rig_core(
            k, state[b, 0], state[b, 1], state[b, 2], command_w[b], dt
        )
        store_row(out, b, (u, i, soc, temp_c))  # BATTERY_RIG_OUTPUTS
        store_row(state, b, (p_next, soc_next, temp_next))  # BATTERY_RIG_STATE


class BatterySensor:
    """Noise and quantisation of the cycler's measurement (seeded, deterministic).

    Parameters
    ----------
    params : BatterySensorParams
        Noise levels, resolutions and seed.
    """

    def __init__(self, params: BatterySensorParams) -> None:
        self.params = params
        self._rng = np.random.default_rng(params.seed)

    @staticmethod
    def _quantise(value: float, quantum: float) -> float:
        return value if quantum <= 0.0 else quantum * round(value / quantum)

    def measure(self, true: np.ndarray) -> tuple[float, float, float, float]:
        """Measured outputs from the true ones (both in :data:`BATTERY_RIG_OUTPUTS` order)."""
        s = self.params
        u, i, soc, temp_c = (float(v) for v in true)
        noise = self._rng.standard_normal(3)
        u = self._quantise(u + s.voltage_noise_v * noise[0], s.voltage_quantum_v)
        i = self._quantise(i + s.current_noise_a * noise[1], s.current_quantum_a)
        return (u, i, soc, temp_c + s.temperature_noise_k * noise[2])


def battery_measurement_fields(
    battery: BatteryParams, voltage: Any, current: Any, percentage: Any, temperature: Any
) -> dict[str, Any]:
    """Fields of ``sensor_msgs/BatteryState`` from a cycler's measurement (arrays or floats).

    Parameters
    ----------
    battery : BatteryParams
        The bench's pack (capacity and its temperature dependence).
    voltage, current, percentage, temperature
        The measured fields (:data:`BATTERY_RIG_OUTPUTS`): [V], [A, < 0 discharging],
        SOC [-], [deg C].

    Returns
    -------
    dict
        The measured fields, ``charge`` and ``capacity`` [A h] at the cell temperature,
        ``design_capacity`` [A h] and the power supply status, health and technology
        codes (the codes of :func:`fcev_site1.site.battery_state_fields`).
    """
    current = np.asarray(current)
    temperature = np.asarray(temperature)
    capacity_ah = battery.pack_capacity_ah(temperature + ZERO_CELSIUS_K)
    return {
        'voltage': voltage,
        'current': current,
        'charge': np.asarray(percentage) * capacity_ah,
        'capacity': capacity_ah,
        'design_capacity': battery.design_capacity_ah,
        'percentage': percentage,
        'temperature': temperature,
        'power_supply_status': np.where(
            current < -IDLE_CURRENT_A,
            POWER_SUPPLY_STATUS_DISCHARGING,
            np.where(
                current > IDLE_CURRENT_A,
                POWER_SUPPLY_STATUS_CHARGING,
                POWER_SUPPLY_STATUS_NOT_CHARGING,
            ),
        ),
        'power_supply_health': np.where(
            temperature > OVERHEAT_C, POWER_SUPPLY_HEALTH_OVERHEAT, POWER_SUPPLY_HEALTH_GOOD
        ),
        'power_supply_technology': POWER_SUPPLY_TECHNOLOGY_LIFE,
    }

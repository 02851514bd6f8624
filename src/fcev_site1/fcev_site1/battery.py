# SPDX-License-Identifier: Apache-2.0
"""Li-ion battery pack of site 1: SOC, voltage and lumped thermal model.

The pack is ``N_s`` cells in series times ``N_p`` in parallel; every cell carries
``I / N_p`` and all cells share one state (SOC, temperature).

Notes
-----
SOC by coulomb counting with the temperature-dependent maximum capacity

    SOC(t + dt) = SOC(t) - I dt / (N_p Q(T)),
    Q(T) = Q_ref max(0.1, 1 + alpha (T - T_ref)),

(``alpha`` = 0.5 %/K around 25 C: a linear fit of the usual Li-ion capacity loss
in the cold; the floor keeps the capacity positive far outside that range).

Voltage: open-circuit voltage from the Shepherd-type curve of Tremblay and
Dessaint [1] minus the drop over a constant internal resistance (no memory):

    OCV_cell(SOC) = E0 - K Q (1 - SOC) / SOC + A exp(-B Q (1 - SOC)),
    U = N_s OCV_cell(SOC) - I R_pack,   R_pack = R_cell N_s / N_p,

with ``Q`` the nominal cell capacity [Ah]. Defaults are the parameters [1] gives for
a 3.3 V / 2.3 Ah LiFePO4 cell of the 26650 size used here (E0 = 3.366 V,
K = 0.0076 V/Ah, A = 0.26422 V, B = 26.5487 1/Ah, R = 0.01 ohm): 3.63 V full,
a plateau near 3.35 V, 3.21 V at 10 % SOC. The curve is evaluated with SOC
clipped to [0.01, 1] (its ``1/SOC`` term is singular at empty).

Current from a power request: ``P = (OCV - I R) I`` gives (stable root)

    I = 2 P / (OCV + sqrt(OCV^2 - 4 R P)),

then the current is clamped to ``[I_charge_max, I_discharge_max]`` (pack, -45 A and
500 A); below ``soc_min`` the pack does not discharge and above ``soc_max`` it does
not charge.

Thermal: lumped cell, Joule heat against convection to ambient

    m c dT/dt = (I/N_p)^2 R_cell - h A (T - T_amb),
    m = rho V,  V = pi r^2 h_cell,  A = 2 pi r h_cell + 2 pi r^2,

solved exactly over each step of constant current (time constant
``tau = m c / (h A)``, 1.3e3 s with the defaults; cell mass 76 g).

References
----------
.. [1] O. Tremblay and L.-A. Dessaint, "Experimental validation of a battery
   dynamic model for EV applications", *World Electric Vehicle Journal* 3 (2009),
   table 2 (Li-ion, 3.3 V, 2.3 Ah).
.. [2] T. L. Bergman et al., *Fundamentals of Heat and Mass Transfer*, 7th ed.,
   Wiley, 2011, section 5.3 (lumped capacitance).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from fcev_common.checks import kernel_from, param_in
from fcev_common.kernels import store_row

from .errors import CHECKS

__all__ = [
    'BatteryParams',
    'BatteryKernel',
    'ZERO_CELSIUS_K',
    'BAT_STATE',
    'BAT_SOC',
    'BAT_TEMPERATURE',
    'BAT_OUTPUTS',
    'BAT_OUT_VOLTAGE',
    'BAT_OUT_CURRENT',
    'BAT_OUT_POWER',
    'BAT_OUT_SOC',
    'BAT_OUT_TEMPERATURE',
    'BAT_OUT_OCV',
    'cell_open_circuit_voltage',
    'capacity_factor',
    'battery_current_for_power',
    'battery_current_core',
    'battery_core',
    'battery_step',
]

BAT_STATE: tuple[str, ...] = ('soc', 'temperature')
BAT_SOC, BAT_TEMPERATURE = range(2)

BAT_OUTPUTS: tuple[str, ...] = ('voltage', 'current', 'power', 'soc', 'temperature', 'ocv')
(
    BAT_OUT_VOLTAGE,
    BAT_OUT_CURRENT,
    BAT_OUT_POWER,
    BAT_OUT_SOC,
    BAT_OUT_TEMPERATURE,
    BAT_OUT_OCV,
) = range(6)

#: 0 deg C in kelvin (``sensor_msgs/BatteryState`` reports deg C) [K].
ZERO_CELSIUS_K = 273.15
#: Lowest SOC at which the OCV curve is evaluated [-].
OCV_SOC_FLOOR = 0.01
#: Lowest capacity factor of the linear temperature law [-].
CAPACITY_FACTOR_FLOOR = 0.1


class BatteryKernel(NamedTuple):
    """Kernel parameters of the pack (built by :meth:`BatteryParams.kernel`)."""

    n_series: float
    n_parallel: float
    cell_capacity_ah: float
    capacity_temperature_coefficient_per_k: float
    reference_temperature_k: float
    pack_resistance_ohm: float
    cell_resistance_ohm: float
    ocv_e0_v: float
    ocv_polarization_v_per_ah: float
    ocv_exp_amplitude_v: float
    ocv_exp_rate_per_ah: float
    max_discharge_current_a: float
    max_charge_current_a: float
    soc_min: float
    soc_max: float
    conductance_w_per_k: float
    heat_capacity_j_per_k: float


@CHECKS.parameter_set('battery', ('soc_max', '>', 'soc_min'))
class BatteryParams:
    """Battery pack of site 1 (section ``battery``).

    Pack layout, cell capacity, geometry and current limits are the study's values;
    OCV curve and resistance from Tremblay and Dessaint (2009) for a 2.3 Ah
    LiFePO4 26650 cell; thermal data are documented engineering values
    (table and sources: docs/models.md, Battery).

    Attributes
    ----------
    n_series : int
        cells in series (study)
    n_parallel : int
        cells in parallel (study)
    cell_capacity_ah : float
        cell capacity at reference_temperature_k (study)
    cell_radius_m : float
        cylindrical cell radius (study)
    cell_height_m : float
        cylindrical cell height (study)
    max_discharge_current_a : float
        pack discharge current limit (study)
    max_charge_current_a : float
        pack charge current limit, negative (study)
    cell_resistance_ohm : float
        constant cell internal resistance (Tremblay 2009)
    ocv_e0_v : float
        OCV curve constant E0 (Tremblay 2009)
    ocv_polarization_v_per_ah : float
        OCV curve polarisation constant K (Tremblay 2009)
    ocv_exp_amplitude_v : float
        OCV curve exponential-zone amplitude A (Tremblay 2009)
    ocv_exp_rate_per_ah : float
        OCV curve exponential-zone rate B (Tremblay 2009)
    capacity_temperature_coefficient_per_k : float
        linear capacity change per kelvin around reference_temperature_k
    reference_temperature_k : float
        reference temperature of the capacity law
    cell_density_kg_per_m3 : float
        mean cell density (76 g per 26650 cell)
    cell_specific_heat_j_per_kg_k : float
        mean cell specific heat capacity (LiFePO4 cells: 1.0-1.2 kJ/(kg K))
    heat_transfer_coefficient_w_per_m2_k : float
        convective heat transfer coefficient to ambient (weak forced air)
    initial_soc : float
        state of charge at t = 0
    soc_min : float
        no discharge at or below this SOC
    soc_max : float
        no charge at or above this SOC
    """

    n_series: int = param_in(100, '-', 'an integer in [1, 1000]')
    n_parallel: int = param_in(20, '-', 'an integer in [1, 1000]')
    cell_capacity_ah: float = param_in(2.3, 'A*h', 'a number in (0, 1000]')
    cell_radius_m: float = param_in(0.013, 'm', 'a number in (0, 1]')
    cell_height_m: float = param_in(0.065, 'm', 'a number in (0, 2]')
    max_discharge_current_a: float = param_in(500.0, 'A', 'a number in (0, 1e5]')
    max_charge_current_a: float = param_in(-45.0, 'A', 'a number in [-1e5, 0)')
    cell_resistance_ohm: float = param_in(0.01, 'ohm', 'a number in (0, 10]')
    ocv_e0_v: float = param_in(3.366, 'V', 'a number in (0, 10]')
    ocv_polarization_v_per_ah: float = param_in(0.0076, 'V/(A*h)', 'a number in [0, 10]')
    ocv_exp_amplitude_v: float = param_in(0.26422, 'V', 'a number in [0, 10]')
    ocv_exp_rate_per_ah: float = param_in(26.5487, '1/(A*h)', 'a number in [0, 1e4]')
    capacity_temperature_coefficient_per_k: float = param_in(0.005, '1/K', 'a number in [0, 0.1]')
    reference_temperature_k: float = param_in(298.15, 'K', 'a number in (0, 400]')
    cell_density_kg_per_m3: float = param_in(2200.0, 'kg/m^3', 'a number in (0, 2e4]')
    cell_specific_heat_j_per_kg_k: float = param_in(1100.0, 'J/(kg*K)', 'a number in (0, 1e4]')
    heat_transfer_coefficient_w_per_m2_k: float = param_in(
        15.0, 'W/(m^2*K)', 'a number in (0, 1e4]'
    )
    initial_soc: float = param_in(0.6, '-', 'a number in (0, 1]')
    soc_min: float = param_in(0.05, '-', 'a number in [0, 1]')
    soc_max: float = param_in(0.95, '-', 'a number in [0, 1]')

    @property
    def cell_surface_m2(self) -> float:
        """Cell surface ``2 pi r h + 2 pi r^2`` [m^2]."""
        r, h = self.cell_radius_m, self.cell_height_m
        return 2.0 * math.pi * r * h + 2.0 * math.pi * r * r

    @property
    def cell_volume_m3(self) -> float:
        """Cell volume ``pi r^2 h`` [m^3]."""
        return math.pi * self.cell_radius_m**2 * self.cell_height_m

    @property
    def cell_mass_kg(self) -> float:
        """Cell mass ``rho V`` [kg]."""
        return self.cell_density_kg_per_m3 * self.cell_volume_m3

    @property
    def thermal_time_constant_s(self) -> float:
        """Lumped thermal time constant ``m c / (h A)`` [s]."""
        return (
            self.cell_mass_kg
            * self.cell_specific_heat_j_per_kg_k
            / (self.heat_transfer_coefficient_w_per_m2_k * self.cell_surface_m2)
        )

    @property
    def design_capacity_ah(self) -> float:
        """Pack capacity at the reference temperature ``N_p C_cell`` [A h]."""
        return self.n_parallel * self.cell_capacity_ah

    def pack_capacity_ah(self, temperature_k):
        """Pack capacity at cell temperature ``temperature_k`` [K] (array or float) [A h].

        ``N_p C_cell max(0.1, 1 + alpha (T - T_ref))``, as :func:`capacity_factor`.
        """
        factor = np.maximum(
            1.0
            + self.capacity_temperature_coefficient_per_k
            * (np.asarray(temperature_k) - self.reference_temperature_k),
            CAPACITY_FACTOR_FLOOR,
        )
        return self.design_capacity_ah * factor

    @property
    def pack_resistance_ohm(self) -> float:
        """Pack resistance ``R_cell N_s / N_p`` [ohm]."""
        return self.cell_resistance_ohm * self.n_series / self.n_parallel

    def kernel(self) -> BatteryKernel:
        """Kernel parameters for :func:`battery_step` / :func:`battery_core`."""
        return kernel_from(
            BatteryKernel,
            self,
            conductance_w_per_k=self.heat_transfer_coefficient_w_per_m2_k * self.cell_surface_m2,
            heat_capacity_j_per_k=self.cell_mass_kg * self.cell_specific_heat_j_per_kg_k,
        )


@numba.njit(cache=True)
def cell_open_circuit_voltage(k, soc):
    """Cell open-circuit voltage ``OCV_cell(SOC)`` [V] (Tremblay-Dessaint curve).

    Parameters
    ----------
    k : BatteryKernel
        Kernel parameters.
    soc : float
        State of charge [-], clipped to ``[0.01, 1]``.
    """
    s = min(max(soc, OCV_SOC_FLOOR), 1.0)
    q = k.cell_capacity_ah
    return (
        k.ocv_e0_v
        - k.ocv_polarization_v_per_ah * q * (1.0 - s) / s
        + k.ocv_exp_amplitude_v * math.exp(-k.ocv_exp_rate_per_ah * q * (1.0 - s))
    )


@numba.njit(cache=True)
def capacity_factor(k, temperature_k):
    """Capacity relative to the reference ``max(0.1, 1 + alpha (T - T_ref))`` [-].

    Parameters
    ----------
    k : BatteryKernel
        Kernel parameters.
    temperature_k : float
        Cell temperature [K].
    """
    f = 1.0 + k.capacity_temperature_coefficient_per_k * (temperature_k - k.reference_temperature_k)
    return max(f, CAPACITY_FACTOR_FLOOR)


@numba.njit(cache=True)
def battery_current_for_power(k, ocv_pack_v, soc, power_w):
    """Pack current that delivers ``power_w`` at the terminals, within the limits.

    Parameters
    ----------
    k : BatteryKernel
        Kernel parameters.
    ocv_pack_v : float
        Pack open-circuit voltage [V].
    soc : float
        State of charge [-] (gates discharge below ``soc_min``, charge above ``soc_max``).
    power_w : float
        Requested terminal power [W], + discharging.

    Returns
    -------
    current : float
        Pack current [A], + discharging.
    """
    r = k.pack_resistance_ohm
    disc = ocv_pack_v * ocv_pack_v - 4.0 * r * power_w
    if disc < 0.0:
        current = ocv_pack_v / (2.0 * r)
    else:
        current = 2.0 * power_w / (ocv_pack_v + math.sqrt(disc))
    i_max = k.max_discharge_current_a if soc > k.soc_min else 0.0
    i_min = k.max_charge_current_a if soc < k.soc_max else 0.0
    return min(max(current, i_min), i_max)


@numba.njit(cache=True)
def battery_current_core(k, soc, temperature_k, current_a, ambient_k, dt):
    """One step of the pack driven by its current.

    Parameters
    ----------
    k : BatteryKernel
        Kernel parameters.
    soc : float
        State of charge at ``t_k`` [-].
    temperature_k : float
        Cell temperature at ``t_k`` [K].
    current_a : float
        Pack current over the step [A], + discharging.
    ambient_k : float
        Ambient temperature [K].
    dt : float
        Step [s].

    Returns
    -------
    voltage : float
        Pack terminal voltage [V].
    ocv : float
        Pack open-circuit voltage [V].
    soc_next : float
        SOC at ``t_k + dt`` [-].
    temperature_next : float
        Cell temperature at ``t_k + dt`` [K].
    """
    ocv = k.n_series * cell_open_circuit_voltage(k, soc)
    voltage = ocv - current_a * k.pack_resistance_ohm
    capacity_as = k.cell_capacity_ah * 3600.0 * capacity_factor(k, temperature_k)
    soc_next = soc - current_a * dt / (k.n_parallel * capacity_as)
    i_cell = current_a / k.n_parallel
    t_inf = ambient_k + i_cell * i_cell * k.cell_resistance_ohm / k.conductance_w_per_k
    decay = math.exp(-dt * k.conductance_w_per_k / k.heat_capacity_j_per_k)
    temperature_next = t_inf + (temperature_k - t_inf) * decay
    return voltage, ocv, soc_next, temperature_next


@numba.njit(cache=True)
def battery_core(k, soc, temperature_k, power_w, ambient_k, dt):
    """One step of the pack driven by a terminal power request.

    The parameters are those of :func:`battery_current_core` with the requested
    terminal power ``power_w`` [W, + discharging] in place of the current: the current
    is :func:`battery_current_for_power` at the pack OCV of ``t_k``.

    Returns
    -------
    voltage, current, power, ocv, soc_next, temperature_next : float
        Terminal voltage [V], current [A, + discharging], delivered power
        ``U I`` [W, + discharging], pack OCV [V], SOC [-] and temperature [K]
        at ``t_k + dt``.
    """
    ocv = k.n_series * cell_open_circuit_voltage(k, soc)
    current = battery_current_for_power(k, ocv, soc, power_w)
    voltage, ocv, soc_next, temp_next = battery_current_core(
        k, soc, temperature_k, current, ambient_k, dt
    )
    return voltage, current, voltage * current, ocv, soc_next, temp_next


@numba.njit(cache=True)
def battery_step(k, state, power_w, ambient_k, dt, out):
    """Step a batch of packs (outputs at ``t_k``, state advanced to ``t_k + dt``).

    Parameters
    ----------
    k : BatteryKernel
        Kernel parameters.
    state : ndarray, shape (batch, len(BAT_STATE))
        ``[soc [-], temperature [K]]``, updated in place.
    power_w : ndarray, shape (batch,)
        Requested terminal power [W], + discharging.
    ambient_k : float
        Ambient temperature [K].
    dt : float
        Step [s].
    out : ndarray, shape (batch, len(BAT_OUTPUTS))
        Receives the outputs (columns ``BAT_OUT_*``).
    """
    for b in range(state.shape[0]):
        soc = state[b, BAT_SOC]
        temp = state[b, BAT_TEMPERATURE]
        u, i, p, ocv, soc_next, temp_next = battery_core(k, soc, temp, power_w[b], ambient_k, dt)
        store_row(out, b, (u, i, p, soc, temp, ocv))  # BAT_OUTPUTS
        store_row(state, b, (soc_next, temp_next))  # BAT_STATE

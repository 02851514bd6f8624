# SPDX-License-Identifier: Apache-2.0
"""PEM fuel cell stack of site 1: equivalent circuit, current solution and hydrogen use.

Notes
-----
Each of the ``N`` series cells is an open-circuit source ``E0`` with an ohmic
resistance ``R`` in series with an RC branch (activation/charge double layer:
``R_a`` parallel ``C``). With the branch voltage ``v_a`` the stack terminal voltage is

    U = N (E0 - v_a - R I),

and the branch obeys ``C dv_a/dt = I - v_a / R_a``. Over one step of constant
current the exact solution is used (no Euler error, stable for any ``dt``):

    v_a(t + dt) = R_a I + (v_a(t) - R_a I) exp(-dt / (R_a C)).

A current step therefore gives an instantaneous ohmic drop ``N R dI`` followed by
a first-order settling with ``tau = R_a C`` (1.8 ms for the defaults).

Given a power command ``P`` the current solves ``N (E0 - v_a - R I) I = P`` with
the present ``v_a`` (smaller, stable root of the quadratic, written in the
cancellation-free form)

    I = 2 P/N / (E + sqrt(E^2 - 4 R P/N)),   E = E0 - v_a,

clamped to ``[0, I_max]``. If ``P`` exceeds what the stack can give at the present
``v_a`` (negative discriminant) the maximum-power current ``E / (2R)`` is used.
``I_max`` is the steady-state current at which the stack delivers its peak power.

Number of cells: a cell's steady-state power ``p = E0 I - (R + R_a) I^2`` peaks at
``E0^2 / (4 (R + R_a)) = 298.7 W`` (0.519 V, 576 A). ``N = 22`` is the smallest
stack that reaches the 6.5 kW peak (6.57 kW at its maximum-power point); the peak
power is reached at 516 A (0.573 V per cell, 12.6 V stack) and the 6 kW rating at
406 A (0.672 V per cell, 14.8 V stack).

Hydrogen (Faraday's law, two electrons per H2 molecule) with a purge loss:

    m_dot = (1 + f_purge) N I M_H2 / (2 F),

where ``f_purge`` is the fraction of the reacted hydrogen that is vented by the
anode purges (2 % by default, a usual figure for dead-ended anodes with periodic
purging). The stack efficiency on the lower heating value is

    eta = U I / (m_dot LHV)   (0 while no current flows),

and the cumulative consumption integrates ``m_dot`` exactly over each step.

References
----------
.. [1] J. Larminie and A. Dicks, *Fuel Cell Systems Explained*, 2nd ed., Wiley,
   2003, ch. 3 (equivalent circuit, charge double layer) and appendix 2
   (hydrogen use, Faraday's law).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba

from fcev_common.checks import kernel_from, param_in
from fcev_common.kernels import store_row

from .errors import CHECKS

__all__ = [
    'FARADAY_C_PER_MOL',
    'FuelCellParams',
    'FuelCellKernel',
    'FC_STATE',
    'FC_RC_VOLTAGE',
    'FC_H2_CONSUMED',
    'FC_OUTPUTS',
    'FC_OUT_VOLTAGE',
    'FC_OUT_CURRENT',
    'FC_OUT_POWER',
    'FC_OUT_H2_MASS_FLOW',
    'FC_OUT_H2_CONSUMED',
    'FC_OUT_EFFICIENCY',
    'cell_max_power_w',
    'steady_state_current_a',
    'fuel_cell_current',
    'fuel_cell_core',
    'fuel_cell_step',
]

#: Faraday constant [C/mol] (CODATA 2018, exact).
FARADAY_C_PER_MOL = 96485.33212

FC_STATE: tuple[str, ...] = ('rc_voltage', 'h2_consumed')
FC_RC_VOLTAGE, FC_H2_CONSUMED = range(2)

FC_OUTPUTS: tuple[str, ...] = (
    'stack_voltage',
    'current',
    'power',
    'h2_mass_flow',
    'h2_consumed',
    'efficiency',
)
(
    FC_OUT_VOLTAGE,
    FC_OUT_CURRENT,
    FC_OUT_POWER,
    FC_OUT_H2_MASS_FLOW,
    FC_OUT_H2_CONSUMED,
    FC_OUT_EFFICIENCY,
) = range(6)


class FuelCellKernel(NamedTuple):
    """Kernel parameters of the fuel cell (built by :meth:`FuelCellParams.kernel`)."""

    n_cells: float
    open_circuit_voltage_v: float
    ohmic_resistance_ohm: float
    activation_resistance_ohm: float
    time_constant_s: float
    peak_power_w: float
    max_current_a: float
    h2_kg_per_coulomb: float
    h2_lower_heating_value_j_per_kg: float


def cell_max_power_w(open_circuit_voltage_v: float, total_resistance_ohm: float) -> float:
    """Steady-state maximum power of one cell ``E0^2 / (4 (R + R_a))`` [W].

    Parameters
    ----------
    open_circuit_voltage_v : float
        Cell open-circuit voltage ``E0`` [V].
    total_resistance_ohm : float
        Ohmic plus activation resistance ``R + R_a`` [ohm].
    """
    return open_circuit_voltage_v**2 / (4.0 * total_resistance_ohm)


def steady_state_current_a(
    power_w: float, n_cells: int, open_circuit_voltage_v: float, total_resistance_ohm: float
) -> float:
    """Steady-state stack current that delivers ``power_w`` [A] (smaller root).

    Parameters
    ----------
    power_w : float
        Stack output power [W], at most ``n_cells * cell_max_power_w``.
    n_cells : int
        Cells in series [-].
    open_circuit_voltage_v : float
        Cell open-circuit voltage [V].
    total_resistance_ohm : float
        Ohmic plus activation resistance per cell [ohm].
    """
    p_cell = power_w / n_cells
    disc = max(open_circuit_voltage_v**2 - 4.0 * total_resistance_ohm * p_cell, 0.0)
    return 2.0 * p_cell / (open_circuit_voltage_v + math.sqrt(disc))


@CHECKS.parameter_set(
    'fuel_cell', ('peak_power_w', '>=', 'rated_power_w'), ('min_power_w', '<', 'rated_power_w')
)
class FuelCellParams:
    """PEM fuel cell system of site 1 (section ``fuel_cell``).

    Defaults from docs/models.md, Fuel cell (the study's cell equivalent circuit: 1.037 V,
    0.3 mohm, 0.6 mohm || 3 F; 6 kW rated, 6.5 kW peak). Rate limit, minimum power
    and purge fraction are documented engineering choices.

    Attributes
    ----------
    n_cells : int
        cells in series; 22 is the smallest stack reaching peak_power_w
    open_circuit_voltage_v : float
        cell open-circuit voltage E0 (study)
    ohmic_resistance_ohm : float
        cell ohmic resistance R (study)
    activation_resistance_ohm : float
        cell activation resistance R_a of the RC branch (study)
    double_layer_capacitance_f : float
        cell double-layer capacitance C of the RC branch (study)
    rated_power_w : float
        rated (continuous) stack power, upper bound of the ECU command (study)
    peak_power_w : float
        peak stack power; sets the current limit (study)
    min_power_w : float
        minimum (idle) power while the system runs, 5 % of rated
    power_rate_limit_w_per_s : float
        rate limit of the power command, up and down
    purge_fraction : float
        hydrogen vented by anode purges per reacted hydrogen
    h2_lower_heating_value_j_per_kg : float
        lower heating value of hydrogen (the study's 1.2e5 kJ/kg)
    h2_molar_mass_kg_per_mol : float
        molar mass of H2
    """

    n_cells: int = param_in(22, '-', 'an integer in [1, 1000]')
    open_circuit_voltage_v: float = param_in(1.037, 'V', 'a number in (0, 2]')
    ohmic_resistance_ohm: float = param_in(0.0003, 'ohm', 'a number in (0, 1]')
    activation_resistance_ohm: float = param_in(0.0006, 'ohm', 'a number in (0, 1]')
    double_layer_capacitance_f: float = param_in(3.0, 'F', 'a number in (0, 1e4]')
    rated_power_w: float = param_in(6000.0, 'W', 'a number in (0, 1e6]')
    peak_power_w: float = param_in(6500.0, 'W', 'a number in (0, 1e6]')
    min_power_w: float = param_in(300.0, 'W', 'a number in [0, 1e6]')
    power_rate_limit_w_per_s: float = param_in(1000.0, 'W/s', 'a number in (0, 1e7]')
    purge_fraction: float = param_in(0.02, '-', 'a number in [0, 1]')
    h2_lower_heating_value_j_per_kg: float = param_in(1.2e8, 'J/kg', 'a number in (0, 1e9]')
    h2_molar_mass_kg_per_mol: float = param_in(2.01588e-3, 'kg/mol', 'a number in (0, 1]')

    def validate(self) -> None:
        """Enough cells in series for the peak power (after the table's checks)."""
        p_cell = cell_max_power_w(self.open_circuit_voltage_v, self.total_resistance_ohm)
        CHECKS.number(
            self.n_cells,
            'fuel_cell.n_cells',
            '-',
            math.ceil(self.peak_power_w / p_cell),
            1000,
            integer=True,
            why=f'to reach fuel_cell.peak_power_w = {self.peak_power_w:g} W',
        )

    @property
    def total_resistance_ohm(self) -> float:
        """Steady-state cell resistance ``R + R_a`` [ohm]."""
        return self.ohmic_resistance_ohm + self.activation_resistance_ohm

    @property
    def time_constant_s(self) -> float:
        """Time constant of the RC branch ``R_a C`` [s]."""
        return self.activation_resistance_ohm * self.double_layer_capacitance_f

    @property
    def max_current_a(self) -> float:
        """Stack current limit: steady-state current at ``peak_power_w`` [A]."""
        return steady_state_current_a(
            self.peak_power_w, self.n_cells, self.open_circuit_voltage_v, self.total_resistance_ohm
        )

    def kernel(self) -> FuelCellKernel:
        """Kernel parameters for :func:`fuel_cell_step` / :func:`fuel_cell_core`."""
        return kernel_from(
            FuelCellKernel,
            self,
            h2_kg_per_coulomb=(1.0 + self.purge_fraction)
            * self.n_cells
            * self.h2_molar_mass_kg_per_mol
            / (2.0 * FARADAY_C_PER_MOL),
        )

    def steady_rc_voltage_v(self, power_w: float) -> float:
        """RC-branch voltage in steady state at stack power ``power_w`` [V]."""
        current = steady_state_current_a(
            power_w, self.n_cells, self.open_circuit_voltage_v, self.total_resistance_ohm
        )
        return self.activation_resistance_ohm * current


@numba.njit(cache=True)
def fuel_cell_current(k, rc_voltage_v, power_command_w):
    """Stack current that delivers the commanded power at the present RC voltage.

    Parameters
    ----------
    k : FuelCellKernel
        Kernel parameters.
    rc_voltage_v : float
        RC-branch voltage per cell ``v_a`` [V].
    power_command_w : float
        Commanded stack output power [W]; values <= 0 give zero current.

    Returns
    -------
    current : float
        Stack current [A], in ``[0, max_current_a]``.
    """
    if power_command_w <= 0.0:
        return 0.0
    p_cell = min(power_command_w, k.peak_power_w) / k.n_cells
    e = k.open_circuit_voltage_v - rc_voltage_v
    r = k.ohmic_resistance_ohm
    disc = e * e - 4.0 * r * p_cell
    if disc < 0.0 or e <= 0.0:
        current = max(e, 0.0) / (2.0 * r)
    else:
        current = 2.0 * p_cell / (e + math.sqrt(disc))
    return min(current, k.max_current_a)


@numba.njit(cache=True)
def fuel_cell_core(k, rc_voltage_v, h2_consumed_kg, power_command_w, dt):
    """One step of one stack: outputs at ``t_k`` and the state at ``t_k + dt``.

    Parameters
    ----------
    k : FuelCellKernel
        Kernel parameters.
    rc_voltage_v : float
        RC-branch voltage per cell at ``t_k`` [V].
    h2_consumed_kg : float
        Hydrogen consumed up to ``t_k`` [kg].
    power_command_w : float
        Stack power command for the step [W].
    dt : float
        Step [s].

    Returns
    -------
    voltage : float
        Stack terminal voltage [V].
    current : float
        Stack current [A].
    power : float
        Stack output power ``U I`` [W].
    h2_mass_flow : float
        Hydrogen mass flow including purge losses [kg/s].
    efficiency : float
        ``U I / (m_dot LHV)`` [-], 0 at zero current.
    rc_voltage_next : float
        RC-branch voltage at ``t_k + dt`` [V].
    h2_consumed_next : float
        Hydrogen consumed up to ``t_k + dt`` [kg].
    """
    current = fuel_cell_current(k, rc_voltage_v, power_command_w)
    voltage = k.n_cells * (
        k.open_circuit_voltage_v - rc_voltage_v - k.ohmic_resistance_ohm * current
    )
    power = voltage * current
    mdot = k.h2_kg_per_coulomb * current
    if mdot > 0.0:
        efficiency = power / (mdot * k.h2_lower_heating_value_j_per_kg)
    else:
        efficiency = 0.0
    v_inf = k.activation_resistance_ohm * current
    rc_next = v_inf + (rc_voltage_v - v_inf) * math.exp(-dt / k.time_constant_s)
    return voltage, current, power, mdot, efficiency, rc_next, h2_consumed_kg + mdot * dt


@numba.njit(cache=True)
def fuel_cell_step(k, state, power_command_w, dt, out):
    """Step a batch of stacks (outputs at ``t_k``, state advanced to ``t_k + dt``).

    Parameters
    ----------
    k : FuelCellKernel
        Kernel parameters.
    state : ndarray, shape (batch, len(FC_STATE))
        ``[rc_voltage [V], h2_consumed [kg]]``, updated in place.
    power_command_w : ndarray, shape (batch,)
        Stack power command [W].
    dt : float
        Step [s].
    out : ndarray, shape (batch, len(FC_OUTPUTS))
        Receives the outputs (columns ``FC_OUT_*``).
    """
    for b in range(state.shape[0]):
        h2_consumed = state[b, FC_H2_CONSUMED]
        u, i, p, mdot, eff, rc_next, h2_next = fuel_cell_core(
            k, state[b, FC_RC_VOLTAGE], h2_consumed, power_command_w[b], dt
        )
        store_row(out, b, (u, i, p, mdot, h2_consumed, eff))  # FC_OUTPUTS
        store_row(state, b, (rc_next, h2_next))  # FC_STATE

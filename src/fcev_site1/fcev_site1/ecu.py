# SPDX-License-Identifier: Apache-2.0
"""Energy management (ECU) of site 1: power-following fuel cell command with SOC hold.

Notes
-----
With the received power request ``p_req`` (electrical demand of the motors) and
the battery state of charge ``SOC``, the ECU sets the fuel cell power target

    P_target = P_min                                   if p_req < 0 (regeneration)
             = p_req + k_soc (SOC_target - SOC)        otherwise,

clamps it to ``[P_min, P_rated]`` (the command, published as ``power_command``)
and rate-limits it into the set-point the stack follows,

    P_set(k) = P_set(k-1) + clip(P_cmd(k) - P_set(k-1), -r dt, r dt).

``k_soc`` [W per unit SOC] makes the fuel cell charge the battery below the target
and relieve it above (50 kW per unit, i.e. 500 W per SOC percent, by default).
The battery supplies or absorbs the rest ``p_req - P_fc`` within its current limits
(:mod:`fcev_site1.battery`); regeneration therefore goes to the battery while the
fuel cell idles at ``P_min``. Whatever the two sources cannot deliver is the
unserved power ``p_req - (P_fc + P_bat)`` of the site composite.
"""

from __future__ import annotations

from typing import NamedTuple

import numba

from fcev_common.checks import kernel_from, param_in

from .errors import CHECKS
from .fuel_cell import FuelCellParams

__all__ = [
    'EcuParams',
    'EcuKernel',
    'ECU_STATE',
    'ECU_SETPOINT',
    'ECU_OUTPUTS',
    'ECU_OUT_COMMAND',
    'ECU_OUT_SETPOINT',
    'ecu_core',
    'ecu_step',
]

ECU_STATE: tuple[str, ...] = ('fc_power_setpoint',)
ECU_SETPOINT = 0

ECU_OUTPUTS: tuple[str, ...] = ('fc_power_command', 'fc_power_setpoint')
ECU_OUT_COMMAND, ECU_OUT_SETPOINT = range(2)


class EcuKernel(NamedTuple):
    """Kernel parameters of the ECU (built by :meth:`EcuParams.kernel`)."""

    soc_target: float
    soc_gain_w: float
    fc_min_power_w: float
    fc_rated_power_w: float
    fc_rate_limit_w_per_s: float


@CHECKS.parameter_set('ecu')
class EcuParams:
    """Power-following energy management of site 1 (section ``ecu``).

    The fuel-cell bounds and rate limit are properties of the fuel cell system
    (section ``fuel_cell``); :meth:`kernel` combines both.

    Attributes
    ----------
    soc_target : float
        battery SOC the correction holds
    soc_gain_w : float
        SOC-holding gain k_soc, fuel cell power per unit SOC error
    """

    soc_target: float = param_in(0.6, '-', 'a number in (0, 1)')
    soc_gain_w: float = param_in(50000.0, 'W', 'a number in [0, 1e7]')

    def kernel(self, fuel_cell: FuelCellParams) -> EcuKernel:
        """Kernel parameters for :func:`ecu_step` / :func:`ecu_core`.

        Parameters
        ----------
        fuel_cell : FuelCellParams
            Fuel cell system whose ``min_power_w``, ``rated_power_w`` and
            ``power_rate_limit_w_per_s`` bound the command.
        """
        return kernel_from(
            EcuKernel,
            self,
            ('fc_', fuel_cell),
            fc_rate_limit_w_per_s=fuel_cell.power_rate_limit_w_per_s,
        )


@numba.njit(cache=True)
def ecu_core(k, setpoint_w, power_request_w, soc, dt):
    """Fuel cell command and rate-limited set-point for one step.

    Parameters
    ----------
    k : EcuKernel
        Kernel parameters.
    setpoint_w : float
        Set-point of the previous step [W].
    power_request_w : float
        Received electrical power request ``p_req`` [W], < 0 when regenerating.
    soc : float
        Battery state of charge [-].
    dt : float
        Step [s].

    Returns
    -------
    command : float
        Command clamped to ``[P_min, P_rated]``, before the rate limit [W].
    setpoint : float
        Rate-limited set-point the stack follows this step [W].
    """
    if power_request_w < 0.0:
        target = k.fc_min_power_w
    else:
        target = power_request_w + k.soc_gain_w * (k.soc_target - soc)
    command = min(max(target, k.fc_min_power_w), k.fc_rated_power_w)
    step = k.fc_rate_limit_w_per_s * dt
    setpoint = setpoint_w + min(max(command - setpoint_w, -step), step)
    return command, setpoint


@numba.njit(cache=True)
def ecu_step(k, state, power_request_w, soc, dt, out):
    """Step a batch of ECUs.

    Parameters
    ----------
    k : EcuKernel
        Kernel parameters.
    state : ndarray, shape (batch, len(ECU_STATE))
        ``[fc_power_setpoint [W]]``, updated in place to this step's set-point.
    power_request_w : ndarray, shape (batch,)
        Received power request [W].
    soc : ndarray, shape (batch,)
        Battery state of charge [-].
    dt : float
        Step [s].
    out : ndarray, shape (batch, len(ECU_OUTPUTS))
        Receives command and set-point [W].
    """
    for b in range(state.shape[0]):
        command, setpoint = ecu_core(k, state[b, ECU_SETPOINT], power_request_w[b], soc[b], dt)
        out[b, ECU_OUT_COMMAND] = command
        out[b, ECU_OUT_SETPOINT] = setpoint
        state[b, ECU_SETPOINT] = setpoint

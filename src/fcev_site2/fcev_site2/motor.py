# SPDX-License-Identifier: Apache-2.0
"""Quasi-steady-state model of the four in-wheel e-motors of site 2.

Every function works on one motor (per-motor torque and power) or on the sum
of identical motors; the site kernel splits the total torque demand equally,
so the four motors share one operating point.

Notes
-----
Torque/power envelope (peak, used for transient operation): the motor holds
its maximum torque ``T_max = P_peak / w_base`` up to the base speed ``w_base``
and its peak power above it; above the maximum speed it gives no torque:

    T_lim(w) = T_max                 for 0 <= w <= w_base
             = P_peak / w            for w_base < w < w_max
             = 0                     for w >= w_max

The same envelope limits motoring and generating torque.

Losses follow the analytic model of Larminie & Lowry [1], section 7.2,

    P_loss = k_c T^2 + k_i w + k_w w^3 + C_0,

copper, iron, windage and constant losses. The coefficients are scaled from the
rated point (rated torque ``T_r = P_rated / w_base`` at ``w_base``, rated
efficiency ``eta_r``): the loss at the rated point ``P_loss,r = P_rated (1/eta_r - 1)``
is split into the four terms by documented shares, so the model reproduces
``eta_r`` exactly at the rated point. The efficiency of an operating point with
mechanical power ``P_m = T w`` is

    eta = P_m / (P_m + P_loss)           motoring (P_m > 0)
    eta = (|P_m| - P_loss) / |P_m|       generating (P_m < 0)

clipped to ``[eta_min, eta_max]``; at zero mechanical power it is ``eta_min``.
The electrical power is ``P_e = P_m / eta`` when motoring and ``P_e = P_m eta``
when generating (positive: drawn from the DC bus).

References
----------
.. [1] J. Larminie and J. Lowry, *Electric Vehicle Technology Explained*,
   2nd ed., Wiley, 2012, ch. 7.2 "Electric machine losses and efficiency".
"""

from __future__ import annotations

import numba

__all__ = [
    'loss_coefficients',
    'motor_torque_limit',
    'motor_power_loss',
    'motor_efficiency',
    'motor_electrical_power',
    'kernel_efficiency',
    'motors_power',
]


def loss_coefficients(
    rated_power_w: float,
    base_speed_rad_s: float,
    rated_efficiency: float,
    copper_loss_share: float,
    iron_loss_share: float,
    windage_loss_share: float,
) -> tuple[float, float, float, float]:
    """Coefficients of the analytic loss model scaled from the rated point.

    Parameters
    ----------
    rated_power_w : float
        Rated (continuous) mechanical power of one motor [W].
    base_speed_rad_s : float
        Base speed, where the rated torque meets the rated power [rad/s].
    rated_efficiency : float
        Efficiency at the rated point [-].
    copper_loss_share, iron_loss_share, windage_loss_share : float
        Shares of the rated-point loss in the copper, iron and windage terms [-];
        the remainder ``1 - sum`` is the constant loss.

    Returns
    -------
    k_copper : float
        Copper loss coefficient [W/(N·m)^2].
    k_iron : float
        Iron loss coefficient [W/(rad/s)].
    k_windage : float
        Windage loss coefficient [W/(rad/s)^3].
    constant_loss_w : float
        Constant loss [W].

    Notes
    -----
    ``P_loss,r = P_rated (1/eta_r - 1)``; ``k_c = s_c P_loss,r / T_r^2``,
    ``k_i = s_i P_loss,r / w_b``, ``k_w = s_w P_loss,r / w_b^3``,
    ``C_0 = (1 - s_c - s_i - s_w) P_loss,r`` with ``T_r = P_rated / w_b``.
    """
    loss_rated_w = rated_power_w * (1.0 / rated_efficiency - 1.0)
    rated_torque_nm = rated_power_w / base_speed_rad_s
    k_copper = copper_loss_share * loss_rated_w / rated_torque_nm**2
    k_iron = iron_loss_share * loss_rated_w / base_speed_rad_s
    k_windage = windage_loss_share * loss_rated_w / base_speed_rad_s**3
    constant_share = max(0.0, 1.0 - copper_loss_share - iron_loss_share - windage_loss_share)
    return k_copper, k_iron, k_windage, constant_share * loss_rated_w


@numba.njit(cache=True)
def motor_torque_limit(speed_rad_s, max_torque_nm, peak_power_w, max_speed_rad_s):
    """Torque limit of one motor at a shaft speed (peak envelope).

    Parameters
    ----------
    speed_rad_s : float
        Shaft speed [rad/s], >= 0.
    max_torque_nm : float
        Maximum torque below the base speed [N·m].
    peak_power_w : float
        Peak mechanical power [W].
    max_speed_rad_s : float
        Maximum shaft speed [rad/s].

    Returns
    -------
    torque_limit_nm : float
        Largest torque magnitude available, motoring or generating [N·m].
    """
    w = abs(speed_rad_s)
    if w >= max_speed_rad_s:
        return 0.0
    if w * max_torque_nm <= peak_power_w:
        return max_torque_nm
    return peak_power_w / w


@numba.njit(cache=True)
def motor_power_loss(torque_nm, speed_rad_s, k_copper, k_iron, k_windage, constant_loss_w):
    """Power loss of one motor, ``k_c T^2 + k_i w + k_w w^3 + C_0`` [W].

    Parameters
    ----------
    torque_nm : float
        Shaft torque of one motor [N·m].
    speed_rad_s : float
        Shaft speed [rad/s].
    k_copper, k_iron, k_windage, constant_loss_w : float
        Loss coefficients, see :func:`loss_coefficients`.

    Returns
    -------
    power_loss_w : float
        Loss [W].
    """
    w = abs(speed_rad_s)
    return k_copper * torque_nm * torque_nm + k_iron * w + k_windage * w * w * w + constant_loss_w


@numba.njit(cache=True)
def motor_efficiency(
    torque_nm,
    speed_rad_s,
    k_copper,
    k_iron,
    k_windage,
    constant_loss_w,
    efficiency_min,
    efficiency_max,
):
    """Efficiency of one motor's operating point [-].

    Parameters
    ----------
    torque_nm : float
        Shaft torque of one motor [N·m]; + motoring, - generating.
    speed_rad_s : float
        Shaft speed [rad/s], >= 0.
    k_copper, k_iron, k_windage, constant_loss_w : float
        Loss coefficients, see :func:`loss_coefficients`.
    efficiency_min, efficiency_max : float
        Clipping range of the efficiency [-].

    Returns
    -------
    efficiency : float
        ``P_m/(P_m + P_loss)`` motoring, ``(|P_m| - P_loss)/|P_m|`` generating,
        clipped to ``[efficiency_min, efficiency_max]``; ``efficiency_min`` at
        zero mechanical power [-].
    """
    p_mech = torque_nm * speed_rad_s
    if p_mech == 0.0:
        return efficiency_min
    p_loss = motor_power_loss(torque_nm, speed_rad_s, k_copper, k_iron, k_windage, constant_loss_w)
    if p_mech > 0.0:
        eta = p_mech / (p_mech + p_loss)
    else:
        eta = (-p_mech - p_loss) / (-p_mech)
    return min(max(eta, efficiency_min), efficiency_max)


@numba.njit(cache=True)
def motor_electrical_power(mechanical_power_w, efficiency):
    """Electrical power from mechanical power and efficiency [W].

    Parameters
    ----------
    mechanical_power_w : float
        Shaft power [W]; + motoring, - generating.
    efficiency : float
        Operating-point efficiency [-], in (0, 1].

    Returns
    -------
    electrical_power_w : float
        ``P_m / eta`` motoring, ``P_m eta`` generating; + drawn from the bus [W].
    """
    if mechanical_power_w >= 0.0:
        return mechanical_power_w / efficiency
    return mechanical_power_w * efficiency


@numba.njit(cache=True, _nrt=False)
def kernel_efficiency(k, torque_nm, speed_rad_s):
    """:func:`motor_efficiency` of one motor of the kernel ``k`` at ``torque_nm`` [N·m]
    and ``speed_rad_s`` [rad/s].

    ``k`` is any kernel NamedTuple with the fields ``k_copper``, ``k_iron``,
    ``k_windage``, ``constant_loss_w``, ``efficiency_min`` and ``efficiency_max`` (the
    site's model, a motor rig's bench motors).
    """
    return motor_efficiency(
        torque_nm,
        speed_rad_s,
        k.k_copper,
        k.k_iron,
        k.k_windage,
        k.constant_loss_w,
        k.efficiency_min,
        k.efficiency_max,
    )


@numba.njit(cache=True, _nrt=False)
def motors_power(k, torque_nm, speed_rad_s):
    """The ``k.n_motors`` identical motors of the kernel ``k`` (see
    :func:`kernel_efficiency`) sharing the total torque ``torque_nm`` [N·m] at the shaft
    speed ``speed_rad_s`` [rad/s]: efficiency [-], total shaft power ``T w`` [W] and
    total electrical power [W, + drawn from the bus]."""
    eta = kernel_efficiency(k, torque_nm / k.n_motors, speed_rad_s)
    p_mech = torque_nm * speed_rad_s
    return eta, p_mech, motor_electrical_power(p_mech, eta)

# SPDX-License-Identifier: Apache-2.0
"""Driver of site 1: PI plus feed-forward speed controller giving the torque demand.

Notes
-----
The driver follows the cycle's reference speed ``v_ref`` using the (received or
estimated) vehicle speed ``v`` and produces the total motor torque demand
``T_soll`` [N m] (negative: braking request; site 2 splits it between regeneration
and the friction brakes).

Feed-forward from the driver's nominal vehicle (docs/models.md, Vehicle), with the
reference acceleration ``a_ref = (v_ref(t_{k+1}) - v_ref(t_k)) / dt``:

    F_ff = m delta a_ref + m g f [v_ref > 0] + 1/2 rho C_d A v_ref^2,
    T_ff = F_ff r / (i eta_t)   if F_ff >= 0,   F_ff r eta_t / i   otherwise,

(the transmission efficiency acts as in the vehicle model,
``F = T i eta_t^(+-1) / r``). PI on the speed error ``e = v_ref - v``:

    T = T_ff + K_p e + K_i z,   z(t + dt) = z(t) + e dt,

saturated to ``[-T_brake, T_drive(v)]`` where ``T_drive`` is the peak envelope of
the ``n`` motors at the motor speed ``w = v i / r``: constant torque
``P_peak / w_base`` up to the base speed, constant power ``P_peak / w`` above,
none beyond ``w_max``. Braking is bounded by the brake capacity ``T_brake``
(friction plus regeneration), not by the motors. Anti-windup by conditional
integration: the integrator holds while the output is saturated and the error
would drive it further into saturation. At standstill (``v_ref`` = 0 now and
next, ``v`` <= ``v_stop``) the demand is 0 and the integrator is reset, so the
car neither creeps nor holds a negative torque.
"""

from __future__ import annotations

from typing import NamedTuple

import numba

from fcev_common.checks import kernel_from, param_in
from fcev_common.kernels import store_row

from .errors import CHECKS

__all__ = [
    'DriverParams',
    'DriverKernel',
    'DRIVER_STATE',
    'DRIVER_INTEGRAL',
    'DRIVER_OUTPUTS',
    'DRIVER_OUT_TORQUE_DEMAND',
    'DRIVER_OUT_REFERENCE_SPEED',
    'DRIVER_OUT_FEEDBACK_SPEED',
    'DRIVER_OUT_FEEDFORWARD_TORQUE',
    'drive_torque_limit',
    'feedforward_torque',
    'driver_core',
    'driver_step',
]

DRIVER_STATE: tuple[str, ...] = ('speed_error_integral',)
DRIVER_INTEGRAL = 0

DRIVER_OUTPUTS: tuple[str, ...] = (
    'torque_demand',
    'reference_speed',
    'feedback_speed',
    'feedforward_torque',
)
(
    DRIVER_OUT_TORQUE_DEMAND,
    DRIVER_OUT_REFERENCE_SPEED,
    DRIVER_OUT_FEEDBACK_SPEED,
    DRIVER_OUT_FEEDFORWARD_TORQUE,
) = range(4)


class DriverKernel(NamedTuple):
    """Kernel parameters of the driver (built by :meth:`DriverParams.kernel`)."""

    inertial_mass_kg: float
    rolling_force_n: float
    drag_factor_n_per_mps2: float
    tyre_radius_m: float
    transmission_ratio: float
    transmission_efficiency: float
    n_motors: float
    motor_peak_power_w: float
    motor_base_speed_rad_s: float
    motor_max_speed_rad_s: float
    brake_torque_limit_nm: float
    kp_nm_per_mps: float
    ki_nm_per_m: float
    standstill_speed_mps: float


@CHECKS.parameter_set('driver', ('motor_max_speed_rad_s', '>', 'motor_base_speed_rad_s'))
class DriverParams:
    """Driver of site 1 (section ``driver``).

    Nominal vehicle data are the defaults of docs/models.md, Vehicle; the motor
    envelope is the ``default`` preset (4 x 25 kW peak, WLTC-capable). The
    ``paper_literal`` preset sets ``motor_peak_power_w`` to the study's 2.5 kW.

    Attributes
    ----------
    vehicle_mass_kg : float
        nominal vehicle mass
    rotational_mass_factor : float
        rotational mass factor delta
    rolling_resistance_coefficient : float
        rolling resistance coefficient f
    drag_coefficient : float
        aerodynamic drag coefficient C_d
    frontal_area_m2 : float
        frontal area A
    air_density_kg_per_m3 : float
        air density rho
    gravity_m_per_s2 : float
        gravitational acceleration g
    tyre_radius_m : float
        tyre radius r
    transmission_ratio : float
        transmission ratio i (motor to wheel)
    transmission_efficiency : float
        transmission efficiency eta_t
    n_motors : int
        number of in-wheel motors
    motor_peak_power_w : float
        peak power of one motor (default 25 kW; paper_literal 2.5 kW)
    motor_base_speed_rad_s : float
        motor base speed; peak torque = motor_peak_power_w / base speed
    motor_max_speed_rad_s : float
        maximum motor speed (no drive torque beyond)
    brake_torque_limit_nm : float
        largest braking demand (regeneration plus friction brakes) at the motor shafts
    kp_nm_per_mps : float
        proportional gain K_p
    ki_nm_per_m : float
        integral gain K_i
    standstill_speed_mps : float
        speed below which the car counts as standing
    """

    vehicle_mass_kg: float = param_in(1600.0, 'kg', 'a number in (0, 1e5]')
    rotational_mass_factor: float = param_in(1.05, '-', 'a number in [1, 3]')
    rolling_resistance_coefficient: float = param_in(0.01, '-', 'a number in [0, 1]')
    drag_coefficient: float = param_in(0.35, '-', 'a number in [0, 5]')
    frontal_area_m2: float = param_in(2.8, 'm^2', 'a number in (0, 50]')
    air_density_kg_per_m3: float = param_in(1.2, 'kg/m^3', 'a number in (0, 10]')
    gravity_m_per_s2: float = param_in(9.81, 'm/s^2', 'a number in (0, 100]')
    tyre_radius_m: float = param_in(0.3, 'm', 'a number in (0, 5]')
    transmission_ratio: float = param_in(1.0, '-', 'a number in (0, 100]')
    transmission_efficiency: float = param_in(0.92, '-', 'a number in (0, 1]')
    n_motors: int = param_in(4, '-', 'an integer in [1, 16]')
    motor_peak_power_w: float = param_in(25000.0, 'W', 'a number in (0, 1e6]')
    motor_base_speed_rad_s: float = param_in(80.0, 'rad/s', 'a number in (0, 1e4]')
    motor_max_speed_rad_s: float = param_in(150.0, 'rad/s', 'a number in (0, 1e4]')
    brake_torque_limit_nm: float = param_in(5000.0, 'N*m', 'a number in (0, 1e6]')
    kp_nm_per_mps: float = param_in(300.0, 'N*m/(m/s)', 'a number in [0, 1e6]')
    ki_nm_per_m: float = param_in(30.0, 'N*m/m', 'a number in [0, 1e6]')
    standstill_speed_mps: float = param_in(0.1, 'm/s', 'a number in [0, 5]')

    def kernel(self) -> DriverKernel:
        """Kernel parameters for :func:`driver_step` / :func:`driver_core`."""
        m = self.vehicle_mass_kg
        return kernel_from(
            DriverKernel,
            self,
            inertial_mass_kg=m * self.rotational_mass_factor,
            rolling_force_n=m * self.gravity_m_per_s2 * self.rolling_resistance_coefficient,
            drag_factor_n_per_mps2=0.5
            * self.air_density_kg_per_m3
            * self.drag_coefficient
            * self.frontal_area_m2,
        )


@numba.njit(cache=True)
def drive_torque_limit(k, speed_mps):
    """Total drive-torque limit of the motors at a vehicle speed [N m].

    Parameters
    ----------
    k : DriverKernel
        Kernel parameters.
    speed_mps : float
        Vehicle speed [m/s] (negative values count as 0).
    """
    w = max(speed_mps, 0.0) * k.transmission_ratio / k.tyre_radius_m
    if w >= k.motor_max_speed_rad_s:
        return 0.0
    if w <= k.motor_base_speed_rad_s:
        per_motor = k.motor_peak_power_w / k.motor_base_speed_rad_s
    else:
        per_motor = k.motor_peak_power_w / w
    return k.n_motors * per_motor


@numba.njit(cache=True)
def feedforward_torque(k, v_ref_now, v_ref_next, dt):
    """Feed-forward motor torque of the nominal vehicle [N m].

    Parameters
    ----------
    k : DriverKernel
        Kernel parameters.
    v_ref_now, v_ref_next : float
        Reference speed at ``t_k`` and ``t_{k+1}`` [m/s].
    dt : float
        Step [s].
    """
    a_ref = (v_ref_next - v_ref_now) / dt
    force = k.inertial_mass_kg * a_ref + k.drag_factor_n_per_mps2 * v_ref_now * v_ref_now
    if v_ref_now > 0.0 or v_ref_next > 0.0:
        force += k.rolling_force_n
    if force >= 0.0:
        return force * k.tyre_radius_m / (k.transmission_ratio * k.transmission_efficiency)
    return force * k.tyre_radius_m * k.transmission_efficiency / k.transmission_ratio


@numba.njit(cache=True)
def driver_core(k, integral_m, v_ref_now, v_ref_next, speed_mps, dt):
    """Torque demand for one step and the next integrator state.

    Parameters
    ----------
    k : DriverKernel
        Kernel parameters.
    integral_m : float
        Integral of the speed error at ``t_k`` [m].
    v_ref_now, v_ref_next : float
        Reference speed at ``t_k`` and ``t_{k+1}`` [m/s].
    speed_mps : float
        Received (or estimated) vehicle speed [m/s].
    dt : float
        Step [s].

    Returns
    -------
    torque_demand : float
        Total motor torque demand ``T_soll`` [N m].
    feedforward : float
        Feed-forward part [N m].
    integral_next : float
        Integrator state at ``t_{k+1}`` [m].
    """
    if v_ref_now <= 0.0 and v_ref_next <= 0.0 and speed_mps <= k.standstill_speed_mps:
        return 0.0, 0.0, 0.0
    t_ff = feedforward_torque(k, v_ref_now, v_ref_next, dt)
    error = v_ref_now - speed_mps
    raw = t_ff + k.kp_nm_per_mps * error + k.ki_nm_per_m * integral_m
    t_max = drive_torque_limit(k, speed_mps)
    t_min = -k.brake_torque_limit_nm
    torque = min(max(raw, t_min), t_max)
    if (raw > t_max and error > 0.0) or (raw < t_min and error < 0.0):
        integral_next = integral_m
    else:
        integral_next = integral_m + error * dt
    return torque, t_ff, integral_next


@numba.njit(cache=True)
def driver_step(k, state, v_ref_now, v_ref_next, speed_mps, dt, out):
    """Step a batch of drivers.

    Parameters
    ----------
    k : DriverKernel
        Kernel parameters.
    state : ndarray, shape (batch, len(DRIVER_STATE))
        ``[speed_error_integral [m]]``, updated in place.
    v_ref_now, v_ref_next : ndarray, shape (batch,)
        Reference speed at ``t_k`` and ``t_{k+1}`` [m/s].
    speed_mps : ndarray, shape (batch,)
        Received vehicle speed [m/s].
    dt : float
        Step [s].
    out : ndarray, shape (batch, len(DRIVER_OUTPUTS))
        Receives the outputs (columns ``DRIVER_OUT_*``).
    """
    for b in range(state.shape[0]):
        torque, t_ff, integral_next = driver_core(
            k, state[b, DRIVER_INTEGRAL], v_ref_now[b], v_ref_next[b], speed_mps[b], dt
        )
        store_row(out, b, (torque, v_ref_now[b], speed_mps[b], t_ff))  # DRIVER_OUTPUTS
        state[b, DRIVER_INTEGRAL] = integral_next

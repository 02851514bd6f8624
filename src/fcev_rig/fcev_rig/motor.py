# SPDX-License-Identifier: Apache-2.0
"""In-wheel e-motors on a dynamometer: torque actuator, the bench's own motors, sensor.

Notes
-----
The rig receives at its step ``k`` the total torque set-point ``c_k`` [N*m] (the sum of
the per-motor set-points; the ``n`` motors are identical and share it equally) and the
shaft speed ``w_k`` [rad/s] its dynamometer is to hold (the site's vehicle model runs
the road load and the inertia; the dynamometer follows its speed, ideally). It measures
what its motors deliver. Three parts:

1. Actuator (inverter and current control): the exact rate-limited first-order lag of
   :func:`fcev_rig.model.actuator_core` on the total torque, time constant ``tau``,
   rate limit ``n r`` for a per-motor limit ``r`` [N*m/s], then clipped to the bench's
   envelope ``|T| <= n T_lim(w_k)`` (:func:`fcev_site2.motor.motor_torque_limit`).
2. Motors: the loss model of :mod:`fcev_site2.motor` with the bench's own
   :class:`~fcev_site2.params.MotorParams` (e.g. ``motor.rated_efficiency`` 5 % below
   the site's model), at the torque ``T_{k+1}`` at the end of the step and the speed
   ``w_k``: ``P_e = n P_e,1(T_{k+1} / n, w_k)``, + drawn from the DC bus. With
   ``tau = 0``, an unbounded rate and the site's motors the rig draws what the site's
   model would for the same torque and speed.
3. Sensor (:class:`MotorSensor`, the node only): Gaussian noise on each motor's torque
   and speed and on the electrical power (seeded), then quantisation to the given steps.
   The offline engine runs parts 1 and 2 (noise off).

Rig outputs are the fields of ``fcev_common.rig_seam.COMPONENTS['motor']`` in order:
total torque [N*m], shaft speed [rad/s], electrical power [W].

References
----------
.. [1] J. Larminie and J. Lowry, *Electric Vehicle Technology Explained*, 2nd ed.,
   Wiley, 2012, ch. 7.2 (machine losses).
.. [2] K. Ogata, *Modern Control Engineering*, 5th ed., Prentice Hall, 2010, ch. 5
   (first-order systems).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numba
import numpy as np

from fcev_common.checks import param
from fcev_common.kernels import store_row
from fcev_common.rig_seam import COMPONENTS
from fcev_site2.motor import motor_torque_limit, motors_power
from fcev_site2.params import MotorKernel, MotorParams

from .errors import CHECKS
from .model import ActuatorKernel, SectionedParams, actuator_core

__all__ = [
    'MOTOR_RIG_COMMAND',
    'MOTOR_RIG_OUTPUTS',
    'MOTOR_RIG_STATE',
    'MotorActuatorParams',
    'MotorRigKernel',
    'MotorRigParams',
    'MotorSensor',
    'MotorSensorParams',
    'motor_rig_core',
    'motor_rig_step',
]

#: Rig state columns: total shaft torque delivered [N*m].
MOTOR_RIG_STATE: tuple[str, ...] = ('torque',)
#: Rig output columns: the measured fields of the motor component.
MOTOR_RIG_OUTPUTS: tuple[str, ...] = COMPONENTS['motor'].fields
#: Command columns: total torque set-point [N*m], dynamometer speed [rad/s].
MOTOR_RIG_COMMAND: tuple[str, ...] = ('torque_setpoint', 'speed_setpoint')


class MotorRigKernel(NamedTuple):
    """Kernel parameters of the motor rig (built by :meth:`MotorRigParams.kernel`)."""

    actuator: ActuatorKernel
    motor: MotorKernel


@dataclass(frozen=True)
class MotorActuatorParams:
    """Torque response of each motor on the bench (section ``actuator``)."""

    lag_s: float = param(
        0.02, 's', 0.0, 60.0, 'time constant of the first-order torque response; 0: none'
    )
    rate_limit_nm_per_s: float = param(
        5000.0,
        'N*m/s',
        0.0,
        1.0e9,
        'rate limit of the torque of each motor, up and down',
        low_open=True,
    )

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'actuator')


@dataclass(frozen=True)
class MotorSensorParams:
    """Sensors of the motor bench (section ``sensor``); zero noise and steps: ideal."""

    torque_noise_nm: float = param(
        0.0, 'N*m', 0.0, 1000.0, 'standard deviation of each motor torque'
    )
    speed_noise_rad_s: float = param(
        0.0, 'rad/s', 0.0, 100.0, 'standard deviation of each motor speed'
    )
    power_noise_w: float = param(0.0, 'W', 0.0, 1.0e5, 'standard deviation of the electrical power')
    torque_quantum_nm: float = param(0.0, 'N*m', 0.0, 100.0, 'torque resolution; 0: none')
    speed_quantum_rad_s: float = param(0.0, 'rad/s', 0.0, 10.0, 'speed resolution; 0: none')
    power_quantum_w: float = param(0.0, 'W', 0.0, 1.0e4, 'power resolution; 0: none')
    seed: int = param(1, '-', 0, 2**31 - 1, 'seed of the sensor noise', integer=True)

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'sensor')


@dataclass(frozen=True)
class MotorRigParams(SectionedParams):
    """All parameters of a motor rig: actuator, sensor and the bench's own motors.

    The ``motor`` section is the bench's motors (:class:`fcev_site2.params.MotorParams`),
    independent of the model the site would run: ``motor.rated_efficiency: 0.874`` is a
    bench 5 % less efficient at its rated point than the site's model (0.92), whose
    losses there are 66 % larger.
    """

    SECTIONS: ClassVar[dict[str, type]] = {
        'actuator': MotorActuatorParams,
        'sensor': MotorSensorParams,
        'motor': MotorParams,
    }

    actuator: MotorActuatorParams = field(default_factory=MotorActuatorParams)
    sensor: MotorSensorParams = field(default_factory=MotorSensorParams)
    motor: MotorParams = field(default_factory=MotorParams)

    def kernel(self) -> MotorRigKernel:
        """Kernel parameters for :func:`motor_rig_step` / :func:`motor_rig_core`."""
        rate_limit = self.motor.n_motors * self.actuator.rate_limit_nm_per_s
        return MotorRigKernel(
            actuator=ActuatorKernel(self.actuator.lag_s, rate_limit), motor=self.motor.kernel()
        )

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State at ``t = 0``: no torque; ``(batch, len(MOTOR_RIG_STATE))``."""
        return np.zeros((int(batch), len(MOTOR_RIG_STATE)))

    def initial_command(self, batch: int = 1) -> np.ndarray:
        """Command held before the first one arrives: no torque, standstill,
        ``(batch, len(MOTOR_RIG_COMMAND))``."""
        return np.zeros((int(batch), len(MOTOR_RIG_COMMAND)))

    def sensor_model(self) -> MotorSensor:
        """The bench's data acquisition (:class:`MotorSensor`)."""
        return MotorSensor(self.sensor, self.motor.n_motors)


@numba.njit(cache=True)
def motor_rig_core(k, torque_nm, command_nm, speed_rad_s, dt):
    """One motor rig step: the measured outputs (ideal sensor) and the next state.

    Parameters
    ----------
    k : MotorRigKernel
        Kernel parameters.
    torque_nm : float
        Total torque delivered at the start of the step [N*m].
    command_nm : float
        Total torque set-point held over the step [N*m], + motoring.
    speed_rad_s : float
        Shaft speed the dynamometer holds [rad/s].
    dt : float
        Step [s].

    Returns
    -------
    torque, speed, electrical_power : float
        Outputs at step ``k`` (:data:`MOTOR_RIG_OUTPUTS`): total torque at the end of the
        step [N*m], speed [rad/s], electrical power [W, + from the bus].
    torque_next : float
        State at ``t_k + dt`` [N*m].
    """
    m = k.motor
    limit = m.n_motors * motor_torque_limit(
        speed_rad_s, m.max_torque_nm, m.peak_power_w, m.max_speed_rad_s
    )
    torque_next = actuator_core(k.actuator, torque_nm, command_nm, dt)
    torque_next = min(max(torque_next, -limit), limit)
    _eta, _p_mech, p_elec = motors_power(m, torque_next, speed_rad_s)
    return torque_next, speed_rad_s, p_elec, torque_next


@numba.njit(cache=True)
def motor_rig_step(k, state, command, dt, out):
    """Step a batch of motor rigs by ``dt`` [s]: :func:`motor_rig_core` on each row of
    ``state`` (``MOTOR_RIG_STATE`` columns, updated in place) with the row of ``command``
    received for the step (``MOTOR_RIG_COMMAND`` columns); the outputs go to the row of
    ``out`` (``MOTOR_RIG_OUTPUTS`` columns)."""
    for b in range(state.shape[0]):
        t, w, p_e, t_next = motor_rig_core(k, state[b, 0], command[b, 0], command[b, 1], dt)
        store_row(out, b, (t, w, p_e))  # MOTOR_RIG_OUTPUTS
        state[b, 0] = t_next  # MOTOR_RIG_STATE


class MotorSensor:
    """Noise and quantisation of the motor bench's measurement (seeded, deterministic).

    Parameters
    ----------
    params : MotorSensorParams
        Noise levels, resolutions and seed.
    n_motors : int
        Motors on the bench: one torque and one speed reading each.
    """

    def __init__(self, params: MotorSensorParams, n_motors: int) -> None:
        self.params = params
        self.n_motors = int(n_motors)
        self._rng = np.random.default_rng(params.seed)

    @staticmethod
    def _quantise(value: float, quantum: float) -> float:
        return value if quantum <= 0.0 else quantum * round(value / quantum)

    def measure(self, true: np.ndarray) -> tuple[list[float], list[float], float]:
        """Per-motor torques [N*m], per-motor speeds [rad/s] and the electrical power [W]
        from the true outputs (:data:`MOTOR_RIG_OUTPUTS` order)."""
        s, n = self.params, self.n_motors
        torque, speed, power = (float(v) for v in true)
        noise = self._rng.standard_normal(2 * n + 1)
        torques = [
            self._quantise(torque / n + s.torque_noise_nm * noise[i], s.torque_quantum_nm)
            for i in range(n)
        ]
        speeds = [
            self._quantise(speed + s.speed_noise_rad_s * noise[n + i], s.speed_quantum_rad_s)
            for i in range(n)
        ]
        power = self._quantise(power + s.power_noise_w * noise[2 * n], s.power_quantum_w)
        return torques, speeds, power

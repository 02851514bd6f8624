# SPDX-License-Identifier: Apache-2.0
"""Chassis dynamometer: the road load and the car's inertia as a bench, with its own vehicle.

Notes
-----
The rig receives at its step ``k`` the torque at the driven wheels ``c_k`` [N*m] (site
2's motors after the transmission minus its friction brakes, + driving) and measures the
speed of the car it emulates. Three parts:

1. Actuator (the bench's torque path: tyre and roller contact, load cell, its control):
   the exact rate-limited first-order lag of :func:`fcev_rig.model.actuator_core` on the
   wheel torque, time constant ``tau``, rate limit ``r`` [N*m/s]; the applied torque
   ``T_{k+1}`` is the one at the end of the step.
2. Road load and inertia: site 2's longitudinal vehicle (:mod:`fcev_site2.vehicle`) with
   the bench's own :class:`~fcev_site2.params.VehicleParams` (e.g. ``vehicle.mass_kg``
   10 % above the site's model), driven by the force ``F = T_{k+1} / r_t`` at its
   rollers (its own tyre radius ``r_t``):

       m δ dv/dt = F - m g f cos(α) [v > 0] - ½ ρ C_d A v² - m g sin(α),   v >= 0,

   one explicit Euler step of :func:`fcev_site2.vehicle.speed_update` (the car stops
   within a step rather than rolling back). The transmission's fields of the section do
   not enter: the command is the torque at the wheels. With ``tau = 0``, an unbounded
   rate and the site's vehicle the rig's speed is the site's model's for the same wheel
   torque, up to the rounding of ``(F r) / r``.
3. Sensor (:class:`RoadLoadSensor`, the node only): Gaussian noise on the speed (seeded),
   then quantisation to the given step. The offline engine runs parts 1 and 2 (noise
   off).

The rig's state also integrates the distance and, over the travel ``s = (v_k + v_{k+1})
τ / 2`` of each step, the work of the wheel force and of the road load, so that
``W_wheel = W_road + ½ m δ v²`` holds to rounding (the discrete energy balance of
:mod:`fcev_site2.vehicle`). Its output is the field of
``fcev_common.rig_seam.COMPONENTS['road_load']``: the speed at the end of the step
[m/s], what the site uses at its next step.

References
----------
.. [1] L. Guzzella and A. Sciarretta, *Vehicle Propulsion Systems*, 3rd ed., Springer,
   2013, ch. 2.1 (vehicle energy losses; the road load a chassis dynamometer emulates).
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
from fcev_site2.params import VehicleKernel, VehicleParams
from fcev_site2.vehicle import road_load_forces, speed_update

from .errors import CHECKS
from .model import ActuatorKernel, SectionedParams, actuator_core

__all__ = [
    'ROAD_LOAD_RIG_OUTPUTS',
    'ROAD_LOAD_RIG_STATE',
    'RoadLoadActuatorParams',
    'RoadLoadRigKernel',
    'RoadLoadRigParams',
    'RoadLoadSensor',
    'RoadLoadSensorParams',
    'road_load_rig_core',
    'road_load_rig_step',
]

#: Rig state columns: applied wheel torque [N*m], speed [m/s], distance [m], work of the
#: wheel force and of the road load (rolling, aerodynamic, grade) [J].
ROAD_LOAD_RIG_STATE: tuple[str, ...] = (
    'wheel_torque',
    'speed',
    'distance',
    'wheel_work',
    'road_load_work',
)
R_TORQUE, R_SPEED, R_DISTANCE, R_WHEEL_WORK, R_ROAD_WORK = range(len(ROAD_LOAD_RIG_STATE))
#: Rig output columns: the measured field of the road-load component.
ROAD_LOAD_RIG_OUTPUTS: tuple[str, ...] = COMPONENTS['road_load'].fields


class RoadLoadRigKernel(NamedTuple):
    """Kernel parameters of the dynamometer (built by :meth:`RoadLoadRigParams.kernel`)."""

    actuator: ActuatorKernel
    vehicle: VehicleKernel


@dataclass(frozen=True)
class RoadLoadActuatorParams:
    """Torque path of the dynamometer (section ``actuator``)."""

    lag_s: float = param(
        0.02, 's', 0.0, 60.0, 'time constant of the first-order wheel torque response; 0: none'
    )
    rate_limit_nm_per_s: float = param(
        20000.0,
        'N*m/s',
        0.0,
        1.0e9,
        'rate limit of the applied wheel torque, up and down',
        low_open=True,
    )

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'actuator')

    def kernel(self) -> ActuatorKernel:
        return ActuatorKernel(self.lag_s, self.rate_limit_nm_per_s)


@dataclass(frozen=True)
class RoadLoadSensorParams:
    """Speed sensor of the dynamometer (section ``sensor``); zero noise and step: ideal."""

    speed_noise_m_s: float = param(
        0.0, 'm/s', 0.0, 10.0, 'standard deviation of the measured speed'
    )
    speed_quantum_m_s: float = param(0.0, 'm/s', 0.0, 1.0, 'speed resolution; 0: none')
    seed: int = param(1, '-', 0, 2**31 - 1, 'seed of the sensor noise', integer=True)

    def __post_init__(self) -> None:
        CHECKS.fields(self, 'sensor')


@dataclass(frozen=True)
class RoadLoadRigParams(SectionedParams):
    """All parameters of a chassis dynamometer: actuator, sensor and the bench's vehicle.

    The ``vehicle`` section is the car the bench emulates
    (:class:`fcev_site2.params.VehicleParams`: mass, rotational mass factor, rolling
    resistance, drag, frontal area, air density, grade, tyre radius), independent of the
    model the site would run: ``vehicle.mass_kg: 1760.0`` is a car 10 % heavier than the
    site's model (1600 kg). Its ``transmission_*`` fields have no effect here.
    """

    SECTIONS: ClassVar[dict[str, type]] = {
        'actuator': RoadLoadActuatorParams,
        'sensor': RoadLoadSensorParams,
        'vehicle': VehicleParams,
    }

    actuator: RoadLoadActuatorParams = field(default_factory=RoadLoadActuatorParams)
    sensor: RoadLoadSensorParams = field(default_factory=RoadLoadSensorParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)

    def kernel(self) -> RoadLoadRigKernel:
        """Kernel parameters for :func:`road_load_rig_step` / :func:`road_load_rig_core`."""
        return RoadLoadRigKernel(self.actuator.kernel(), self.vehicle.kernel())

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State at ``t = 0``: at rest, no torque; ``(batch, len(ROAD_LOAD_RIG_STATE))``."""
        return np.zeros((int(batch), len(ROAD_LOAD_RIG_STATE)))

    def initial_command(self, batch: int = 1) -> np.ndarray:
        """Command held before the first one arrives: no wheel torque [N*m], ``(batch,)``."""
        return np.zeros(int(batch))

    def sensor_model(self) -> RoadLoadSensor:
        """The bench's speed measurement (:class:`RoadLoadSensor`)."""
        return RoadLoadSensor(self.sensor)


@numba.njit(cache=True)
def road_load_rig_core(k, torque_nm, speed_m_s, command_nm, dt):
    """One dynamometer step: the measured speed (ideal sensor) and the next state.

    Parameters
    ----------
    k : RoadLoadRigKernel
        Kernel parameters.
    torque_nm : float
        Wheel torque applied at the start of the step [N*m].
    speed_m_s : float
        Speed at the start of the step [m/s], >= 0.
    command_nm : float
        Wheel torque commanded for the step [N*m], + driving.
    dt : float
        Step [s].

    Returns
    -------
    torque_next, speed_next : float
        Applied torque [N*m] and speed [m/s] at ``t_k + dt``; the speed is the output.
    travel, wheel_work, road_load_work : float
        Distance of the step [m] and the work of the wheel force and of the road load
        over it [J].
    """
    v = k.vehicle
    torque_next = actuator_core(k.actuator, torque_nm, command_nm, dt)
    f_wheel = torque_next / v.tyre_radius_m
    f_roll, f_aero, f_grade = road_load_forces(
        speed_m_s,
        v.mass_kg,
        v.gravity_m_s2,
        v.rolling_resistance,
        v.air_density_kg_m3,
        v.drag_coefficient,
        v.frontal_area_m2,
        v.road_grade_rad,
    )
    f_net = f_wheel - f_roll - f_aero - f_grade  # the order of the site's vehicle step
    speed_next, tau = speed_update(speed_m_s, f_net, v.mass_kg * v.rotational_mass_factor, dt)
    travel = 0.5 * (speed_m_s + speed_next) * tau
    return (
        torque_next,
        speed_next,
        travel,
        f_wheel * travel,
        (f_roll + f_aero + f_grade) * travel,
    )


@numba.njit(cache=True)
def road_load_rig_step(k, state, command_nm, dt, out):
    """Step a batch of dynamometers by ``dt`` [s]: :func:`road_load_rig_core` on each row
    of ``state`` (``ROAD_LOAD_RIG_STATE`` columns, updated in place) with the wheel torque
    ``command_nm[b]`` [N*m] received for the step; the speed at the end of the step goes
    to the row of ``out`` (``ROAD_LOAD_RIG_OUTPUTS`` columns)."""
    for b in range(state.shape[0]):
        t_next, v_next, travel, w_wheel, w_road = road_load_rig_core(
            k, state[b, R_TORQUE], state[b, R_SPEED], command_nm[b], dt
        )
        out[b, 0] = v_next  # ROAD_LOAD_RIG_OUTPUTS
        store_row(
            state,
            b,
            (  # ROAD_LOAD_RIG_STATE
                t_next,
                v_next,
                state[b, R_DISTANCE] + travel,
                state[b, R_WHEEL_WORK] + w_wheel,
                state[b, R_ROAD_WORK] + w_road,
            ),
        )


class RoadLoadSensor:
    """Noise and quantisation of the dynamometer's speed (seeded, deterministic).

    Parameters
    ----------
    params : RoadLoadSensorParams
        Noise level, resolution and seed.
    """

    def __init__(self, params: RoadLoadSensorParams) -> None:
        self.params = params
        self._rng = np.random.default_rng(params.seed)

    def measure(self, true: np.ndarray) -> tuple[float]:
        """The measured speed [m/s] from the true output (:data:`ROAD_LOAD_RIG_OUTPUTS`)."""
        s = self.params
        speed = float(true[0]) + s.speed_noise_m_s * float(self._rng.standard_normal())
        if s.speed_quantum_m_s > 0.0:
            speed = s.speed_quantum_m_s * round(speed / s.speed_quantum_m_s)
        return (speed,)

# SPDX-License-Identifier: Apache-2.0
"""Parameter sets of site 2 and their loader.

The user-facing parameters are frozen dataclasses, validated on construction.
:meth:`Site2Params.kernel` flattens them into the :class:`Site2Kernel` named tuple
of floats that the numba kernel :func:`fcev_site2.site.site2_step` takes.

Parameter file
--------------
``config/site2.yaml`` is a ROS 2 parameter file::

    site2:
      ros__parameters:
        vehicle.mass_kg: 1600.0
        motor.peak_power_w: 25000.0
        ...

Keys are the dotted names ``<group>.<field>`` of :data:`PARAMETER_NAMES`
(nested mappings are flattened to dotted names, as ROS does). The sections
``/**``, ``site2`` and ``/site2`` are merged in that order (other nodes' sections are
ignored, so one file can configure the whole graph); ``use_sim_time`` is ignored.
Unknown keys raise :class:`~fcev_site2.errors.UnknownParameterError`, bad values
:class:`~fcev_site2.errors.ParameterError`.

Presets
-------
A preset is a named set of parameter values (:data:`PRESETS`) applied to the
dataclass defaults; the parameter file then overrides the preset and explicit
``overrides`` come last (the same order as site 1). ``default`` changes nothing
(the dataclass defaults *are* the default preset); ``paper_literal`` sets the
study's motor ratings, 4 × 0.8 kW rated / 4 × 2.5 kW peak, with which a 1600 kg
car cannot follow WLTC class 3 (about 49 kW peak tractive demand at the wheels).
The default motors, 4 × 8 kW rated / 4 × 25 kW peak, follow WLTC. A file that
lists every parameter (like ``config/site2.yaml``) overrides every preset value,
so a file meant to be combined with a preset lists only the values it changes.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from fcev_common.checks import field_rows, kernel_from, param_in
from fcev_site2.errors import CHECKS, ParameterError
from fcev_site2.motor import loss_coefficients
from fcev_site2.site import NS2

__all__ = [
    'VehicleParams',
    'VehicleKernel',
    'MotorParams',
    'MotorKernel',
    'BrakeParams',
    'Site2Params',
    'Site2Kernel',
    'PRESETS',
    'PARAMETER_NAMES',
    'NODE_NAME',
    'default_config_path',
    'load_site2_params',
    'parameter_rows',
]

NODE_NAME = 'site2'


@CHECKS.parameter_set('vehicle')
class VehicleParams:
    """Longitudinal vehicle parameters (SPEC section 3).

    Attributes
    ----------
    mass_kg : float
        Vehicle mass m [kg].
    transmission_ratio : float
        Motor speed / wheel speed i [-] (1 for in-wheel motors).
    transmission_efficiency : float
        Transmission efficiency η_t [-].
    tyre_radius_m : float
        Dynamic tyre radius r [m].
    rolling_resistance : float
        Rolling resistance coefficient f [-].
    drag_coefficient : float
        Aerodynamic drag coefficient C_d [-].
    frontal_area_m2 : float
        Frontal area A [m²].
    air_density_kg_m3 : float
        Air density ρ [kg/m³].
    rotational_mass_factor : float
        Rotational mass factor δ [-].
    gravity_m_s2 : float
        Gravitational acceleration g [m/s²].
    road_grade_rad : float
        Constant road grade angle α [rad], + uphill.
    """

    mass_kg: float = param_in(1600.0, 'kg', 'a number in (0, 100000]')
    transmission_ratio: float = param_in(1.0, '-', 'a number in (0, 100]')
    transmission_efficiency: float = param_in(0.92, '-', 'a number in (0, 1]')
    tyre_radius_m: float = param_in(0.3, 'm', 'a number in (0, 2]')
    rolling_resistance: float = param_in(0.01, '-', 'a number in [0, 0.5]')
    drag_coefficient: float = param_in(0.35, '-', 'a number in [0, 3]')
    frontal_area_m2: float = param_in(2.8, 'm2', 'a number in [0, 50]')
    air_density_kg_m3: float = param_in(1.2, 'kg/m3', 'a number in [0, 2]')
    rotational_mass_factor: float = param_in(1.05, '-', 'a number in [1, 3]')
    gravity_m_s2: float = param_in(9.81, 'm/s2', 'a number in (0, 30]')
    road_grade_rad: float = param_in(0.0, 'rad', 'a number in [-0.5, 0.5]')

    def kernel(self) -> VehicleKernel:
        """Kernel parameters of the road load and the inertia alone (e.g. a chassis
        dynamometer's, :mod:`fcev_rig.road_load`); the transmission is not part of them."""
        return kernel_from(VehicleKernel, self)


class VehicleKernel(NamedTuple):
    """Flat kernel parameters of the road load and the inertia of the vehicle (SI units):
    the forces of :func:`fcev_site2.vehicle.road_load_forces`, the mass ``m δ`` of
    :func:`fcev_site2.vehicle.speed_update` and the tyre radius (wheel torque to force)."""

    mass_kg: float
    rotational_mass_factor: float
    tyre_radius_m: float
    rolling_resistance: float
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kg_m3: float
    gravity_m_s2: float
    road_grade_rad: float


class MotorKernel(NamedTuple):
    """Flat kernel parameters of the ``n_motors`` identical motors (SI units): the
    envelope of :func:`fcev_site2.motor.motor_torque_limit` and the losses of
    :func:`fcev_site2.motor.motors_power`."""

    n_motors: float
    max_torque_nm: float
    peak_power_w: float
    max_speed_rad_s: float
    k_copper: float
    k_iron: float
    k_windage: float
    constant_loss_w: float
    efficiency_min: float
    efficiency_max: float


@CHECKS.parameter_set(
    'motor',
    ('peak_power_w', '>=', 'rated_power_w'),
    ('max_speed_rad_s', '>', 'base_speed_rad_s'),
    ('efficiency_max', '>=', 'efficiency_min'),
)
class MotorParams:
    """Parameters of one of the identical in-wheel e-motors.

    Attributes
    ----------
    n_motors : int
        Number of identical motors sharing the torque demand equally [-].
    rated_power_w : float
        Rated (continuous) mechanical power of one motor [W]; scales the losses.
    peak_power_w : float
        Peak mechanical power of one motor [W]; the transient envelope.
    base_speed_rad_s : float
        Base speed [rad/s]; the maximum torque is ``peak_power_w / base_speed_rad_s``
        and the rated torque ``rated_power_w / base_speed_rad_s``.
    max_speed_rad_s : float
        Maximum shaft speed [rad/s]; no torque above it.
    rated_efficiency : float
        Efficiency at the rated point [-].
    copper_loss_share, iron_loss_share, windage_loss_share : float
        Shares of the rated-point loss in the copper (T²), iron (w) and windage (w³)
        terms [-]; the remainder is constant loss. Their sum must not exceed 1.
    efficiency_min, efficiency_max : float
        Clipping range of the operating-point efficiency [-].

    Notes
    -----
    Default: 4 × 8 kW rated / 4 × 25 kW peak with an 80 rad/s base speed (about
    86 km/h with the 0.3 m tyre), i.e. 312.5 N·m maximum torque per motor and
    1250 N·m in total, and a 150 rad/s (162 km/h) maximum speed; enough for
    WLTC class 3 (about 49 kW and 950 N·m total peak demand at the motors).
    The loss shares 0.6/0.25/0.05/0.1 and the rated efficiency 0.92 are typical of
    a permanent-magnet machine at its rated point (Larminie & Lowry, ch. 7.2).
    """

    n_motors: int = param_in(4, '-', 'an integer in [1, 16]')
    rated_power_w: float = param_in(8000.0, 'W', 'a number in (0, 1e6]')
    peak_power_w: float = param_in(25000.0, 'W', 'a number in (0, 1e6]')
    base_speed_rad_s: float = param_in(80.0, 'rad/s', 'a number in (0, 2000]')
    max_speed_rad_s: float = param_in(150.0, 'rad/s', 'a number in (0, 5000]')
    rated_efficiency: float = param_in(0.92, '-', 'a number in [0.5, 1)')
    copper_loss_share: float = param_in(0.6, '-', 'a number in [0, 1]')
    iron_loss_share: float = param_in(0.25, '-', 'a number in [0, 1]')
    windage_loss_share: float = param_in(0.05, '-', 'a number in [0, 1]')
    efficiency_min: float = param_in(0.5, '-', 'a number in (0, 1]')
    efficiency_max: float = param_in(0.97, '-', 'a number in (0, 1]')

    def kernel(self) -> MotorKernel:
        """Kernel parameters of the motors alone (e.g. a motor rig's bench motors)."""
        k_c, k_i, k_w, c0 = self.loss_coefficients()
        return kernel_from(
            MotorKernel, self, k_copper=k_c, k_iron=k_i, k_windage=k_w, constant_loss_w=c0
        )

    def loss_coefficients(self) -> tuple[float, float, float, float]:
        """Loss coefficients ``(k_c, k_i, k_w, C_0)`` of one motor
        (:func:`fcev_site2.motor.loss_coefficients` of the rated point and the shares)."""
        return loss_coefficients(
            self.rated_power_w,
            self.base_speed_rad_s,
            self.rated_efficiency,
            self.copper_loss_share,
            self.iron_loss_share,
            self.windage_loss_share,
        )

    def validate(self) -> None:
        """The loss shares leave a non-negative constant loss (after the table's checks)."""
        shares = self.copper_loss_share + self.iron_loss_share + self.windage_loss_share
        if shares > 1.0 + 1e-12:
            raise ParameterError(
                'motor.windage_loss_share',
                self.windage_loss_share,
                '-',
                'a number with copper + iron + windage shares <= 1',
            )

    @property
    def max_torque_nm(self) -> float:
        """Maximum torque of one motor, ``peak_power_w / base_speed_rad_s`` [N·m]."""
        return self.peak_power_w / self.base_speed_rad_s

    @property
    def rated_torque_nm(self) -> float:
        """Rated torque of one motor, ``rated_power_w / base_speed_rad_s`` [N·m]."""
        return self.rated_power_w / self.base_speed_rad_s


@CHECKS.parameter_set('brake')
class BrakeParams:
    """Brake blending: regeneration first, friction brakes for the rest.

    Attributes
    ----------
    regen_power_max_w : float
        Limit of the total electrical regeneration power fed into the DC bus [W].
        Default 10 kW: the battery pack's -45 A charge limit is 14.9-16.7 kW at
        330-370 V pack voltage, and during regeneration the pack also absorbs the
        fuel cell's power, which ramps down from up to its 6 kW rated power at
        1 kW/s. With 10 kW the charge current stays inside the limit over WLTC
        class 3b (no unserved power); 12 kW leaves peaks of about 0.8 kW that the
        pack cannot absorb.
    regen_min_speed_m_s : float
        Speed below which regeneration fades out [m/s]; smoothstep from 0 at
        standstill to full at this speed.
    friction_max_force_n : float
        Largest total friction brake force at the wheels [N] (default about 1 g).
    """

    regen_power_max_w: float = param_in(10000.0, 'W', 'a number in [0, 1e6]')
    regen_min_speed_m_s: float = param_in(2.0, 'm/s', 'a number in [0, 20]')
    friction_max_force_n: float = param_in(16000.0, 'N', 'a number in [0, 1e6]')


class Site2Kernel(NamedTuple):
    """Flat kernel parameters of :func:`fcev_site2.site.site2_step` (SI units)."""

    mass_kg: float
    transmission_ratio: float
    transmission_efficiency: float
    tyre_radius_m: float
    rolling_resistance: float
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kg_m3: float
    rotational_mass_factor: float
    gravity_m_s2: float
    road_grade_rad: float
    n_motors: float
    motor_max_torque_nm: float
    motor_peak_power_w: float
    motor_max_speed_rad_s: float
    k_copper: float
    k_iron: float
    k_windage: float
    constant_loss_w: float
    efficiency_min: float
    efficiency_max: float
    regen_power_max_w: float
    regen_min_speed_m_s: float
    friction_max_force_n: float


_GROUPS: dict[str, type] = {'vehicle': VehicleParams, 'motor': MotorParams, 'brake': BrakeParams}


@dataclasses.dataclass(frozen=True)
class Site2Params:
    """All parameters of site 2.

    Attributes
    ----------
    vehicle : VehicleParams
        Longitudinal dynamics.
    motor : MotorParams
        The in-wheel e-motors.
    brake : BrakeParams
        Regeneration limits and friction brakes.
    preset : str
        Name of the preset the set was built with (informational).
    """

    vehicle: VehicleParams = dataclasses.field(default_factory=VehicleParams)
    motor: MotorParams = dataclasses.field(default_factory=MotorParams)
    brake: BrakeParams = dataclasses.field(default_factory=BrakeParams)
    preset: str = 'default'

    def __post_init__(self) -> None:
        for group, cls in _GROUPS.items():
            if not isinstance(getattr(self, group), cls):
                raise ParameterError(group, getattr(self, group), '-', f'a {cls.__name__}')
        CHECKS.choice(self.preset, 'preset', tuple(PRESETS))

    def kernel(self) -> Site2Kernel:
        """Kernel parameters for :func:`fcev_site2.site.site2_step`."""
        v, m, b = self.vehicle, self.motor, self.brake
        k_c, k_i, k_w, c0 = m.loss_coefficients()
        return kernel_from(
            Site2Kernel,
            v,
            m,
            b,
            ('motor_', m),
            k_copper=k_c,
            k_iron=k_i,
            k_windage=k_w,
            constant_loss_w=c0,
        )

    def initial_state(self, batch: int = 1) -> np.ndarray:
        """State array at rest, shape ``(batch, NS2)``, see :data:`fcev_site2.site.SITE2_STATE`."""
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ParameterError('batch', batch, '-', 'an integer in [1, inf)')
        return np.zeros((int(batch), NS2), dtype=np.float64)

    def to_flat(self) -> dict[str, float | int]:
        """Flat ``{dotted name: value}`` mapping, the layout of the parameter file."""
        out: dict[str, float | int] = {}
        for group in _GROUPS:
            obj = getattr(self, group)
            for field in dataclasses.fields(obj):
                out[f'{group}.{field.name}'] = getattr(obj, field.name)
        return out


PARAMETER_NAMES: tuple[str, ...] = tuple(
    f'{group}.{field.name}' for group, cls in _GROUPS.items() for field in dataclasses.fields(cls)
)

PRESETS: Mapping[str, Mapping[str, float]] = {
    'default': {},
    'paper_literal': {'motor.rated_power_w': 800.0, 'motor.peak_power_w': 2500.0},
}


def default_config_path() -> Path:
    """Path of the package's ``config/site2.yaml`` (source tree or installed share).

    The file holds the dataclass defaults (the ``default`` preset); the tests check
    that they agree.
    """
    here = Path(__file__).resolve().parent.parent / 'config' / 'site2.yaml'
    if here.is_file():
        return here
    prefix = Path(os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)[0] or '/nonexistent')
    return prefix / 'share' / NODE_NAME / 'config' / 'site2.yaml'


def load_site2_params(
    path: str | os.PathLike[str] | None = None,
    preset: str = 'default',
    overrides: Mapping[str, Any] | None = None,
) -> Site2Params:
    """Build validated site-2 parameters: preset, then parameter file, then overrides.

    Parameters
    ----------
    path : path-like or None
        ROS 2 parameter file (``site2: {ros__parameters: {...}}``); values in it
        override the preset. ``None`` reads no file (the dataclass defaults, which
        equal the package's ``config/site2.yaml``, see :func:`default_config_path`).
    preset : str
        Name in :data:`PRESETS`: ``default`` (WLTC-capable motors) or
        ``paper_literal`` (the study's motor table).
    overrides : mapping or None
        Last-word values, dotted (``{"motor.peak_power_w": 30000.0}``) or nested
        (``{"motor": {"peak_power_w": 30000.0}}``).

    Returns
    -------
    Site2Params
        The validated parameter set.

    Raises
    ------
    ConfigFileError
        The file is missing, not YAML or has no ``site2`` section.
    UnknownParameterError
        A key is not in :data:`PARAMETER_NAMES`.
    ParameterError
        A value is outside its range, or the preset is unknown.
    """
    values: dict[str, Any] = dict(PRESETS[CHECKS.choice(preset, 'preset', tuple(PRESETS))])
    if path is not None:
        values.update(CHECKS.parameter_file(path, NODE_NAME, PARAMETER_NAMES))
    if overrides:
        values.update(CHECKS.values(overrides, PARAMETER_NAMES, 'overrides'))
    groups: dict[str, dict[str, Any]] = {group: {} for group in _GROUPS}
    for name, value in values.items():
        group, field = name.split('.', 1)
        groups[group][field] = value
    return Site2Params(
        **{group: cls(**groups[group]) for group, cls in _GROUPS.items()}, preset=preset
    )


def parameter_rows() -> list[tuple[str, Any, str, str, str]]:
    """Rows ``(dotted name, default, unit, allowed range, description)`` of every parameter."""
    return [row for group, cls in _GROUPS.items() for row in field_rows(cls, group)]

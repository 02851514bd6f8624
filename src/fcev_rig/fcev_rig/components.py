# SPDX-License-Identifier: Apache-2.0
"""The rig models by component: parameter set and batch step kernel (no ``rclpy``).

Every component of ``fcev_common.rig_seam.COMPONENTS`` has one :class:`RigModel` here;
the rig node (:mod:`fcev_rig.rig_node`), the experiment files' ``rigs`` section and the
offline engine take a component's rig physics from :data:`RIG_MODELS`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from .battery import BatteryRigParams, battery_rig_step
from .model import RigParams, rig_step
from .motor import MotorRigParams, motor_rig_step
from .road_load import RoadLoadRigParams, road_load_rig_step

__all__ = ['RIG_MODELS', 'RigModel']


class RigModel(NamedTuple):
    """One component's rig physics.

    Attributes
    ----------
    params : type
        Its parameter set (a :class:`fcev_rig.model.SectionedParams` dataclass with
        ``kernel()``, ``initial_state(batch)``, ``initial_command(batch)`` and
        ``sensor_model()``).
    step : callable
        Compiled batch step ``step(kernel, state, command, dt, out)``: the outputs in the
        order of the component's measured fields, the state advanced in place.
    """

    params: type
    step: Callable


#: The rig physics of every component, by component name.
RIG_MODELS: dict[str, RigModel] = {
    'fuel_cell': RigModel(RigParams, rig_step),
    'battery': RigModel(BatteryRigParams, battery_rig_step),
    'motor': RigModel(MotorRigParams, motor_rig_step),
    'road_load': RigModel(RoadLoadRigParams, road_load_rig_step),
}

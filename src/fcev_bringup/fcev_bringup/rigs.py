# SPDX-License-Identifier: Apache-2.0
"""The ``rigs`` section of an experiment file: which components are rigs, with what parameters.

::

    rigs:
      fuel_cell:                  # a component of fcev_common.rig_seam.COMPONENTS
        timeout_s: 0.5            # site: rig down (safe state) after this without a measurement
        max_age_s: 0.05           # site: oldest usable measurement
        actuator: {lag_s: 0.1, rate_limit_w_per_s: 5000.0}
        sensor: {voltage_noise_v: 0.0, seed: 1}
        fuel_cell: {ohmic_resistance_ohm: 0.00033, peak_power_w: 6300.0}   # the bench's stack

      battery:                    # site 1's battery pack on a battery cycler
        actuator: {lag_s: 0.02, rate_limit_w_per_s: 1.0e6}
        battery: {cell_resistance_ohm: 0.011}                              # the bench's pack

      motor:                      # site 2's in-wheel e-motors on a dynamometer
        actuator: {lag_s: 0.02, rate_limit_nm_per_s: 5000.0}
        motor: {rated_efficiency: 0.874}                                   # the bench's motors

      road_load:                  # site 2's road load and inertia on a chassis dynamometer
        actuator: {lag_s: 0.02, rate_limit_nm_per_s: 20000.0}
        vehicle: {mass_kg: 1760.0}                                         # the bench's car

The sections besides ``timeout_s`` and ``max_age_s`` are the rig's own parameters
(``fcev_rig.components.RIG_MODELS``: :class:`fcev_rig.model.RigParams` for the fuel cell,
:class:`fcev_rig.battery.BatteryRigParams` for the battery pack,
:class:`fcev_rig.motor.MotorRigParams` for the motors,
:class:`fcev_rig.road_load.RoadLoadRigParams` for the road load), independent of the
site's model.
``fcev run`` starts one ``fcev_rig`` process per component listed; the offline engine runs
the same rig physics with the sensor noise off (docs/design.md, "Rig seam").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fcev_common.contract import relative
from fcev_common.errors import ParameterError as CommonParameterError
from fcev_common.rig_seam import COMPONENTS

from .errors import CHECKS, ParameterError

__all__ = [
    'RIG_KEYS',
    'RigConfig',
    'add_rig_parameters',
    'parse_rigs',
    'rig_config',
    'rig_node_name',
    'rig_nodes',
]

#: Keys of a component's entry besides the rig's parameter sections.
RIG_KEYS = ('timeout_s', 'max_age_s')


@dataclass(frozen=True)
class RigConfig:
    """One component played by a rig.

    Attributes
    ----------
    component : str
        Component name (``fuel_cell``, ``motor``).
    params : fcev_rig.model.SectionedParams
        The rig's own parameters (``fcev_rig.components.RIG_MODELS``).
    timeout_s : float
        The site's ``rig.timeout_s`` [s].
    max_age_s : float
        The site's ``rig.max_age_s`` [s].
    """

    component: str
    params: Any
    timeout_s: float
    max_age_s: float

    def node_parameters(self) -> dict[str, Any]:
        """Parameters of the rig node (``component`` and the rig's model, dotted)."""
        return {'component': self.component, **self.params.to_flat()}

    def site_parameters(self) -> dict[str, Any]:
        """Parameters of the site node that make it consume this rig."""
        return {
            f'{self.component}.source': 'rig',
            'rig.timeout_s': self.timeout_s,
            'rig.max_age_s': self.max_age_s,
        }


def parse_rigs(section: object, step_s: float) -> tuple[RigConfig, ...]:
    """Validate the ``rigs`` section (``None``: no rigs).

    Raises
    ------
    ParameterError
        An unknown component or key, or a value out of range (named ``rigs.<component>...``).
    """
    if section is None:
        return ()
    # an experiment without rigs never loads numba through fcev_rig
    from fcev_rig.components import RIG_MODELS  # noqa: PLC0415 -- cold start: numba kernels

    rigs = CHECKS.keys(section, tuple(COMPONENTS), 'rigs')
    out = []
    for component, entry in rigs.items():
        name = f'rigs.{component}'
        rig_params = RIG_MODELS[component].params
        sections = tuple(rig_params.SECTIONS)
        entry = CHECKS.keys(entry or {}, (*RIG_KEYS, *sections), name)
        max_age = CHECKS.number(
            entry.get('max_age_s', 0.05), f'{name}.max_age_s', 's', step_s, 60.0
        )
        timeout = CHECKS.number(
            entry.get('timeout_s', 0.5), f'{name}.timeout_s', 's', max_age, 3600.0
        )
        raw = {k: entry[k] for k in sections if k in entry}
        for key, value in raw.items():
            if not isinstance(value, Mapping):
                raise ParameterError(f'{name}.{key}', value, '-', 'a mapping of parameters')
        try:
            params = rig_params.from_flat(raw, source=name)
        except CommonParameterError as err:  # the rig's or its component's (the site's)
            raise ParameterError(f'{name}.{err.name}', err.value, err.unit, err.allowed) from None
        rig = RigConfig(component, params, float(timeout), float(max_age))
        for other in out:  # a site has one rig.timeout_s and rig.max_age_s for all its rigs
            if COMPONENTS[other.component].site != COMPONENTS[component].site:
                continue
            for key in RIG_KEYS:
                value = getattr(other, key)
                if getattr(rig, key) != value:
                    same = f'the same as rigs.{other.component}.{key} = {value:g} (one per site)'
                    raise ParameterError(f'{name}.{key}', getattr(rig, key), 's', same)
        out.append(rig)
    return tuple(out)


def rig_config(rigs: tuple[RigConfig, ...], component: str) -> RigConfig | None:
    """The rig of ``component``, ``None`` if the component is a model."""
    return next((r for r in rigs if r.component == component), None)


def rig_node_name(component: str) -> str:
    """Node name of the rig process of ``component`` in ``fcev run``: ``rig_fuel_cell``."""
    return f'rig_{component}'


def rig_nodes(rigs: tuple[RigConfig, ...]) -> dict[str, tuple[str, str]]:
    """The rig processes ``fcev run`` starts: node name -> (package, executable)."""
    return {rig_node_name(r.component): ('fcev_rig', 'rig') for r in rigs}


def add_rig_parameters(
    params: dict[str, dict[str, Any]], rigs: tuple[RigConfig, ...], common: Mapping[str, Any]
) -> None:
    """Add the rig nodes to the graph's node parameters and connect them (in place).

    Each rig node gets ``common`` (clock, step, mode) and its own parameters; its site
    consumes it (``<component>.source: rig``, the timeout and age limit,
    ``rig.<component>.upstream``); the clock and the recorder step with it, and the
    recorder records the command topic and the measurement topic (unless that is the
    component's state topic, recorded already) on the recording grid.
    """
    for rig in rigs:
        component = COMPONENTS[rig.component]
        node = rig_node_name(rig.component)
        params[node] = {
            **common,
            'command_upstream': component.site,
            **rig.node_parameters(),
        }
        upstream = {f'rig.{rig.component}.upstream': node}
        params[component.site].update(rig.site_parameters(), **upstream)
        params['clock']['stepping_nodes'].append(node)
        recorder = params['recorder']
        recorder['stepping_nodes'].append(node)
        for topic in (relative(component.command_topic), relative(component.state_topic)):
            if topic not in recorder['topics']:
                recorder['topics'].append(topic)
                recorder['decimated_topics'].append(topic)

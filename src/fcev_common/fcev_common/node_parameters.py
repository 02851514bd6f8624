# SPDX-License-Identifier: Apache-2.0
"""Parameters the stepping nodes of the coupling share: the sites and the observers.

:data:`STEP_PERIOD`, :data:`LOCKSTEP` and :data:`COUPLING_RELIABILITY` are declared by
both site nodes and by the observer. :func:`site_node_parameters` is the whole table of
node parameters of a site (the model parameters follow it), in the order the node
declares and documents them:

``autostart``, ``preset``, ``step_period_s``, ``lockstep``, ``input_upstream``,
``coupling_reliability``, the site's own segment parameters, ``diagnostics_period_s``,
``state_period_s`` (:data:`STATE_PERIOD`), the coupling input and link health
(:func:`fcev_common.coupling.site_input_parameters`) and the site's one safe-state
parameter (:func:`safe_state_parameter`, changeable while the node runs).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from fcev_common.coupling import site_input_parameters
from fcev_common.managed import AUTOSTART
from fcev_common.parameters import Param

__all__ = [
    'COUPLING_RELIABILITY',
    'LOCKSTEP',
    'STATE_PERIOD',
    'STEP_PERIOD',
    'safe_state_parameter',
    'site_node_parameters',
]

#: Step period of a stepping node.
STEP_PERIOD = Param('step_period_s', 0.01, 'Step period [s].', low=1e-4, high=1.0)

#: Lock-step or paced stepping.
LOCKSTEP = Param('lockstep', False, 'Step with the lock-step clock [-].')

#: QoS reliability of the coupling topics (:func:`fcev_common.qos.coupling_profile`).
COUPLING_RELIABILITY = Param(
    'coupling_reliability',
    'reliable',
    'QoS reliability of the coupling topics [-].',
    choices=('reliable', 'best_effort'),
)

#: Opt-in rate of a site's state topics (``fcev_common.site_node.SiteNode.state_publisher``).
STATE_PERIOD = Param(
    'state_period_s',
    0.0,
    'Publish the state topics only at stamps that are multiples of this period (a '
    'multiple of step_period_s; a graph run sets its recording period); 0 publishes '
    'every step [s].',
    low=0.0,
    high=3600.0,
)


def safe_state_parameter(
    name: str, default: float, description: str, bounds: tuple[float, float]
) -> Param:
    """The site's safe-state parameter ``safe_state.<name>``, changeable while it runs.

    Parameters
    ----------
    name : str
        Name below ``safe_state.`` (``ramp_s``).
    default : float
        Default value.
    description : str
        What it sets, with its unit in brackets (``Safe state: `` is put in front).
    bounds : (float, float)
        Lowest and highest allowed value.
    """
    low, high = bounds
    return Param(
        f'safe_state.{name}',
        default,
        f'Safe state: {description}',
        low=low,
        high=high,
        dynamic=True,
    )


def site_node_parameters(
    site: str, presets: Iterable[str], safe_state: Param, segment: Sequence[Param] = ()
) -> tuple[Param, ...]:
    """Node parameters of site node ``site`` (see the module documentation).

    Parameters
    ----------
    site : str
        ``site1`` or ``site2``; its observer ``observer_<site>`` is the default lock-step
        upstream of its coupling input.
    presets : iterable of str
        Names of the site's model presets (the choices of ``preset``).
    safe_state : Param
        The site's safe-state parameter (:func:`safe_state_parameter`).
    segment : sequence of Param
        Site-specific parameters declared before ``diagnostics_period_s`` (site 1: the
        cycle segment).
    """
    return (
        AUTOSTART,
        Param(
            'preset',
            'default',
            'Model preset; parameters set below override it [-].',
            choices=tuple(presets),
        ),
        STEP_PERIOD,
        LOCKSTEP,
        Param(
            'input_upstream',
            f'observer_{site}',
            'Lock-step: node that publishes the coupling '
            'input this node consumes (the observer, or delay_relay without one); relative to '
            'the node namespace unless it starts with / [-].',
        ),
        COUPLING_RELIABILITY,
        *segment,
        Param('diagnostics_period_s', 1.0, 'Period of /diagnostics [s].', low=0.01, high=3600.0),
        STATE_PERIOD,
        *site_input_parameters(site),
        safe_state,
    )

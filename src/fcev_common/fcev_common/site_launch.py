# SPDX-License-Identifier: Apache-2.0
"""One site on its own host: the site node and its observer, on the wall clock.

Both site launch files (``fcev_site1/launch/site1.launch.py`` and
``fcev_site2/launch/site2.launch.py``) return :func:`site_launch_description` of their
site. The wiring is the one of ``docs/two_sites.md``: no relay between the hosts, the
site model consumes its observer's estimate (``input_topic``), and both the observer
and the site's link-health monitor read the remote samples as they arrive
(``<site>/coupling/in`` remapped to the remote ``<remote>/coupling/out``; names relative
to the node namespace, so a site launched under a namespace keeps to it).

:func:`site_nodes` describes the nodes as plain data (testable without ROS 2 launch);
:func:`site_launch_description` turns that into launch actions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from ament_index_python.packages import get_package_share_directory

from fcev_common.contract import relative, site_topics

__all__ = ['LAUNCH_ARGUMENTS', 'REMOTE', 'Arg', 'site_launch_description', 'site_nodes']

#: The site whose samples each site receives.
REMOTE = {'site1': 'site2', 'site2': 'site1'}

#: Launch arguments besides ``params_file``: (name, default, description).
LAUNCH_ARGUMENTS: tuple[tuple[str, str, str], ...] = (
    ('start_time_s', '0.0', 'Common start (UNIX time, both sites) [s]; 0 = now.'),
    ('compensator', 'sliding', 'none | sliding | extrapolation | model_based'),
    ('lambda', '0.5', 'Sliding-observer gain [1/s].'),
    ('delay_s', '0.25', 'Expected one-way delay for the stability check [s].'),
)


class Arg(NamedTuple):
    """The value of launch argument ``name``, converted to ``value_type`` (None: as text)."""

    name: str
    value_type: type | None = None


def _config(package: str, name: str) -> str:
    return str(Path(get_package_share_directory(package)) / 'config' / name)


def site_nodes(site: str) -> list[dict[str, Any]]:
    """The nodes of ``site`` (``site1`` or ``site2``) as keyword arguments of a launch node.

    Parameter values that come from a launch argument are :class:`Arg` entries.
    """
    if site not in REMOTE:
        raise ValueError(f'site = {site!r}: must be one of {", ".join(REMOTE)}')
    start = Arg('start_time_s', float)
    # the remote samples as they arrive: no relay between the hosts
    remote_samples = [
        (relative(site_topics(site).incoming), relative(site_topics(REMOTE[site]).out))
    ]
    return [
        {
            'package': f'fcev_{site}',
            'executable': site,
            'name': site,
            'parameters': [
                Arg('params_file'),
                {'input_topic': relative(site_topics(site).estimate), 'start_time_s': start},
            ],
            # the link is judged on the remote samples as they arrive
            'remappings': remote_samples,
        },
        {
            'package': 'fcev_observer',
            'executable': 'observer',
            'name': f'observer_{site}',
            'parameters': [
                _config('fcev_observer', f'observer_{site}.yaml'),
                {
                    'start_time_s': start,
                    'compensator.type': Arg('compensator'),
                    'compensator.lambda': Arg('lambda', float),
                    'compensator.delay_s': Arg('delay_s', float),
                },
            ],
            'remappings': remote_samples,
        },
    ]


def site_launch_description(site: str) -> Any:
    """``LaunchDescription`` of ``site`` on its own host (arguments and :func:`site_nodes`)."""
    # optional dependency: ROS 2 launch, present in a full ROS 2 install only
    from launch import LaunchDescription  # noqa: PLC0415 -- optional dependency
    from launch.actions import DeclareLaunchArgument  # noqa: PLC0415 -- optional dependency
    from launch.substitutions import LaunchConfiguration  # noqa: PLC0415 -- optional dependency
    from launch_ros.actions import Node  # noqa: PLC0415 -- optional dependency
    from launch_ros.parameter_descriptions import ParameterValue  # noqa: PLC0415 -- optional dependency

    def value(v: Any) -> Any:
        if not isinstance(v, Arg):
            return v
        if v.value_type is None:
            return LaunchConfiguration(v.name)
        return ParameterValue(LaunchConfiguration(v.name), value_type=v.value_type)

    def parameters(entries: list[Any]) -> list[Any]:
        return [
            {k: value(v) for k, v in e.items()} if isinstance(e, dict) else value(e)
            for e in entries
        ]

    nodes = site_nodes(site)
    arguments = [
        DeclareLaunchArgument(
            'params_file',
            default_value=_config(f'fcev_{site}', f'{site}.yaml'),
            description=f'Parameter file of the {site} model.',
        )
    ]
    arguments += [
        DeclareLaunchArgument(name, default_value=default, description=text)
        for name, default, text in LAUNCH_ARGUMENTS
    ]
    return LaunchDescription(
        arguments
        + [
            Node(output='screen', **{**node, 'parameters': parameters(node['parameters'])})
            for node in nodes
        ]
    )

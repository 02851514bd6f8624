# SPDX-License-Identifier: Apache-2.0
"""The whole FCEV graph on one host: both sites, the delay relay, two observers, the
lock-step clock and the recorder (what ``fcev run`` starts, for a full ROS 2 install).

    ros2 launch fcev_bringup one_host.launch.py delay_s:=0.4 compensator:=sliding lambda:=0.5 \\
        bag_path:=/tmp/fcev_bag [mode:=lockstep|paced] [real_time_factor:=1.0]

Each node reads its package's parameter file (``config/*.yaml``); the arguments override
the delay of both directions, the compensator of both observers and the bag path.
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from fcev_common.contract import DIRECTION_NAMES, SITES, relative, site_topics

#: Launch arguments: (name, default, description).
ARGUMENTS = (
    ('delay_s', '0.4', 'One-way delay, both directions [s].'),
    ('compensator', 'sliding', 'none | sliding | extrapolation | model_based'),
    ('lambda', '0.5', 'Sliding-observer gain [1/s].'),
    ('bag_path', 'fcev_bag', 'Bag directory to create.'),
    ('mode', 'lockstep', 'lockstep | paced'),
    ('lockstep', 'true', 'true with mode lockstep.'),
    ('real_time_factor', '1.0', 'Paced mode [-].'),
)


def _node(package: str, executable: str, name: str, *parameters: dict) -> Node:
    """Node ``name`` reading ``config/<name>.yaml`` of its package, then ``parameters``."""
    config = str(Path(get_package_share_directory(package)) / 'config' / f'{name}.yaml')
    return Node(
        package=package,
        executable=executable,
        name=name,
        output='screen',
        parameters=[config, *parameters],
    )


def generate_launch_description() -> LaunchDescription:
    arg = LaunchConfiguration
    lockstep = ParameterValue(arg('lockstep'), value_type=bool)
    common = {'use_sim_time': True, 'lockstep': lockstep}
    delay = ParameterValue(arg('delay_s'), value_type=float)
    observer = {
        'compensator.type': arg('compensator'),
        'compensator.lambda': ParameterValue(arg('lambda'), value_type=float),
        'compensator.delay_s': delay,
    }
    clock = {
        'mode': arg('mode'),
        'real_time_factor': ParameterValue(arg('real_time_factor'), value_type=float),
    }
    recorder = {'use_sim_time': True, 'lockstep': lockstep, 'bag_path': arg('bag_path')}
    return LaunchDescription(
        [
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, default, text in ARGUMENTS
            ),
            *(
                _node(
                    f'fcev_{site}',
                    site,
                    site,
                    common,
                    {'input_topic': relative(site_topics(site).estimate)},
                )
                for site in SITES
            ),
            _node(
                'fcev_observer',
                'delay_relay',
                'delay_relay',
                common,
                {f'{direction}.delay_s': delay for direction in DIRECTION_NAMES},
            ),
            *(
                _node('fcev_observer', 'observer', f'observer_{site}', common, observer)
                for site in SITES
            ),
            _node('fcev_bringup', 'recorder', 'recorder', recorder),
            _node('fcev_bringup', 'clock', 'clock', clock),
        ]
    )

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

from fcev_common.contract import relative, site_topics


def _config(package: str, name: str) -> str:
    return str(Path(get_package_share_directory(package)) / 'config' / name)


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
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'delay_s', default_value='0.4', description='One-way delay, both directions [s].'
            ),
            DeclareLaunchArgument(
                'compensator',
                default_value='sliding',
                description='none | sliding | extrapolation | model_based',
            ),
            DeclareLaunchArgument(
                'lambda', default_value='0.5', description='Sliding-observer gain [1/s].'
            ),
            DeclareLaunchArgument(
                'bag_path', default_value='fcev_bag', description='Bag directory to create.'
            ),
            DeclareLaunchArgument('mode', default_value='lockstep', description='lockstep | paced'),
            DeclareLaunchArgument(
                'lockstep', default_value='true', description='true with mode lockstep.'
            ),
            DeclareLaunchArgument(
                'real_time_factor', default_value='1.0', description='Paced mode [-].'
            ),
            Node(
                package='fcev_site1',
                executable='site1',
                name='site1',
                output='screen',
                parameters=[
                    _config('fcev_site1', 'site1.yaml'),
                    common,
                    {'input_topic': relative(site_topics('site1').estimate)},
                ],
            ),
            Node(
                package='fcev_site2',
                executable='site2',
                name='site2',
                output='screen',
                parameters=[
                    _config('fcev_site2', 'site2.yaml'),
                    common,
                    {'input_topic': relative(site_topics('site2').estimate)},
                ],
            ),
            Node(
                package='fcev_observer',
                executable='delay_relay',
                name='delay_relay',
                output='screen',
                parameters=[
                    _config('fcev_observer', 'delay_relay.yaml'),
                    common,
                    {'site1_to_site2.delay_s': delay, 'site2_to_site1.delay_s': delay},
                ],
            ),
            Node(
                package='fcev_observer',
                executable='observer',
                name='observer_site1',
                output='screen',
                parameters=[_config('fcev_observer', 'observer_site1.yaml'), common, observer],
            ),
            Node(
                package='fcev_observer',
                executable='observer',
                name='observer_site2',
                output='screen',
                parameters=[_config('fcev_observer', 'observer_site2.yaml'), common, observer],
            ),
            Node(
                package='fcev_bringup',
                executable='recorder',
                name='recorder',
                output='screen',
                parameters=[
                    _config('fcev_bringup', 'recorder.yaml'),
                    {'use_sim_time': True, 'lockstep': lockstep, 'bag_path': arg('bag_path')},
                ],
            ),
            Node(
                package='fcev_bringup',
                executable='clock',
                name='clock',
                output='screen',
                parameters=[
                    _config('fcev_bringup', 'clock.yaml'),
                    {
                        'mode': arg('mode'),
                        'real_time_factor': ParameterValue(
                            arg('real_time_factor'), value_type=float
                        ),
                    },
                ],
            ),
        ]
    )

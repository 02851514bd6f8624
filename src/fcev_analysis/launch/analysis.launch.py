# SPDX-License-Identifier: Apache-2.0
"""Start the analysis node with config/analysis.yaml.

    ros2 launch fcev_analysis analysis.launch.py [directory:=DIR] [params_file:=FILE]
                                                 [shutdown_after_analysis:=true]

``directory`` (default empty: wait for ``/analysis/analyze`` calls) and
``shutdown_after_analysis`` override the parameter file.
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    default_params = str(
        Path(get_package_share_directory('fcev_analysis')) / 'config' / 'analysis.yaml'
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'params_file',
                default_value=default_params,
                description='Parameter file of the analysis node.',
            ),
            DeclareLaunchArgument(
                'directory',
                default_value='',
                description='Results directory to analyse at start (empty: wait for calls).',
            ),
            DeclareLaunchArgument(
                'shutdown_after_analysis',
                default_value='false',
                description='Exit after analysing directory.',
            ),
            Node(
                package='fcev_analysis',
                executable='analysis',
                name='analysis',
                output='screen',
                parameters=[
                    LaunchConfiguration('params_file'),
                    {
                        'directory': ParameterValue(
                            LaunchConfiguration('directory'), value_type=str
                        ),
                        'shutdown_after_analysis': ParameterValue(
                            LaunchConfiguration('shutdown_after_analysis'), value_type=bool
                        ),
                    },
                ],
            ),
        ]
    )

"""Site 1 on its own host (drive cycle, driver, ECU, fuel cell and battery) with its observer, on the wall clock.

    ros2 launch fcev_site1 site1.launch.py [compensator:=sliding] [lambda:=0.5] [delay_s:=0.25] \
        [params_file:=my_site1.yaml]

The site model consumes the observer's estimate of the remote signals. The other site
runs `ros2 launch fcev_site2 site2.launch.py` on the other host; the network carries
the coupling topics (see the README, "Running on two sites").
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
    arg = LaunchConfiguration
    share = Path(get_package_share_directory('fcev_site1')) / 'config'
    observer_file = Path(get_package_share_directory('fcev_observer')) / 'config' / 'observer_site1.yaml'
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=str(share / 'site1.yaml'),
                              description='Parameter file of the site1 model.'),
        DeclareLaunchArgument('start_time_s', default_value='0.0',
                              description='Common start (UNIX time, both sites) [s]; 0 = now.'),
        DeclareLaunchArgument('compensator', default_value='sliding',
                              description='none | sliding | extrapolation | model_based'),
        DeclareLaunchArgument('lambda', default_value='0.5', description='Sliding-observer gain [1/s].'),
        DeclareLaunchArgument('delay_s', default_value='0.25',
                              description='Expected one-way delay for the stability check [s].'),
        Node(package='fcev_site1', executable='site1', name='site1', output='screen',
             parameters=[arg('params_file'), {'input_topic': '/site1/coupling/estimate',
                                              'start_time_s': ParameterValue(
                                                  arg('start_time_s'), value_type=float)}],
             # the link is judged on the remote samples as they arrive
             remappings=[('/site1/coupling/in', '/site2/coupling/out')]),
        # no relay between hosts: the observer takes the remote samples as they arrive
        Node(package='fcev_observer', executable='observer', name='observer_site1', output='screen',
             remappings=[('/site1/coupling/in', '/site2/coupling/out')],
             parameters=[str(observer_file), {
                 'start_time_s': ParameterValue(arg('start_time_s'), value_type=float),
                 'compensator.type': arg('compensator'),
                 'compensator.lambda': ParameterValue(arg('lambda'), value_type=float),
                 'compensator.delay_s': ParameterValue(arg('delay_s'), value_type=float)}]),
    ])

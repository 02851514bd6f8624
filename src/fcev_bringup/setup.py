# SPDX-License-Identifier: Apache-2.0
from glob import glob

from setuptools import find_packages, setup

package_name = 'fcev_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.json')),
        ('share/' + package_name + '/config/experiments', glob('config/experiments/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    package_data={package_name: ['data/*']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FCEV platform maintainers',
    maintainer_email='maintainers@fcev-platform.org',
    description=(
        'Configurations, launch files, offline co-simulation engine, experiment runner and the '
        'fcev command line of the FCEV distributed test platform.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fcev = fcev_bringup.cli:main',
            'clock = fcev_bringup.clock_node:main',
            'container = fcev_bringup.container_node:main',
            'recorder = fcev_bringup.recorder_node:main',
            'live_view = fcev_bringup.live_view_node:main',
        ],
    },
)

# SPDX-License-Identifier: Apache-2.0
from glob import glob

from setuptools import find_packages, setup

package_name = 'fcev_observer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    package_data={package_name: ['data/*']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FCEV platform maintainers',
    maintainer_email='maintainers@fcev-platform.org',
    description=(
        'Internet link emulation (delay, jitter, trace replay, loss) and delay '
        'compensators (sliding-surface observer, extrapolation, model-based), with the '
        'delay relay and observer nodes.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'delay_relay = fcev_observer.relay_node:main',
            'observer = fcev_observer.observer_node:main',
            'fcev-lambda = fcev_observer.lambda_cli:main',
        ],
    },
)

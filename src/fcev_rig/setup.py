# SPDX-License-Identifier: Apache-2.0
from setuptools import find_packages, setup

package_name = 'fcev_rig'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FCEV platform maintainers',
    maintainer_email='maintainers@fcev-platform.org',
    description=(
        'Rig emulator of the FCEV distributed test platform: a powertrain component '
        '(the fuel cell system, the battery pack on a cycler, the in-wheel motors, the road '
        'load on a chassis dynamometer) as a bench process with its own parameters, actuator '
        'lag, rate limit, sensor noise and quantisation.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'rig = fcev_rig.rig_node:main',
        ],
    },
)

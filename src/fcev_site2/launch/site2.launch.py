# SPDX-License-Identifier: Apache-2.0
"""Site 2 on its own host (the four in-wheel e-motors and the vehicle) and its observer.

    ros2 launch fcev_site2 site2.launch.py [compensator:=sliding] [lambda:=0.5] \
        [delay_s:=0.25] [start_time_s:=UNIX_TIME] [params_file:=my_site2.yaml]

The site consumes its observer's estimate of the torque demand and the source power that
site 1 sends from the other host; arguments and wiring: :mod:`fcev_common.site_launch`.
"""

from __future__ import annotations

from fcev_common.site_launch import site_launch_description


def generate_launch_description():
    return site_launch_description('site2')

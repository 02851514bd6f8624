# SPDX-License-Identifier: Apache-2.0
"""Site 1 on its own host (drive cycle, driver, ECU, fuel cell and battery) and its observer.

    ros2 launch fcev_site1 site1.launch.py [compensator:=sliding] [lambda:=0.5] \
        [delay_s:=0.25] [start_time_s:=UNIX_TIME] [params_file:=my_site1.yaml]

The site consumes its observer's estimate of the vehicle speed and the power request
that site 2 sends from the other host; arguments and wiring: :mod:`fcev_common.site_launch`.
"""

from __future__ import annotations

from fcev_common.site_launch import site_launch_description


def generate_launch_description():
    return site_launch_description('site1')

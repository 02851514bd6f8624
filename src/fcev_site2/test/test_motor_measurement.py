# SPDX-License-Identifier: Apache-2.0
"""What site 2's node takes from a motor measurement: the total torque, the mean speed and
the electrical power, and nothing from a measurement without one value per motor."""

from __future__ import annotations

import math

import pytest

from fcev_msgs.msg import MotorMeasurement
from fcev_site2.site2_node import motor_values


def test_the_torques_add_up_and_the_speeds_average():
    msg = MotorMeasurement(
        torque=[100.0, 110.0, 90.0, 100.0], speed=[40.0, 40.2, 39.8, 40.0], electrical_power=9e3
    )
    torque, speed, power = motor_values(msg, 4)
    assert torque == 400.0 and speed == pytest.approx(40.0, rel=1e-12) and power == 9e3


@pytest.mark.parametrize(
    'torque,speed',
    [([100.0] * 3, [40.0] * 4), ([100.0] * 4, [40.0] * 3), ([], []), ([100.0] * 5, [40.0] * 5)],
    ids=['a-torque-missing', 'a-speed-missing', 'empty', 'a-motor-too-many'],
)
def test_a_measurement_without_one_value_per_motor_is_not_a_number(torque, speed):
    msg = MotorMeasurement(torque=torque, speed=speed, electrical_power=9e3)
    assert all(math.isnan(v) for v in motor_values(msg, 4))

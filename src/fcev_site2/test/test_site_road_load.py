# SPDX-License-Identifier: Apache-2.0
"""The site-2 kernel with the road load as a rig (a chassis dynamometer): the measured speed
is the vehicle's, the command is the wheel torque of the motors and the friction brakes,
an ideal dynamometer with the site's own vehicle reproduces the model bit for bit, and
with the motors as a rig too the motors' speed set-point is the measured speed's."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped

from fcev_rig.road_load import RoadLoadActuatorParams, RoadLoadRigParams, road_load_rig_step
from fcev_site2 import site as s2
from fcev_site2.params import Site2Params
from fcev_site2.site2_node import road_load_values

DT = 0.01
IDEAL = RoadLoadActuatorParams(lag_s=0.0, rate_limit_nm_per_s=1.0e9)
#: Columns of the motors' values (the rest is the vehicle's).
MOTOR_COLUMNS = (s2.OUT_MOTOR_TORQUE, s2.OUT_MOTOR_SPEED, s2.OUT_MOTOR_ELECTRICAL_POWER)


def _demand(k):
    """Torque demand [N*m]: drive away, cruise, brake to a stop (regeneration, friction)."""
    return np.array([900.0 if k < 400 else 150.0 if k < 700 else -1500.0])


class _Step:
    """One run of :func:`fcev_site2.site.site2_road_load_step` and its arrays."""

    def __init__(self, speed_m_s=0.0):
        self.p = Site2Params().kernel()
        self.state = Site2Params().initial_state(1)
        self.out = np.zeros((1, s2.NO2))
        self.speed = np.array([[speed_m_s]])
        self.wheel = np.zeros(1)
        self.measured = np.zeros((1, 3))
        self.command = np.zeros((1, 2))

    def __call__(self, demand, motor_rig=False, supply=0.0):
        s2.site2_road_load_step(
            self.p,
            self.state,
            np.array([demand]),
            np.array([supply]),
            self.speed,
            DT,
            self.out,
            self.wheel,
            motor_rig,
            self.measured,
            self.command,
        )
        return self.out[0]


def test_an_ideal_dynamometer_with_the_sites_vehicle_reproduces_the_model_bit_for_bit():
    p = Site2Params().kernel()
    fused = Site2Params().initial_state(1)
    out_f = np.zeros((1, s2.NO2))
    seam = _Step()
    rig = RoadLoadRigParams(actuator=IDEAL)
    kernel, rig_state, rig_out = rig.kernel(), rig.initial_state(1), np.zeros((1, 1))
    supply = np.array([20000.0])
    top = 0.0
    for k in range(1500):
        s2.site2_step(p, fused, _demand(k), supply, DT, out_f)
        seam(_demand(k)[0], supply=20000.0)
        top = max(top, out_f[0, s2.OUT_VEHICLE_SPEED])
        assert np.array_equal(out_f, seam.out), k
        road_load_rig_step(kernel, rig_state, seam.wheel, DT, rig_out)
        seam.speed[:] = rig_out  # the measurement the next step uses
    assert np.array_equal(fused, seam.state)
    assert fused[0, s2.STATE_BRAKE_WORK] > 0.0 and top > 5.0
    assert fused[0, s2.STATE_SPEED] == 0.0  # braked to a stop and held


def test_the_wheel_torque_is_the_motors_after_the_transmission_minus_the_friction_brakes():
    step = _Step(speed_m_s=10.0)
    y = step(400.0)
    assert step.wheel[0] == pytest.approx(y[s2.OUT_DRIVE_FORCE] * 0.3, rel=1e-12)
    assert step.wheel[0] == pytest.approx(400.0 * 0.92, rel=1e-12)  # i = 1, eta_t 0.92
    y = step(-3000.0)  # beyond the regeneration limit: the friction brakes take part
    assert y[s2.OUT_BRAKE_FORCE] > 0.0
    expected = (y[s2.OUT_DRIVE_FORCE] - y[s2.OUT_BRAKE_FORCE]) * 0.3
    assert step.wheel[0] == pytest.approx(expected, rel=1e-12)
    # the wheel torque the demand asks for, however the site splits it
    assert step.wheel[0] == pytest.approx(-3000.0 / 0.92, rel=1e-12)


def test_the_measured_speed_is_the_vehicles_and_a_negative_reading_counts_as_standstill():
    step = _Step(speed_m_s=12.5)
    y = step(300.0)
    assert y[s2.OUT_VEHICLE_SPEED] == 12.5 and y[s2.OUT_MOTOR_SPEED] == 12.5 / 0.3
    step.speed[0, 0] = -0.02  # sensor noise at standstill
    y = step(300.0)
    assert y[s2.OUT_VEHICLE_SPEED] == 0.0 and y[s2.OUT_MOTOR_SPEED] == 0.0


def test_with_the_motors_as_a_rig_their_speed_set_point_is_the_measured_speeds():
    step = _Step(speed_m_s=15.0)
    step.measured[0] = (350.0, 49.0, 18000.0)
    y = step(500.0, motor_rig=True, supply=17000.0)
    assert step.command[0, 0] == 500.0  # the split: within the envelope
    assert step.command[0, 1] == pytest.approx(15.0 / 0.3, rel=1e-12)
    # the motors are the measured ones: they drive the wheels and draw the power
    assert [y[c] for c in MOTOR_COLUMNS] == [350.0, 49.0, 18000.0]
    assert y[s2.OUT_POWER_REQUEST] == 18000.0
    assert step.wheel[0] == pytest.approx(350.0 * 0.92, rel=1e-12)
    assert step.state[0, s2.STATE_BUS_ENERGY_ERROR] == pytest.approx(1000.0 * DT, rel=1e-12)


def test_the_gates_value_of_a_dynamometer_measurement_is_its_forward_speed():
    msg = TwistStamped()
    msg.twist.linear.x = 13.25
    msg.twist.angular.z = 0.4
    assert road_load_values(msg) == (13.25,)

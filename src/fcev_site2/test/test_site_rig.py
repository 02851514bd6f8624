# SPDX-License-Identifier: Apache-2.0
"""The site-2 kernel with the motors as a rig: a measurement enters exactly where the motor
model's values would, the command is the model's torque split and the vehicle's shaft
speed, and the bus balance and the power request are the measured electrical power."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_site2 import site as s2
from fcev_site2.params import Site2Params

DT = 0.01
#: Output columns of the motor model's values (the rest is the vehicle's).
MOTOR_COLUMNS = (s2.OUT_MOTOR_TORQUE, s2.OUT_MOTOR_SPEED, s2.OUT_MOTOR_ELECTRICAL_POWER)


def _demand(k):
    """Torque demand [N*m]: drive away, cruise, brake (regeneration and friction)."""
    return np.array([900.0 if k < 400 else 150.0 if k < 700 else -1500.0])


def _one_run_at(speed_m_s):
    """Kernel parameters, a state at ``speed_m_s`` [m/s], the outputs and the command of one
    run."""
    state = Site2Params().initial_state(1)
    state[0, s2.STATE_SPEED] = speed_m_s
    return Site2Params().kernel(), state, np.zeros((1, s2.NO2)), np.zeros((1, 2))


def test_the_models_own_motor_values_as_a_measurement_reproduce_the_step_bit_for_bit():
    p = Site2Params().kernel()
    fused, seam = Site2Params().initial_state(1), Site2Params().initial_state(1)
    out_f, out_s = np.zeros((1, s2.NO2)), np.zeros((1, s2.NO2))
    command = np.zeros((1, 2))
    supply = np.array([20000.0])
    top = 0.0
    for k in range(1000):
        s2.site2_step(p, fused, _demand(k), supply, DT, out_f)
        y = out_f[0]
        top = max(top, y[s2.OUT_VEHICLE_SPEED])
        measured = np.array([[y[c] for c in MOTOR_COLUMNS]])
        s2.site2_rig_step(p, seam, _demand(k), supply, measured, DT, out_s, command)
        assert (command[0, 0], command[0, 1]) == (y[s2.OUT_MOTOR_TORQUE], y[s2.OUT_MOTOR_SPEED])
        others = [c for c in range(s2.NO2) if c != s2.OUT_MOTOR_EFFICIENCY]
        assert np.array_equal(out_f[0, others], out_s[0, others]), k
        if y[s2.OUT_MOTOR_MECHANICAL_POWER] != 0.0:
            eta = out_s[0, s2.OUT_MOTOR_EFFICIENCY]
            assert eta == pytest.approx(y[s2.OUT_MOTOR_EFFICIENCY], rel=1e-12)
    assert np.array_equal(fused, seam)
    assert fused[0, s2.STATE_BRAKE_WORK] > 0.0  # the friction brakes took part
    assert top > 5.0


def test_the_power_request_and_the_bus_balance_are_the_measured_electrical_power():
    p, state, out, command = _one_run_at(10.0)
    measured = np.array([[350.0, 33.0, 12500.0]])
    for _ in range(10):
        s2.site2_rig_step(
            p, state, np.array([400.0]), np.array([12000.0]), measured, DT, out, command
        )
    y = out[0]
    assert y[s2.OUT_POWER_REQUEST] == 12500.0 == y[s2.OUT_MOTOR_ELECTRICAL_POWER]
    assert y[s2.OUT_MOTOR_TORQUE] == 350.0 and y[s2.OUT_MOTOR_SPEED] == 33.0
    assert y[s2.OUT_MOTOR_EFFICIENCY] == pytest.approx(350.0 * 33.0 / 12500.0, rel=1e-12)
    assert state[0, s2.STATE_BUS_ENERGY_ERROR] == pytest.approx(10 * 500.0 * DT, rel=1e-12)
    assert state[0, s2.STATE_MOTOR_ELECTRICAL_ENERGY] == pytest.approx(10 * 12500.0 * DT)
    # the dynamometer is to hold the shaft speed of the vehicle model: v i / r
    assert command[0, 1] == pytest.approx(state[0, s2.STATE_SPEED] / 0.3, rel=1e-2)


def test_without_measured_torque_the_vehicle_rolls_out_on_its_road_load():
    p, state, out, command = _one_run_at(20.0)
    s2.site2_rig_step(p, state, np.array([800.0]), np.zeros(1), np.zeros((1, 3)), DT, out, command)
    y = out[0]
    assert y[s2.OUT_DRIVE_FORCE] == 0.0 and y[s2.OUT_BRAKE_FORCE] == 0.0
    assert y[s2.OUT_ACCELERATION] < 0.0 and command[0, 0] == 800.0
    assert y[s2.OUT_MOTOR_EFFICIENCY] == 0.0


@pytest.mark.parametrize(
    'p_mech,p_elec,expected',
    [(1000.0, 1250.0, 0.8), (-1000.0, -850.0, 0.85), (0.0, 40.0, 0.0), (-100.0, 30.0, 0.0)],
    ids=['motoring', 'generating', 'standstill', 'losses-only'],
)
def test_the_measured_efficiency_is_the_power_ratio_in_the_direction_of_the_flow(
    p_mech, p_elec, expected
):
    assert s2.measured_efficiency(p_mech, p_elec) == pytest.approx(expected, rel=1e-12)

# SPDX-License-Identifier: Apache-2.0
"""The chassis dynamometer model: its applied wheel torque follows the analytic rate-limited
lag, the car it emulates accelerates as Newton's law with the bench's own mass says and
coasts down as the road-load equation's closed-form solution, the work of the wheel force
balances the kinetic energy plus the road-load work, and its speed sensor is seeded and
quantised."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcev_rig.road_load import (
    ROAD_LOAD_RIG_OUTPUTS,
    ROAD_LOAD_RIG_STATE,
    RoadLoadActuatorParams,
    RoadLoadRigParams,
    RoadLoadSensor,
    RoadLoadSensorParams,
    road_load_rig_step,
)
from fcev_site2.params import VehicleParams

DT = 0.01
IDEAL = RoadLoadActuatorParams(lag_s=0.0, rate_limit_nm_per_s=1.0e9)
#: A car on a flat road without rolling resistance and drag: only its inertia.
INERTIA_ONLY = {'rolling_resistance': 0.0, 'drag_coefficient': 0.0}
TORQUE, SPEED, DISTANCE, WHEEL_WORK, ROAD_WORK = (
    ROAD_LOAD_RIG_STATE.index(n)
    for n in ('wheel_torque', 'speed', 'distance', 'wheel_work', 'road_load_work')
)


def _run(params, commands, speed_m_s=0.0):
    """Measured speeds and the states after each wheel torque command, one step each."""
    kernel, state = params.kernel(), params.initial_state(1)
    state[0, SPEED] = speed_m_s
    out = np.zeros((1, len(ROAD_LOAD_RIG_OUTPUTS)))
    speeds, states = [], []
    for torque in commands:
        road_load_rig_step(kernel, state, np.array([torque]), DT, out)
        speeds.append(out[0, 0])
        states.append(state[0].copy())
    return np.asarray(speeds), np.asarray(states)


@pytest.mark.parametrize('mass_kg', [1600.0, 1760.0], ids=['site-mass', 'plus-10-percent'])
def test_a_constant_wheel_torque_accelerates_the_benchs_own_mass_as_newton_says(mass_kg):
    vehicle = VehicleParams(mass_kg=mass_kg, **INERTIA_ONLY)
    speeds, _ = _run(RoadLoadRigParams(actuator=IDEAL, vehicle=vehicle), [600.0] * 100)
    accel = 600.0 / 0.3 / (mass_kg * 1.05)  # F / (m delta), F = T / r
    np.testing.assert_allclose(speeds, accel * DT * np.arange(1, 101), rtol=1e-12)


def test_the_car_coasts_down_as_the_road_load_equation_solves():
    # m delta dv/dt = -(F_0 + c v^2), F_0 = m g f, c = rho C_d A / 2:
    # v(t) = sqrt(F_0/c) tan(atan(v_0 sqrt(c/F_0)) - t sqrt(F_0 c) / (m delta))
    vehicle = VehicleParams()
    speeds, _ = _run(RoadLoadRigParams(actuator=IDEAL, vehicle=vehicle), [0.0] * 1000, 25.0)
    f_0 = vehicle.mass_kg * vehicle.gravity_m_s2 * vehicle.rolling_resistance
    c = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2
    m_eff = vehicle.mass_kg * vehicle.rotational_mass_factor
    t = DT * np.arange(1, 1001)
    exact = math.sqrt(f_0 / c) * np.tan(
        math.atan(25.0 * math.sqrt(c / f_0)) - t * math.sqrt(f_0 * c) / m_eff
    )
    # explicit Euler: first order in dt, 2e-4 relative after 10 s at 10 ms
    np.testing.assert_allclose(speeds, exact, rtol=5e-4)
    assert 21.5 < speeds[-1] < 22.5  # about 3 m/s lost in 10 s


def test_the_wheel_work_is_the_kinetic_energy_plus_the_road_load_work():
    rng = np.random.default_rng(3)
    # drive, cruise and brake to a stop and hold there (negative torque at standstill)
    commands = np.concatenate(
        [rng.uniform(900.0, 1500.0, 800), rng.uniform(-200.0, 200.0, 400), [-2500.0] * 400]
    )
    vehicle = VehicleParams(mass_kg=1760.0, road_grade_rad=0.02)
    params = RoadLoadRigParams(vehicle=vehicle)
    speeds, states = _run(params, commands)
    assert speeds.max() > 12.0 and speeds[-1] == 0.0  # it stopped within a step
    last = states[-1]
    kinetic = 0.5 * 1760.0 * 1.05 * last[SPEED] ** 2
    assert last[WHEEL_WORK] > 5.0e4
    # the discrete balance of fcev_site2.vehicle: exact but for rounding
    balance = last[WHEEL_WORK] - last[ROAD_WORK] - kinetic
    assert abs(balance) <= 1e-9 * last[WHEEL_WORK]
    travel = 0.5 * (np.concatenate([[0.0], speeds[:-1]]) + speeds) * DT
    assert last[DISTANCE] == pytest.approx(travel.sum(), rel=1e-3)


@pytest.mark.parametrize('lag_s', [0.02, 0.1], ids=['20ms', '100ms'])
def test_the_applied_torque_follows_the_first_order_lag_of_the_command(lag_s):
    params = RoadLoadRigParams(
        actuator=RoadLoadActuatorParams(lag_s=lag_s, rate_limit_nm_per_s=1e9)
    )
    _, states = _run(params, [800.0] * 50)
    t = np.arange(1, 51) * DT
    np.testing.assert_allclose(states[:, TORQUE], 800.0 * (1.0 - np.exp(-t / lag_s)), rtol=1e-12)


def test_the_applied_torque_is_rate_limited():
    params = RoadLoadRigParams(actuator=RoadLoadActuatorParams(lag_s=0.0, rate_limit_nm_per_s=8e3))
    _, states = _run(params, [1000.0] * 20 + [-500.0] * 30)
    expected = np.minimum(80.0 * np.arange(1, 21), 1000.0)
    np.testing.assert_allclose(states[:20, TORQUE], expected)
    np.testing.assert_allclose(
        states[20:, TORQUE], np.maximum(1000.0 - 80.0 * np.arange(1, 31), -500.0)
    )


def test_the_speed_sensor_is_seeded_quantised_and_ideal_without_noise():
    true = np.array([12.3456])
    assert RoadLoadSensor(RoadLoadSensorParams()).measure(true) == (12.3456,)
    noisy = RoadLoadSensorParams(speed_noise_m_s=0.05, speed_quantum_m_s=0.01)
    a = [RoadLoadSensor(noisy).measure(true)[0] for _ in range(2)]
    assert a[0] == a[1]  # same seed, same reading
    assert abs(a[0] / 0.01 - round(a[0] / 0.01)) < 1e-9
    sensor = RoadLoadSensor(RoadLoadSensorParams(speed_noise_m_s=0.05, seed=2))
    readings = np.array([sensor.measure(true)[0] for _ in range(4000)])
    assert np.std(readings) == pytest.approx(0.05, rel=0.05)
    assert np.mean(readings) == pytest.approx(12.3456, abs=0.005)


def test_a_road_load_rig_parameter_out_of_range_names_the_parameter():
    with pytest.raises(ValueError, match='actuator.rate_limit_nm_per_s'):
        RoadLoadRigParams.from_flat({'actuator.rate_limit_nm_per_s': 0.0})
    with pytest.raises(ValueError, match='vehicle.mass_kg'):
        RoadLoadRigParams.from_flat({'vehicle': {'mass_kg': -1.0}})
    with pytest.raises(KeyError, match='motor.rated_efficiency'):
        RoadLoadRigParams.from_flat({'motor.rated_efficiency': 0.9})

# SPDX-License-Identifier: Apache-2.0
"""Longitudinal dynamics: coast-down, constant-torque energy, no rolling back, batching."""

from __future__ import annotations

import numba
import numpy as np
from numpy.testing import assert_allclose

from fcev_site2.params import load_site2_params
from fcev_site2.site import NO2, SITE2_OUTPUTS, SITE2_STATE, site2_step

Y = {name: i for i, name in enumerate(SITE2_OUTPUTS)}
X = {name: i for i, name in enumerate(SITE2_STATE)}
M, DELTA, G, F, C_AERO = 1600.0, 1.05, 9.81, 0.01, 0.5 * 1.2 * 0.35 * 2.8


def _wheel_balance(state, params, v0=0.0):
    """(motor work after transmission - brake work, road-load work + change of kinetic energy)."""
    m_eff = params.vehicle.mass_kg * params.vehicle.rotational_mass_factor
    kin = 0.5 * m_eff * (state[X['speed']] ** 2 - v0**2)
    left = state[X['drive_work']] - state[X['brake_work']]
    right = state[X['rolling_work']] + state[X['aero_work']] + state[X['grade_work']] + kin
    return left, right


def test_coast_down_from_100_kmh_matches_analytic_road_load(default_params, run_constant):
    """m δ dv/dt = -(m g f + c v²): v(t) = A tan(θ0 - β t), A = sqrt(F0/c), β = sqrt(F0 c)/(m δ)."""
    dt = 0.01
    v0 = 100.0 / 3.6
    rows, state = run_constant(default_params, v0, 0.0, steps=20000, dt=dt)
    t = np.arange(rows.shape[0]) * dt
    f0 = M * G * F
    a_ = np.sqrt(f0 / C_AERO)
    beta = np.sqrt(f0 * C_AERO) / (M * DELTA)
    theta0 = np.arctan(v0 / a_)
    t_stop = theta0 / beta
    moving = t < t_stop - 1.0
    v_exact = a_ * np.tan(theta0 - beta * t[moving])
    assert_allclose(rows[moving, Y['vehicle_speed']], v_exact, rtol=2e-3, atol=2e-3)
    stopped_at = t[np.argmax(rows[:, Y['vehicle_speed']] == 0.0)]
    assert_allclose(stopped_at, t_stop, atol=0.05)  # about 181.7 s
    x_stop = M * DELTA / C_AERO * np.log(1.0 / np.cos(theta0))
    assert_allclose(state[X['distance']], x_stop, rtol=1e-3)  # about 2.3 km
    # analytic initial deceleration and the kinetic energy all went into road load
    assert_allclose(rows[0, Y['acceleration']], -(f0 + C_AERO * v0**2) / (M * DELTA), rtol=1e-12)
    assert_allclose(
        state[X['rolling_work']] + state[X['aero_work']], 0.5 * M * DELTA * v0**2, rtol=1e-9
    )
    assert rows[:, Y['brake_force']].max() == 0.0 and state[X['speed']] == 0.0


def test_constant_torque_acceleration_energy(default_params, run_constant):
    dt, torque, steps = 0.01, 800.0, 1000
    rows, state = run_constant(default_params, 0.0, torque, steps=steps, dt=dt)
    assert_allclose(rows[:, Y['motor_torque']], torque)
    f_drive = torque * 0.92 / 0.3
    assert_allclose(state[X['drive_work']], f_drive * state[X['distance']], rtol=1e-12)
    left, right = _wheel_balance(state, default_params)
    assert_allclose(left, right, rtol=1e-9)
    # no rolling resistance in the first step, which starts at standstill
    assert_allclose(state[X['rolling_work']], M * G * F * state[X['distance']], rtol=1e-5)
    # shaft work times transmission efficiency = work at the wheels (rectangle vs trapezoid sum)
    assert_allclose(0.92 * state[X['motor_mechanical_energy']], state[X['drive_work']], rtol=2e-3)
    # electrical energy from an independent evaluation of the loss model
    w = rows[:, Y['motor_speed']]
    t1 = torque / 4
    loss_r = 8000.0 * (1 / 0.92 - 1)
    p_loss = (
        0.6 * loss_r * (t1 / (8000 / 80)) ** 2
        + 0.25 * loss_r * w / 80
        + 0.05 * loss_r * (w / 80) ** 3
        + 0.1 * loss_r
    )
    p_m = t1 * w
    with np.errstate(invalid='ignore', divide='ignore'):
        eta = np.clip(np.where(p_m > 0, p_m / (p_m + p_loss), 0.5), 0.5, 0.97)
    assert_allclose(rows[:, Y['motor_efficiency']], eta, rtol=1e-12)
    assert_allclose(state[X['motor_electrical_energy']], np.sum(4 * p_m / eta) * dt, rtol=1e-12)
    # analytic speed: m δ dv/dt = F - F0 - c v²  ->  v = V tanh(c V t / (m δ)), V² = (F - F0)/c
    v_end = np.sqrt((f_drive - M * G * F) / C_AERO)
    v_exact = v_end * np.tanh(C_AERO * v_end * steps * dt / (M * DELTA))
    assert_allclose(state[X['speed']], v_exact, rtol=1e-3)


def test_stopping_never_rolls_back_and_balance_closes(default_params, run_constant):
    rows, state = run_constant(default_params, 0.05, -2000.0, steps=50)
    assert (rows[:, Y['vehicle_speed']] >= 0.0).all()
    assert state[X['speed']] == 0.0
    left, right = _wheel_balance(state, default_params, v0=0.05)
    assert_allclose(left, right, rtol=1e-9)
    decel = (2000.0 / (0.92 * 0.3) + M * G * F + C_AERO * 0.05**2) / (M * DELTA)
    assert_allclose(state[X['distance']], 0.05**2 / (2 * decel), rtol=1e-6)


def test_held_at_rest_on_a_grade_and_under_brakes(run_constant):
    params = load_site2_params(overrides={'vehicle.road_grade_rad': 0.1})
    rows, state = run_constant(params, 0.0, 0.0, steps=100)
    assert state[X['speed']] == 0.0 and state[X['distance']] == 0.0
    rows, state = run_constant(params, 0.0, -500.0, steps=100)
    assert state[X['speed']] == 0.0
    assert_allclose(rows[:, Y['brake_force']], 500.0 / (0.92 * 0.3), rtol=1e-12)


def test_uphill_constant_torque_grade_work(run_constant):
    params = load_site2_params(overrides={'vehicle.road_grade_rad': 0.05})
    rows, state = run_constant(params, 0.0, 1200.0, steps=500)
    assert_allclose(state[X['grade_work']], M * G * np.sin(0.05) * state[X['distance']], rtol=1e-12)
    left, right = _wheel_balance(state, params)
    assert_allclose(left, right, rtol=1e-9)


def test_bus_energy_error_integrates_demand_minus_supply(default_params, run_constant):
    dt = 0.01
    rows, state = run_constant(default_params, 10.0, 300.0, steps=200, source_w=5000.0, dt=dt)
    assert_allclose(rows[:, Y['supply_power']], 5000.0)
    expected_before = np.concatenate(
        [[0.0], np.cumsum(rows[:-1, Y['motor_electrical_power']] - 5000.0) * dt]
    )
    assert_allclose(rows[:, Y['bus_energy_error']], expected_before, rtol=1e-12, atol=1e-9)
    assert_allclose(
        state[X['bus_energy_error']],
        state[X['motor_electrical_energy']] - state[X['supply_energy']],
        rtol=1e-12,
    )


@numba.njit(cache=True)
def _loop(p, state, torque, source, dt, steps, out):
    for _ in range(steps):
        site2_step(p, state, torque, source, dt, out)


def test_batch_rows_are_independent_and_kernel_runs_inside_njit(default_params, run_constant):
    k = default_params.kernel()
    state = default_params.initial_state(3)
    state[:, 0] = [0.0, 15.0, 25.0]
    torque = np.array([600.0, -800.0, 0.0])
    out = np.zeros((3, NO2))
    _loop(k, state, torque, np.zeros(3), 0.01, 300, out)
    for b in range(3):
        _, single = run_constant(default_params, [0.0, 15.0, 25.0][b], torque[b], steps=300)
        assert_allclose(state[b], single, rtol=0, atol=0)

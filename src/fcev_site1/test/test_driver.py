# SPDX-License-Identifier: Apache-2.0
"""Driver: closed-loop ramp tracking, envelope saturation, anti-windup, standstill."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.driver import (
    DRIVER_INTEGRAL,
    DRIVER_OUT_TORQUE_DEMAND,
    DRIVER_OUTPUTS,
    DriverParams,
    drive_torque_limit,
    driver_core,
    driver_step,
)


def closed_loop(params, v_ref, dt, mass_factor=1.0):
    """Driver against a longitudinal plant (docs/models.md, Vehicle), one-step lag."""
    k = params.kernel()
    m = params.vehicle_mass_kg * mass_factor
    state = np.zeros((1, 1))
    out = np.zeros((1, len(DRIVER_OUTPUTS)))
    v = 0.0
    v_rx = np.zeros(1)
    speeds = np.zeros(v_ref.size)
    torques = np.zeros(v_ref.size)
    for j in range(v_ref.size):
        driver_step(
            k, state, v_ref[j : j + 1], v_ref[min(j + 1, v_ref.size - 1) :][:1], v_rx, dt, out
        )
        torque = out[0, DRIVER_OUT_TORQUE_DEMAND]
        eta = (
            params.transmission_efficiency if torque >= 0 else 1.0 / params.transmission_efficiency
        )
        force = torque * params.transmission_ratio * eta / params.tyre_radius_m
        resist = (m * 9.81 * 0.01 if v > 0 else 0.0) + 0.5 * 1.2 * 0.35 * 2.8 * v * v
        net = force - resist
        if v <= 0.0 and net < 0.0:
            net = 0.0
        speeds[j] = v
        torques[j] = torque
        v_rx[0] = v  # received at the next step (Jacobi exchange)
        v = max(v + dt * net / (m * params.rotational_mass_factor), 0.0)
    return speeds, torques, state


def ramp(dt):
    t = np.arange(0.0, 60.0 + dt / 2, dt)
    return t, np.clip(t - 5.0, 0.0, 20.0)  # 1 m/s^2 from 5 s to 25 s, then 20 m/s


@pytest.mark.parametrize(('case', 'mass_factor'), [('nominal', 1.0), ('heavier_plant', 1.15)])
def test_tracks_ramp(case, mass_factor):
    dt = 0.01
    t, v_ref = ramp(dt)
    v, torque, _ = closed_loop(DriverParams(), v_ref, dt, mass_factor)
    err = v_ref - v
    tol = 0.05 if case == 'nominal' else 0.8
    assert np.max(np.abs(err)) < tol
    # integral action: no steady-state error on the hold
    assert abs(err[-1]) < 5e-3
    assert torque.max() <= drive_torque_limit(DriverParams().kernel(), 0.0) + 1e-9


def test_standstill_demand_is_zero():
    k = DriverParams().kernel()
    torque, t_ff, integ = driver_core(k, 3.0, 0.0, 0.0, 0.0, 0.01)
    assert torque == 0.0 and t_ff == 0.0 and integ == 0.0
    # rolling with v_ref = 0: braking request, bounded by the brake capacity
    torque, _, _ = driver_core(k, 0.0, 0.0, 0.0, 10.0, 0.01)
    assert -5000.0 <= torque < 0.0
    # launch: the feed-forward starts the car before it moves
    torque, t_ff, _ = driver_core(k, 0.0, 0.0, 0.01, 0.0, 0.01)
    assert torque > 0.0 and t_ff > 0.0


def test_envelope_and_anti_windup_with_paper_literal_motors():
    p = DriverParams(motor_peak_power_w=2500.0)
    k = p.kernel()
    # envelope: constant torque below base speed, constant power above, zero beyond max
    base_v = p.motor_base_speed_rad_s * p.tyre_radius_m / p.transmission_ratio
    assert_allclose(drive_torque_limit(k, 0.5 * base_v), 4 * 2500.0 / p.motor_base_speed_rad_s)
    w = 100.0
    assert_allclose(drive_torque_limit(k, w * p.tyre_radius_m), 4 * 2500.0 / w)
    assert drive_torque_limit(k, 160.0 * p.tyre_radius_m) == 0.0
    dt = 0.01
    t, v_ref = ramp(dt)
    v, torque, state = closed_loop(p, v_ref, dt)
    lim = np.array([drive_torque_limit(k, x) for x in np.concatenate(([0.0], v[:-1]))])
    assert np.all(torque <= lim + 1e-9)
    saturated = np.isclose(torque, lim) & (v_ref > v)
    assert saturated.sum() > 1000  # 10 kW cannot follow 1 m/s^2
    # while saturated the integrator holds: it stays at what it had before saturation
    assert abs(state[0, DRIVER_INTEGRAL]) < 20.0


def test_batch_matches_single():
    k = DriverParams().kernel()
    state = np.array([[0.0], [1.0], [-2.0]])
    out = np.zeros((3, len(DRIVER_OUTPUTS)))
    vr = np.array([5.0, 10.0, 0.0])
    vn = vr + 0.01
    vm = np.array([4.0, 11.0, 0.5])
    ref = [driver_core(k, state[b, 0], vr[b], vn[b], vm[b], 0.01) for b in range(3)]
    driver_step(k, state, vr, vn, vm, 0.01, out)
    assert_allclose(out[:, DRIVER_OUT_TORQUE_DEMAND], [r[0] for r in ref])
    assert_allclose(state[:, 0], [r[2] for r in ref])

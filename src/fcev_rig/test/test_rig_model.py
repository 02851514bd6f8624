# SPDX-License-Identifier: Apache-2.0
"""The rig model: its actuator is the analytic rate-limited first-order response, its stack
the site's fuel cell model with the rig's own parameters, its sensor seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcev_rig.model import (
    RIG_OUTPUTS,
    ActuatorParams,
    RigParams,
    Sensor,
    SensorParams,
    actuator_core,
    rig_step,
)
from fcev_site1.fuel_cell import FuelCellParams, fuel_cell_core


def _response(lag_s, rate, p0, c, dt, n):
    k = ActuatorParams(lag_s=lag_s, rate_limit_w_per_s=rate).kernel()
    out = [p0]
    for _ in range(n):
        out.append(actuator_core(k, out[-1], c, dt))
    return np.asarray(out)


def _analytic(lag_s, rate, p0, c, t):
    """dP/dt = clip((c - P)/tau, -r, r) from P(0) = p0, closed form."""
    e0 = c - p0
    sign = math.copysign(1.0, e0)
    t_1 = max(abs(e0) - rate * lag_s, 0.0) / rate  # end of the ramp
    ramp = p0 + sign * rate * np.minimum(t, t_1)
    e_1 = sign * min(abs(e0), rate * lag_s)  # error when the lag takes over
    lag = c - e_1 * np.exp(-np.maximum(t - t_1, 0.0) / lag_s)
    return np.where(t < t_1, ramp, lag)


@pytest.mark.parametrize('dt', [0.001, 0.01, 0.037], ids=['1ms', '10ms', '37ms'])
def test_a_small_step_follows_the_first_order_lag_exactly(dt):
    n = round(1.0 / dt)
    got = _response(0.1, 1.0e9, 300.0, 500.0, dt, n)
    t = np.arange(n + 1) * dt
    expected = 500.0 - 200.0 * np.exp(-t / 0.1)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('dt', [0.001, 0.01, 0.037], ids=['1ms', '10ms', '37ms'])
def test_a_pure_rate_limit_ramps_at_the_limit_and_stops_at_the_command(dt):
    n = round(3.0 / dt)
    got = _response(0.0, 2000.0, 300.0, 5300.0, dt, n)
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(got, np.minimum(300.0 + 2000.0 * t, 5300.0), rtol=1e-12)


@pytest.mark.parametrize('p0,c', [(300.0, 6000.0), (6000.0, 300.0)], ids=['up', 'down'])
@pytest.mark.parametrize('dt', [0.001, 0.01, 0.037], ids=['1ms', '10ms', '37ms'])
def test_a_large_step_ramps_at_the_rate_limit_then_settles_with_the_lag(p0, c, dt):
    lag, rate = 0.2, 5000.0  # ramp for (5700 - 1000) / 5000 = 0.94 s, then the lag
    n = round(3.0 / dt)
    got = _response(lag, rate, p0, c, dt, n)
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(got, _analytic(lag, rate, p0, c, t), rtol=1e-12, atol=1e-9)
    slope = np.diff(got) / dt
    assert np.all(np.abs(slope) <= rate * (1 + 1e-12))
    i = round(0.5 / dt)  # within the ramp
    assert abs(got[i] - (p0 + math.copysign(rate * i * dt, c - p0))) < 1e-6


def test_an_euler_lag_would_be_told_apart_by_the_analytic_test():
    """The analytic comparison can fail: forward Euler misses it by far more than 1e-12."""
    dt, lag = 0.01, 0.1
    p = 300.0
    euler = [p]
    for _ in range(100):
        p = p + dt / lag * (500.0 - p)
        euler.append(p)
    t = np.arange(101) * dt
    assert np.max(np.abs(np.asarray(euler) - (500.0 - 200.0 * np.exp(-t / lag)))) > 1.0


def test_an_ideal_rig_with_the_models_stack_delivers_what_the_model_does():
    params = RigParams(actuator=ActuatorParams(lag_s=0.0, rate_limit_w_per_s=1.0e9))
    k = params.kernel()
    state = params.initial_state(1)
    out = np.zeros((1, len(RIG_OUTPUTS)))
    fc = params.fuel_cell.kernel()
    rc, h2 = state[0, 1], state[0, 2]
    for c in (300.0, 2500.0, 6000.0, 1200.0):
        rig_step(k, state, np.array([c]), 0.01, out)
        u, i, p, mdot, eff, rc, h2_next = fuel_cell_core(fc, rc, h2, c, 0.01)
        assert tuple(out[0]) == (u, i, p, mdot, h2, eff)
        h2 = h2_next


def test_more_ohmic_resistance_needs_more_current_and_hydrogen_for_the_same_power():
    base = RigParams(actuator=ActuatorParams(lag_s=0.0, rate_limit_w_per_s=1.0e9))
    worse = RigParams(
        actuator=base.actuator,
        fuel_cell=FuelCellParams(ohmic_resistance_ohm=0.00033, peak_power_w=6300.0),
    )
    outs = []
    for params in (base, worse):
        state = params.initial_state(1)
        out = np.zeros((1, len(RIG_OUTPUTS)))
        for _ in range(2000):  # 20 s at 4 kW: the RC branch settles
            rig_step(params.kernel(), state, np.array([4000.0]), 0.01, out)
        outs.append(out[0].copy())
    (u0, i0, p0, m0, _, e0), (u1, i1, p1, m1, _, e1) = outs
    assert p0 == pytest.approx(4000.0, rel=1e-9) and p1 == pytest.approx(4000.0, rel=1e-9)
    assert u1 < u0 and i1 > i0 and m1 > m0 and e1 < e0
    # steady state: N (E0 - (R + R_a) I) I = P; the current grows by about I^2 dR / (E0 - 2 R_t I)
    n, e0v, ra = 22, 1.037, 0.0006
    for r, i in ((0.0003, i0), (0.00033, i1)):
        assert n * (e0v - (r + ra) * i) * i == pytest.approx(4000.0, rel=1e-6)


def test_the_sensor_is_seeded_quantised_and_ideal_without_noise():
    true = np.array([15.0, 266.0, 3990.0, 2.8e-4, 0.01, 0.47])
    ideal = Sensor(SensorParams(), 1.2e8).measure(true)
    assert ideal[:2] == (15.0, 266.0) and ideal[2] == 15.0 * 266.0
    noisy = SensorParams(voltage_noise_v=0.05, current_noise_a=0.5, voltage_quantum_v=0.01)
    a = [Sensor(noisy, 1.2e8).measure(true) for _ in range(2)]
    assert a[0] == a[1]  # same seed, same readings
    u = a[0][0]
    assert u != 15.0 and abs(u / 0.01 - round(u / 0.01)) < 1e-9
    other = Sensor(SensorParams(voltage_noise_v=0.05, seed=2), 1.2e8).measure(true)
    assert other[0] != u


def test_a_rig_parameter_out_of_range_names_the_parameter():
    with pytest.raises(ValueError, match='actuator.lag_s'):
        RigParams.from_flat({'actuator.lag_s': -1.0})
    with pytest.raises(KeyError, match='actuator.tau'):
        RigParams.from_flat({'actuator.tau': 1.0})

# SPDX-License-Identifier: Apache-2.0
"""ECU and site composite: fuel cell limits and rate, regeneration, bus identity, WLTC."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.cycle import wltc_class3b
from fcev_site1.ecu import ECU_OUT_COMMAND, ECU_OUT_SETPOINT, EcuParams, ecu_step
from fcev_site1.fuel_cell import FuelCellParams
from fcev_site1.site import NO1, NS1, SITE1_OUTPUTS, SITE1_STATE, site1_step

Y = {name: i for i, name in enumerate(SITE1_OUTPUTS)}


def run_site(params, p_req, v_ref, dt):
    k = params.kernel()
    n = p_req.size
    state = params.initial_state(1)
    out = np.zeros((1, NO1))
    rows = np.zeros((n, NO1))
    for j in range(n):
        nxt = min(j + 1, n - 1)
        site1_step(
            k,
            state,
            v_ref[j : j + 1],
            v_ref[nxt : nxt + 1],
            v_ref[j : j + 1],
            p_req[j : j + 1],
            dt,
            out,
        )
        rows[j] = out[0]
    return {name: rows[:, i] for name, i in Y.items()}, state


def test_ecu_bounds_and_rate_limit():
    fc = FuelCellParams()
    k = EcuParams().kernel(fc)
    dt = 0.1
    rng = np.random.default_rng(3)
    p_req = np.repeat(rng.uniform(-30000.0, 40000.0, 60), 20)
    state = np.array([[fc.min_power_w]])
    out = np.zeros((1, 2))
    soc = np.array([0.55])
    sp = np.zeros(p_req.size)
    cmd = np.zeros(p_req.size)
    for j in range(p_req.size):
        ecu_step(k, state, p_req[j : j + 1], soc, dt, out)
        cmd[j], sp[j] = out[0, ECU_OUT_COMMAND], out[0, ECU_OUT_SETPOINT]
    for x in (cmd, sp):
        assert np.all((x >= fc.min_power_w) & (x <= fc.rated_power_w))
    assert (
        np.max(np.abs(np.diff(np.concatenate(([fc.min_power_w], sp)))))
        <= fc.power_rate_limit_w_per_s * dt + 1e-9
    )
    # regeneration commands the minimum; traction commands p_req + SOC correction
    assert np.all(cmd[p_req < 0] == fc.min_power_w)
    pos = (p_req > 0) & (p_req < 5000)
    assert_allclose(cmd[pos], np.clip(p_req[pos] + 50000.0 * 0.05, 300.0, 6000.0))


@pytest.mark.parametrize(
    ('case', 'p_req'), [('idle', 0.0), ('rated', 25000.0), ('regen', -10000.0)]
)
def test_bus_identity_and_power_split(params, case, p_req):
    dt, n = 0.1, 300
    y, state = run_site(params, np.full(n, p_req), np.zeros(n), dt)
    assert_allclose(y['source_power'], y['fc_power'] + y['bat_power'], rtol=1e-12, atol=1e-9)
    assert_allclose(y['unserved_power'], p_req - y['source_power'], atol=1e-9)
    assert_allclose(y['unserved_power'], 0.0, atol=1e-6)
    assert_allclose(y['bat_power'], y['bat_voltage'] * y['bat_current'], rtol=1e-12)
    assert_allclose(y['fc_power'], y['fc_voltage'] * y['fc_current'], rtol=1e-12)
    assert np.all((y['fc_power'] >= 300.0 - 1e-6) & (y['fc_power'] <= 6000.0 + 1e-6))
    if case == 'regen':
        # fuel cell idles, the battery takes the regenerated power and the idle power
        assert_allclose(y['fc_power'], 300.0, rtol=1e-9)
        assert np.all(y['bat_current'] < 0.0)
        assert np.all(np.diff(y['soc']) > 0.0)
    if case == 'rated':
        assert_allclose(y['fc_power'][-1], 6000.0)  # rate-limited rise 300 -> 6000 W in 5.7 s
        assert_allclose(y['fc_power'][:10], 300.0 + 100.0 * np.arange(1, 11), rtol=1e-9)
    if case == 'idle':
        # below the SOC target the fuel cell charges the battery at zero demand
        assert np.all(y['fc_power'] >= 300.0)


def test_unserved_when_battery_limit_binds(params):
    n = 50
    y, _ = run_site(params, np.full(n, -40000.0), np.zeros(n), 0.1)
    assert_allclose(y['bat_current'], -45.0)
    assert np.all(y['unserved_power'] < -20000.0)


def quasi_static_power_request(v, dt):
    """Electrical demand of the default vehicle on the cycle (90 % motor efficiency)."""
    a = np.append(np.diff(v) / dt, 0.0)
    force = 1600 * 1.05 * a + 1600 * 9.81 * 0.01 * (v > 0) + 0.5 * 1.2 * 0.35 * 2.8 * v**2
    p_wheel = force * v
    return p_wheel, np.where(p_wheel > 0, p_wheel / (0.92 * 0.9), p_wheel * 0.92 * 0.9)


def test_wltc_traction_is_served(params):
    dt = 0.1
    _, v = wltc_class3b().on_grid(dt)
    p_wheel, p_req = quasi_static_power_request(v, dt)
    assert_allclose(p_wheel.max(), 49.9e3, rtol=0.01)  # the ~49 kW peak at the wheels
    y, state = run_site(params, p_req, v, dt)
    traction = p_req > 0
    assert np.max(y['unserved_power'][traction]) < 1e-6
    assert_allclose(y['source_power'][traction], p_req[traction], rtol=1e-9)
    assert np.all((y['fc_power'] >= 300.0 - 1e-6) & (y['fc_power'] <= 6000.0 + 1e-6))
    assert np.all((y['bat_current'] <= 500.0) & (y['bat_current'] >= -45.0))
    assert 0.3 < y['soc'][-1] < 0.6
    # hydrogen: Faraday over the whole cycle (22 cells, 2 % purge)
    q = np.sum(y['fc_current']) * dt
    assert_allclose(
        state[0, SITE1_STATE.index('h2_consumed')],
        1.02 * 22 * q / (2 * 96485.33212) * 2.01588e-3,
        rtol=1e-9,
    )


def test_batch_elements_are_independent(params):
    k = params.kernel()
    B = 4
    state = params.initial_state(B)
    out = np.zeros((B, NO1))
    v = np.array([0.0, 5.0, 10.0, 20.0])
    p_req = np.array([0.0, 8000.0, -5000.0, 30000.0])
    for _ in range(5):
        site1_step(k, state, v, v + 0.01, v, p_req, 0.01, out)
    for b in range(B):
        s1 = params.initial_state(1)
        o1 = np.zeros((1, NO1))
        for _ in range(5):
            site1_step(
                k, s1, v[b : b + 1], v[b : b + 1] + 0.01, v[b : b + 1], p_req[b : b + 1], 0.01, o1
            )
        assert_allclose(out[b], o1[0])
        assert_allclose(state[b], s1[0])
    assert state.shape == (B, NS1) and len(SITE1_STATE) == NS1


@numba.njit(cache=True)
def _engine_like_loop(p, state, v, p_req, dt, out):
    n = v.size
    batch = state.shape[0]
    vr = np.empty(batch)
    vn = np.empty(batch)
    pr = np.empty(batch)
    total = 0.0
    for j in range(n):
        vr[:] = v[j]
        vn[:] = v[min(j + 1, n - 1)]
        pr[:] = p_req[j]
        site1_step(p, state, vr, vn, vr, pr, dt, out)
        total += out[0, 1] * dt
    return total


def test_callable_from_njit_loop(params):
    dt = 0.1
    _, v = wltc_class3b().on_grid(dt)
    _, p_req = quasi_static_power_request(v, dt)
    state = params.initial_state(16)
    out = np.zeros((16, NO1))
    energy = _engine_like_loop(params.kernel(), state, v, p_req, dt, out)
    y, ref_state = run_site(params, p_req, v, dt)
    assert_allclose(energy, np.sum(y['source_power']) * dt, rtol=1e-12)
    assert_allclose(state, np.repeat(ref_state, 16, axis=0), rtol=1e-12)


def test_initial_state(params):
    s = params.initial_state(2)
    names = dict(zip(SITE1_STATE, s[0]))
    assert names['soc'] == 0.6 and names['bat_temperature'] == 298.15
    assert names['fc_power_setpoint'] == 300.0 and names['h2_consumed'] == 0.0
    # fuel cell starts in steady state at idle: no voltage transient in the first step
    y, _ = run_site(params, np.zeros(3), np.zeros(3), 1e-4)
    assert_allclose(y['fc_voltage'], y['fc_voltage'][0], rtol=1e-9)

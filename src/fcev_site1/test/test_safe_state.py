# SPDX-License-Identifier: Apache-2.0
"""Site-1 safe state: torque and bus load ramp to zero, fuel cell to idle, driver frozen."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.safe_state import SafeState1
from fcev_site1.site import (
    NO1,
    S1_DRIVER_INTEGRAL,
    S1_FC_SETPOINT,
    S1_H2_CONSUMED,
    SITE1_OUTPUTS,
    load_site1_params,
    site1_safe_step,
    site1_step,
)

Y = {name: i for i, name in enumerate(SITE1_OUTPUTS)}
DT = 0.01
NS = 1_000_000_000


@pytest.fixture(scope='module')
def params():
    return load_site1_params()


def _rated_state(params, p_req_w: float, seconds: float = 20.0):
    """State after driving at 15 m/s with the motors drawing ``p_req_w``."""
    k = params.kernel()
    state = params.initial_state(1)
    out = np.zeros((1, NO1))
    v = np.array([15.0])
    p = np.array([p_req_w])
    for _ in range(round(seconds / DT)):
        site1_step(k, state, v, v, v, p, DT, out)
    return k, state, out


@pytest.mark.parametrize(
    'p_req_w', [20000.0, 3000.0, -8000.0], ids=['driving_20kW', 'part_load_3kW', 'regen_8kW']
)
def test_ramps_to_zero_and_idles_the_fuel_cell(params, p_req_w):
    k, state, out = _rated_state(params, p_req_w)
    torque0 = float(out[0, Y['torque_demand']])
    safe = SafeState1(round(1.0 * NS))
    safe.enter(0, torque0, p_req_w)
    integral = state[0, S1_DRIVER_INTEGRAL]
    setpoint0 = float(state[0, S1_FC_SETPOINT])
    rows = []
    tq, load = np.zeros(1), np.zeros(1)
    v = np.array([15.0])
    for j in range(1, 1001):  # 10 s
        tq[0], load[0] = safe.values(j * round(DT * NS))
        site1_safe_step(k, state, v, tq, v, load, DT, out)
        rows.append(out[0].copy())
    rows = np.array(rows)
    t = np.arange(1, 1001) * DT
    ramp = np.clip(1.0 - t / 1.0, 0.0, None)
    assert_allclose(rows[:, Y['torque_demand']], torque0 * ramp, atol=1e-9)
    assert_allclose(rows[:, Y['power_request']], p_req_w * ramp, atol=1e-9)
    # the driver's integrator is frozen
    assert state[0, S1_DRIVER_INTEGRAL] == integral
    # fuel cell: commanded to idle; the set-point moves from its value at the outage
    # straight to idle at the rate limit, sp(t) = sp0 + clip(idle - sp0, -r t, r t)
    idle = params.fuel_cell.min_power_w
    rate = params.fuel_cell.power_rate_limit_w_per_s
    assert np.all(rows[:, Y['fc_power_command']] == idle)
    expected = setpoint0 + np.clip(idle - setpoint0, -rate * t, rate * t)
    assert_allclose(rows[:, Y['fc_power_setpoint']], expected, rtol=0, atol=1e-6)
    if p_req_w > idle:  # the ramp is really exercised: 6 kW and 3 kW down to 300 W
        assert setpoint0 >= 10 * idle and expected[0] > expected[-1] == idle
    assert_allclose(rows[-1, Y['fc_power']], idle, rtol=0.02)
    # bus balance: the sources serve the (ramped) load
    served = rows[:, Y['fc_power']] + rows[:, Y['bat_power']]
    assert_allclose(served, rows[:, Y['power_request']], atol=1e-6)
    # hydrogen keeps flowing at the idle rate (Faraday), never backwards
    assert np.all(np.diff(rows[:, Y['h2_consumed']]) > 0.0)
    assert state[0, S1_H2_CONSUMED] > rows[0, Y['h2_consumed']]


def test_invalid_ramp_is_refused():
    with pytest.raises(ValueError, match='safe_state.ramp_s'):
        SafeState1(0)

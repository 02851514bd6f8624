# SPDX-License-Identifier: Apache-2.0
"""Site-2 safe state: brake to a stop at the configured deceleration and stay stopped."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site2.safe_state import safe_torque_demand
from fcev_site2.site import OUT_ACCELERATION, OUT_BRAKE_FORCE, OUT_VEHICLE_SPEED

DT = 0.01


@pytest.mark.parametrize(
    ('speed_m_s', 'decel_m_s2'),
    [(20.0, 2.0), (8.0, 2.0), (30.0, 4.0)],
    ids=['urban_72kmh', 'slow_29kmh', 'motorway_108kmh_firm'],
)
def test_brakes_to_a_stop_at_the_deceleration(default_params, run_constant, speed_m_s, decel_m_s2):
    torque = safe_torque_demand(default_params.kernel(), decel_m_s2)
    assert torque < 0.0
    t_stop = speed_m_s / decel_m_s2
    steps = int(1.5 * t_stop / DT) + 200
    rows, state = run_constant(default_params, speed_m_s, torque, steps=steps, dt=DT)
    v = rows[:, OUT_VEHICLE_SPEED]
    moving = v > 0.5
    # the brakes alone give the deceleration; rolling and air resistance add to it
    decel = -rows[moving, OUT_ACCELERATION]
    assert np.all(decel >= decel_m_s2 * 0.999)
    # rolling (m g f / m delta = 0.093 m/s^2) and air (rho cd A v^2 / 2 m delta) resistance
    assert np.all(decel <= decel_m_s2 + 0.094 + 3.6e-4 * speed_m_s**2)
    stopped = int(np.argmax(v == 0.0))
    assert v[stopped] == 0.0
    assert_allclose(stopped * DT, t_stop, rtol=0.1)
    # stays stopped: the speed never goes negative, the brake holds the car
    assert np.all(v[stopped:] == 0.0)
    assert np.all(rows[stopped + 1 :, OUT_BRAKE_FORCE] >= 0.0)
    assert state[0] == 0.0


@pytest.mark.parametrize('decel', [0.0, -1.0, float('nan')], ids=['zero', 'negative', 'nan'])
def test_invalid_deceleration_is_refused(default_params, decel):
    with pytest.raises(ValueError, match='safe_state.deceleration_mps2'):
        safe_torque_demand(default_params.kernel(), decel)

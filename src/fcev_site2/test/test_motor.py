# SPDX-License-Identifier: Apache-2.0
"""E-motor envelope, loss model and brake blending (labelled operating points)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site2.motor import loss_coefficients, motor_efficiency, motor_torque_limit
from fcev_site2.params import load_site2_params
from fcev_site2.site import SITE2_OUTPUTS

Y = {name: i for i, name in enumerate(SITE2_OUTPUTS)}
R = 0.3  # tyre radius [m], ratio 1: w = v / R
ETA_T = 0.92


def test_idle_at_standstill_draws_nothing(default_params, run_constant):
    rows, state = run_constant(default_params, 0.0, 0.0, steps=100)
    for name in (
        'vehicle_speed',
        'motor_torque',
        'motor_speed',
        'motor_electrical_power',
        'power_request',
        'brake_force',
        'acceleration',
        'distance',
    ):
        assert_allclose(rows[:, Y[name]], 0.0, atol=0.0, err_msg=name)
    assert_allclose(rows[:, Y['motor_efficiency']], default_params.motor.efficiency_min)


def test_rated_point_has_rated_efficiency(default_params, run_constant):
    m = default_params.motor
    v = m.base_speed_rad_s * R
    torque = m.n_motors * m.rated_torque_nm
    rows, _ = run_constant(default_params, v, torque)
    assert_allclose(rows[0, Y['motor_speed']], m.base_speed_rad_s, rtol=1e-12)
    assert_allclose(rows[0, Y['motor_torque']], 4 * 8000.0 / 80.0, rtol=1e-12)
    assert_allclose(rows[0, Y['motor_efficiency']], 0.92, rtol=1e-12)
    assert_allclose(rows[0, Y['motor_electrical_power']], 4 * 8000.0 / 0.92, rtol=1e-12)
    assert_allclose(rows[0, Y['power_request']], rows[0, Y['motor_electrical_power']])
    assert_allclose(rows[0, Y['drive_force']], torque * ETA_T / R, rtol=1e-12)


def test_loss_model_terms_reproduce_rated_loss():
    k_c, k_i, k_w, c0 = loss_coefficients(8000.0, 80.0, 0.92, 0.6, 0.25, 0.05)
    t_r = 8000.0 / 80.0
    loss = k_c * t_r**2 + k_i * 80.0 + k_w * 80.0**3 + c0
    assert_allclose(loss, 8000.0 * (1 / 0.92 - 1), rtol=1e-12)
    assert_allclose(
        [k_c * t_r**2, k_i * 80.0, k_w * 80.0**3, c0],
        np.array([0.6, 0.25, 0.05, 0.1]) * loss,
        rtol=1e-12,
    )
    # generating at the rated point loses the same power: eta = 1 - loss / P
    eta_gen = motor_efficiency(-t_r, 80.0, k_c, k_i, k_w, c0, 0.5, 0.97)
    assert_allclose(eta_gen, 1 - loss / 8000.0, rtol=1e-12)
    # clipped at low speed / high torque
    assert motor_efficiency(400.0, 1.0, k_c, k_i, k_w, c0, 0.5, 0.97) == 0.5


@pytest.mark.parametrize(
    'label, speed_m_s, expected_total_nm',
    [
        ('below base speed: max torque', 9.0, 4 * 25000.0 / 80.0),
        ('above base speed: peak power', 30.0, 4 * 25000.0 / 100.0),
        ('above max speed: no torque', 50.0, 0.0),
    ],
)
def test_envelope_limits_motoring(
    default_params, label, speed_m_s, expected_total_nm, run_constant
):
    rows, _ = run_constant(default_params, speed_m_s, 5000.0)
    assert_allclose(rows[0, Y['motor_torque']], expected_total_nm, rtol=1e-12, err_msg=label)
    assert_allclose(rows[0, Y['motor_torque_limit']], expected_total_nm, rtol=1e-12, err_msg=label)
    assert rows[0, Y['motor_mechanical_power']] <= 4 * 25000.0 * (1 + 1e-12)


def test_envelope_paper_literal_preset(run_constant):
    params = load_site2_params(preset='paper_literal')
    rows, _ = run_constant(params, 9.0, 5000.0)
    assert_allclose(rows[0, Y['motor_torque']], 4 * 2500.0 / 80.0, rtol=1e-12)
    rows, _ = run_constant(params, 30.0, 5000.0)
    assert_allclose(rows[0, Y['motor_mechanical_power']], 4 * 2500.0, rtol=1e-12)


def test_regen_within_limits_has_no_friction(default_params, run_constant):
    rows, _ = run_constant(default_params, 20.0, -100.0)
    w = 20.0 / R
    eta = rows[0, Y['motor_efficiency']]
    assert_allclose(rows[0, Y['motor_torque']], -100.0)
    assert_allclose(rows[0, Y['motor_electrical_power']], -100.0 * w * eta, rtol=1e-12)
    assert 0.8 < eta < 0.97
    assert rows[0, Y['brake_force']] == 0.0
    assert_allclose(rows[0, Y['drive_force']], -100.0 / (ETA_T * R), rtol=1e-12)


def test_regen_power_limit_and_friction_takes_the_rest(default_params, run_constant):
    rows, _ = run_constant(default_params, 20.0, -1000.0)
    assert_allclose(rows[0, Y['motor_electrical_power']], -10000.0, rtol=1e-9)
    # the demanded wheel force is delivered: regenerative + friction
    wheel = -rows[0, Y['drive_force']] + rows[0, Y['brake_force']]
    assert_allclose(wheel, 1000.0 / (ETA_T * R), rtol=1e-12)
    assert rows[0, Y['brake_force']] > 0.5 * wheel


@pytest.mark.parametrize(
    'label, speed_m_s, share',
    [
        ('standstill: no regeneration', 0.0, 0.0),
        ('half the fade speed: smoothstep 0.5', 1.0, 0.5),
        ('quarter: smoothstep 0.15625', 0.5, 0.15625),
        ('fade speed: full', 2.0, 1.0),
    ],
)
def test_regen_fades_out_at_low_speed(default_params, label, speed_m_s, share, run_constant):
    rows, _ = run_constant(default_params, speed_m_s, -3000.0)
    limit = rows[0, Y['motor_torque_limit']]
    assert_allclose(
        -rows[0, Y['motor_torque']], share * limit, rtol=1e-12, atol=1e-12, err_msg=label
    )
    wheel = -rows[0, Y['drive_force']] + rows[0, Y['brake_force']]
    assert_allclose(wheel, 3000.0 / (ETA_T * R), rtol=1e-12, err_msg=label)


def test_torque_limit_function_is_continuous_at_base_speed():
    t_max = 25000.0 / 80.0
    below = motor_torque_limit(80.0 - 1e-9, t_max, 25000.0, 150.0)
    above = motor_torque_limit(80.0 + 1e-9, t_max, 25000.0, 150.0)
    assert_allclose([below, above], t_max, rtol=1e-9)
    assert motor_torque_limit(150.0, t_max, 25000.0, 150.0) == 0.0

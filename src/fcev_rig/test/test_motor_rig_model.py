# SPDX-License-Identifier: Apache-2.0
"""The motor rig model: its torque follows the analytic rate-limited lag within the bench's
envelope, it draws what site 2's motor model draws for the same torque and speed when it
has the site's motors, a bench 5 % less efficient at its rated point draws more, and its
sensor is seeded and quantised."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_rig.components import RIG_MODELS
from fcev_rig.motor import (
    MOTOR_RIG_OUTPUTS,
    MotorActuatorParams,
    MotorRigParams,
    MotorSensor,
    MotorSensorParams,
    motor_rig_step,
)
from fcev_site2.motor import motors_power
from fcev_site2.params import MotorParams, Site2Params

DT = 0.01
IDEAL = MotorActuatorParams(lag_s=0.0, rate_limit_nm_per_s=1.0e9)


def _run(params, commands):
    """Outputs of the rig for each (total torque, speed) command, one step each."""
    kernel, state = params.kernel(), params.initial_state(1)
    out = np.zeros((1, len(MOTOR_RIG_OUTPUTS)))
    rows = []
    for torque, speed in commands:
        motor_rig_step(kernel, state, np.array([[torque, speed]]), DT, out)
        rows.append(out[0].copy())
    return np.asarray(rows)


def _site_power(torque, speed):
    """Electrical power site 2's model draws for a total torque at a shaft speed [W]."""
    _eta, _p_mech, p_elec = motors_power(Site2Params().kernel(), torque, speed)
    return p_elec


#: Operating points (total torque [N*m], shaft speed [rad/s]) inside the envelope,
#: motoring and generating.
POINTS = [(400.0, 30.0), (1000.0, 60.0), (120.0, 100.0), (-300.0, 40.0), (-80.0, 120.0)]


def test_an_ideal_rig_with_the_sites_motors_draws_what_the_site_model_does():
    got = _run(MotorRigParams(actuator=IDEAL), POINTS)
    for (torque, speed), (t, w, p_e) in zip(POINTS, got):
        assert (t, w) == (torque, speed)
        assert p_e == _site_power(torque, speed)


@pytest.mark.parametrize('lag_s', [0.02, 0.1], ids=['20ms', '100ms'])
def test_the_torque_follows_the_first_order_lag_of_the_command(lag_s):
    params = MotorRigParams(actuator=MotorActuatorParams(lag_s=lag_s, rate_limit_nm_per_s=1e9))
    got = _run(params, [(800.0, 50.0)] * 50)
    t = np.arange(1, 51) * DT
    np.testing.assert_allclose(got[:, 0], 800.0 * (1.0 - np.exp(-t / lag_s)), rtol=1e-12)


def test_the_rate_limit_is_per_motor():
    params = MotorRigParams(actuator=MotorActuatorParams(lag_s=0.0, rate_limit_nm_per_s=1000.0))
    got = _run(params, [(1200.0, 50.0)] * 40)
    # four motors at 1000 N*m/s each: 40 N*m per 10 ms step in total, up to the command
    np.testing.assert_allclose(got[:, 0], np.minimum(40.0 * np.arange(1, 41), 1200.0))


def test_the_bench_cannot_exceed_its_own_envelope():
    motor = MotorParams(peak_power_w=12000.0)  # 150 N*m per motor below 80 rad/s
    got = _run(MotorRigParams(actuator=IDEAL, motor=motor), [(1000.0, 40.0), (-1000.0, 120.0)])
    assert got[0, 0] == pytest.approx(4 * 150.0)
    assert got[1, 0] == pytest.approx(-4 * 12000.0 / 120.0)


def test_a_bench_five_percent_less_efficient_draws_more_and_regenerates_less():
    base = MotorRigParams(actuator=IDEAL)
    worse = MotorRigParams(actuator=IDEAL, motor=MotorParams(rated_efficiency=0.874))
    p_base, p_worse = _run(base, POINTS)[:, 2], _run(worse, POINTS)[:, 2]
    assert np.all(p_worse > p_base)  # motoring: more drawn; generating: less fed back
    # at the rated point of one motor (100 N*m, 80 rad/s) the efficiency is the rated one
    rated = _run(worse, [(4 * 100.0, 80.0)])[0]
    assert rated[0] * rated[1] / rated[2] == pytest.approx(0.874, rel=1e-12)


def test_the_sensor_is_seeded_quantised_and_ideal_without_noise():
    true = np.array([800.0, 50.0, 47000.0])
    torques, speeds, power = MotorSensor(MotorSensorParams(), 4).measure(true)
    assert torques == [200.0] * 4 and speeds == [50.0] * 4 and power == 47000.0
    noisy = MotorSensorParams(torque_noise_nm=2.0, speed_noise_rad_s=0.1, torque_quantum_nm=0.5)
    a, b = (MotorSensor(noisy, 4).measure(true) for _ in range(2))
    assert a == b  # same seed, same readings
    assert len(set(a[0])) > 1 and all(abs(t / 0.5 - round(t / 0.5)) < 1e-12 for t in a[0])
    other = MotorSensor(MotorSensorParams(torque_noise_nm=2.0, seed=2), 4).measure(true)
    assert other[0] != a[0]


def test_the_sensor_noise_has_the_given_standard_deviation():
    sensor = MotorSensor(MotorSensorParams(torque_noise_nm=2.0, power_noise_w=50.0), 4)
    readings = [sensor.measure(np.array([800.0, 50.0, 47000.0])) for _ in range(4000)]
    torques = np.array([r[0] for r in readings]).ravel()
    powers = np.array([r[2] for r in readings])
    assert np.std(torques) == pytest.approx(2.0, rel=0.05)
    assert np.mean(torques) == pytest.approx(200.0, abs=0.1)
    assert np.std(powers) == pytest.approx(50.0, rel=0.05)


def test_a_motor_rig_parameter_out_of_range_names_the_parameter():
    with pytest.raises(ValueError, match='actuator.rate_limit_nm_per_s'):
        MotorRigParams.from_flat({'actuator.rate_limit_nm_per_s': 0.0})
    with pytest.raises(ValueError, match='motor.rated_efficiency'):
        MotorRigParams.from_flat({'motor': {'rated_efficiency': 1.2}})
    with pytest.raises(KeyError, match='actuator.rate_limit_w_per_s'):
        MotorRigParams.from_flat({'actuator.rate_limit_w_per_s': 1.0})


@pytest.mark.parametrize('component', sorted(RIG_MODELS))
def test_every_rig_model_round_trips_its_dotted_parameters(component):
    params = RIG_MODELS[component].params
    default = params()
    assert params.from_flat(default.to_flat()) == default
    assert sorted(default.to_flat()) == sorted(params.known_names())

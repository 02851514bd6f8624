# SPDX-License-Identifier: Apache-2.0
"""The linearised closed loop of :mod:`fcev_observer.loop_stability` and ``fcev-lambda``.

The model is checked against the kernels it linearises (site 1's driver, site 2's vehicle,
the sliding observer), against its own two forms (step map and characteristic polynomial),
against the loop's known limits (no delay: the PI and vehicle poles; no driver: the
observer's error system) and against the continuous-time quasi-polynomial.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.polynomial import polynomial as poly

from fcev_observer.compensators import CompensatorConfig
from fcev_observer.lambda_cli import main
from fcev_observer.loop_stability import (
    REGIMES,
    LinearLoop,
    LoopParams,
    analyse_loop,
    delay_steps,
    error_system_limit,
    observer_response,
    stable_lambda_ranges,
)
from fcev_site1.driver import driver_core
from fcev_site1.site import load_site1_params
from fcev_site2.params import load_site2_params
from fcev_site2.site import NO2, STATE_SPEED, site2_step

PARAMS = LoopParams.from_sites()
DT = PARAMS.step_s


def _s(z: complex, dt: float = DT) -> complex:
    return complex(np.log(complex(z))) / dt


def _radius(params, steps, lam, regime, speed=0.0):
    return float(np.max(np.abs(LinearLoop(params, (lam, lam), regime, speed).roots(steps))))


@pytest.mark.parametrize(
    'steps,lambdas,regime,speed',
    [
        ((0, 0), (None, None), 'drive', 0.0),
        ((0, 0), (1.0, 1.0), 'brake', 5.0),
        ((3, 5), (1.0, 0.7), 'drive', 20.0),
        ((4, 0), (None, 2.0), 'brake', 0.0),
        ((25, 25), (1.5, 1.5), 'brake', 20.0),
    ],
    ids=['no-delay-hold', 'no-delay-sliding', 'asymmetric', 'hold-and-sliding', 'paper-250ms'],
)
def test_the_step_map_has_the_characteristic_polynomial(steps, lambdas, regime, speed):
    """det(zI - M) = z^(n - deg chi) chi(z): the two forms are the same loop."""
    loop = LinearLoop(PARAMS, lambdas, regime, speed)
    m = loop.matrix(steps)
    chi = loop.polynomial(steps)
    extra = m.shape[0] - (chi.size - 1)
    assert extra >= 0 and chi[-1] == 1.0
    for z in 1.05 * np.exp(1j * np.array([0.3, 1.1, 2.9])):
        det = np.linalg.det(z * np.eye(m.shape[0]) - m)
        assert det == pytest.approx(z**extra * poly.polyval(z, chi), rel=1e-9)


@pytest.mark.parametrize('regime,torque', [('drive', 200.0), ('brake', -300.0)], ids=REGIMES)
def test_the_vehicle_gains_are_the_derivatives_of_the_site2_kernel(regime, torque):
    """b dt = dv_{k+1}/dT and 1 - a dt = dv_{k+1}/dv_k at 15 m/s (brake: regeneration at
    its power limit, the friction brakes take the rest)."""
    kernel = load_site2_params().kernel()
    v0, dt = 15.0, DT

    def v_next(v, t):
        state = load_site2_params().initial_state(1)
        state[0, STATE_SPEED] = v
        site2_step(kernel, state, np.array([t]), np.array([0.0]), dt, np.zeros((1, NO2)))
        return state[0, STATE_SPEED]

    b, a = PARAMS.plant(regime, v0)
    d_torque = (v_next(v0, torque + 1.0) - v_next(v0, torque - 1.0)) / 2.0
    d_speed = (v_next(v0 + 1e-3, torque) - v_next(v0 - 1e-3, torque)) / 2e-3
    assert d_torque == pytest.approx(b * dt, rel=1e-7)
    assert d_speed == pytest.approx(1.0 - a * dt, rel=1e-9)


def test_the_driver_gains_are_the_derivatives_of_the_site1_kernel():
    """dT/dv_hat = -K_p, dT/dz = K_i, dz_{k+1}/dv_hat = -dt off the torque limits."""
    k = load_site1_params().kernel().driver

    def driver(z, v_hat):
        torque, _, z_next = driver_core(k, z, 15.0, 15.001, v_hat, DT)
        return torque, z_next

    (t_hi, z_hi), (t_lo, z_lo) = driver(1.0, 14.6), driver(1.0, 14.4)
    assert (t_hi - t_lo) / 0.2 == pytest.approx(-PARAMS.kp_nm_per_mps, rel=1e-9)
    assert (z_hi - z_lo) / 0.2 == pytest.approx(-DT, rel=1e-9)
    assert (driver(1.1, 14.5)[0] - driver(0.9, 14.5)[0]) / 0.2 == pytest.approx(
        PARAMS.ki_nm_per_m, rel=1e-9
    )


@pytest.mark.parametrize('lam', [None, 0.5, 1.5], ids=['hold', 'lambda-0.5', 'lambda-1.5'])
@pytest.mark.parametrize('delay_s', [0.0, 0.25, 0.5])
@pytest.mark.parametrize('frequency_hz', [0.1, 0.3])
def test_the_observer_model_is_the_compensator_kernel(
    lam, delay_s, frequency_hz, run_grid, constant_arrivals
):
    """A sine through the kernel (engine timing) leaves with the gain G(e^{j omega dt})."""
    n = int(100.0 / DT)
    t = np.arange(n) * DT
    w = 2.0 * math.pi * frequency_hz
    x = np.sin(w * t)
    config = (
        CompensatorConfig.from_dict({'type': 'none'})
        if lam is None
        else CompensatorConfig.from_dict({'type': 'sliding', 'lambda': lam})
    )
    est = run_grid(config, x, constant_arrivals(n, DT, delay_s), DT)
    steady = t > 60.0
    basis = np.column_stack([np.sin(w * t[steady]), np.cos(w * t[steady])])
    (re, im), *_ = np.linalg.lstsq(basis, est[steady], rcond=None)
    expected = observer_response(lam, delay_steps(delay_s, DT), DT, frequency_hz)
    assert complex(re, im) == pytest.approx(expected, abs=1e-9)


def test_without_delay_and_compensation_the_loop_has_the_pi_vehicle_poles():
    """s^2 + (a + b K_p) s + b K_i = 0; the sampled loop (one step of exchange each way,
    explicit Euler) approaches it as O(dt)."""
    b, a = PARAMS.plant('drive', 20.0)
    poles = np.sort(np.roots([1.0, a + b * PARAMS.kp_nm_per_mps, b * PARAMS.ki_nm_per_m]).real)
    assert poles == pytest.approx([-0.436026, -0.125593], abs=1e-6)
    for dt, rel in ((0.01, 0.02), (0.001, 0.002)):
        z = LinearLoop(replace(PARAMS, step_s=dt), (None, None), 'drive', 20.0).roots((0, 0))
        sampled = np.sort([_s(r, dt).real for r in z[:2]])
        assert np.all(np.abs(sampled - poles) <= rel * np.abs(poles))
    found = LinearLoop(PARAMS, (None, None), 'drive', 20.0).continuous_roots(
        poles + 0.01, (0.0, 0.0)
    )
    assert np.sort(found.real) == pytest.approx(poles, abs=1e-9)


@pytest.mark.parametrize('delay_s', [0.25, 0.4, 0.5])
def test_without_the_driver_the_observers_error_system_limit_is_recovered(delay_s):
    """As the driver gains go to 0 the stable gains tend to those of the sampled error
    system z^D (z - 1) + dt lambda = 0, as the square root of the gains (two nearly
    marginal observers in series amplify any loop), and those tend to pi/(2 t_d)."""
    limit = error_system_limit(delay_s, DT)
    gaps = []
    for scale in (1e-2, 1e-4):
        weak = replace(
            PARAMS,
            kp_nm_per_mps=scale * PARAMS.kp_nm_per_mps,
            ki_nm_per_m=scale * PARAMS.ki_nm_per_m,
        )
        ((lo, hi),) = stable_lambda_ranges(delay_s, delay_s, weak, speed_mps=20.0)
        assert lo == 0.0 and hi < limit
        gaps.append(1.0 - hi / limit)
    assert gaps[1] < 0.005
    assert 7.0 < gaps[0] / gaps[1] < 14.0
    # 2 D sin(pi/(4D + 2)) = pi/2 (1 - 1/(2D + 1)) to 1 %: the sampled observer lags dt/2 more
    steps = delay_steps(delay_s, DT)
    assert math.pi / 2 - limit * delay_s == pytest.approx(math.pi / 2 / (2 * steps + 1), rel=0.01)
    assert error_system_limit(delay_s, 1e-4) * delay_s == pytest.approx(math.pi / 2, rel=3e-4)


def test_the_sampled_loop_converges_to_the_quasi_polynomial_as_the_step_shrinks():
    """Rightmost root at 500 ms, lambda 1, braking: the gap halves with dt."""
    exact = None
    gaps = []
    for dt in (0.01, 0.005):
        z = LinearLoop(replace(PARAMS, step_s=dt), (1.0, 1.0)).roots((delay_steps(0.5, dt),) * 2)
        seeds = np.array([_s(r, dt) for r in z[:6]])
        found = LinearLoop(PARAMS, (1.0, 1.0)).continuous_roots(seeds, (0.5, 0.5))
        exact = found[0] if exact is None else exact
        assert found[0] == pytest.approx(exact, abs=1e-9)
        gaps.append(abs(_s(z[0], dt) - exact))
    assert exact.real > 0 and abs(exact.imag) / (2 * math.pi) == pytest.approx(0.27, abs=0.01)
    assert gaps[0] < 0.03
    assert 1.6 < gaps[0] / gaps[1] < 2.5


@pytest.mark.parametrize(
    'delays',
    [(0.25, 0.25), (0.4, 0.4), (0.5, 0.5), (0.3, 0.5)],
    ids=['250ms', '400ms', '500ms', '300-500ms'],
)
def test_the_stable_gain_range_is_where_the_spectral_radius_is_below_one(delays):
    ((lo, hi),) = stable_lambda_ranges(*delays)
    steps = tuple(delay_steps(d, DT) for d in delays)
    top = min(error_system_limit(d, DT) for d in delays)
    assert lo == 0.0 and hi < top
    assert max(_radius(PARAMS, steps, 0.99 * hi, r) for r in REGIMES) < 1.0
    assert max(_radius(PARAMS, steps, 1.01 * hi, r) for r in REGIMES) > 1.0
    for lam in np.linspace(0.05, 0.99 * top, 12):
        stable = max(_radius(PARAMS, steps, lam, r) for r in REGIMES) < 1.0
        assert stable == (lo < lam < hi), lam


def test_braking_is_the_binding_regime_and_exchanging_the_delays_changes_nothing():
    """The brake's force per torque is 1/eta_t^2 times the drive's: a higher loop gain."""
    assert PARAMS.brake_force_per_torque / PARAMS.drive_force_per_torque == pytest.approx(
        1 / 0.92**2
    )
    both = stable_lambda_ranges(0.5, 0.5)
    drive = stable_lambda_ranges(0.5, 0.5, regimes=('drive',))
    assert both[0][1] < drive[0][1]
    assert stable_lambda_ranges(0.3, 0.5)[0][1] == pytest.approx(
        stable_lambda_ranges(0.5, 0.3)[0][1], rel=1e-9
    )


def test_the_report_of_a_limit_cycle_names_the_regime_and_its_frequency():
    report = analyse_loop(0.5, 0.5, 1.0)
    assert not report.stable and report.power_observers_stable
    drive, brake = report.regimes
    assert drive.stable and not brake.stable and report.worst is brake
    assert brake.spectral_radius > 1.0 and brake.rightmost_root.real > 0
    assert brake.frequency_hz == pytest.approx(0.265, abs=0.005)
    assert math.isnan(report.lambda_max) and report.as_dict()['margin'] is None
    hold = analyse_loop(0.5, 0.5, None)
    assert hold.stable and hold.power_observers_stable


def test_cli_prints_both_verdicts_and_the_closed_loop_range(capsys):
    assert main(['--delay', '0.5', '--lambda', '1']) == 0
    out = capsys.readouterr().out
    assert 'error-system verdict : STABLE' in out
    assert 'closed-loop verdict  : UNSTABLE: the brake regime' in out
    assert 'stable range         : 0 < lambda < 0.8182 1/s' in out


def test_cli_json_has_the_error_systems_and_the_closed_loop(capsys):
    assert main(['--delay', '0.5', '--lambda', '1', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['stable'] is False and out['delays_s'] == [0.5, 0.5]
    assert {d: r['stable'] for d, r in out['error_system'].items()} == {
        'site1_to_site2': True,
        'site2_to_site1': True,
    }
    loop = out['closed_loop']
    assert loop['stable'] is False and loop['worst_regime'] == 'brake'
    ((lo, hi),) = loop['stable_lambda_ranges']
    assert lo == 0.0 and hi == pytest.approx(0.818, abs=1e-3)
    assert loop['lambda_max'] is None
    assert main(['--delay-12', '0.3', '--delay-21', '0.5', '--lambda', '1', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['stable'] is True and out['closed_loop']['delays_s'] == [0.3, 0.5]
    assert out['error_system']['site1_to_site2']['delay_s'] == 0.3
    assert out['closed_loop']['margin'] == pytest.approx(0.323, abs=1e-3)


@pytest.mark.parametrize(
    'argv',
    [
        ['--delay-12', '0.3'],
        ['--delay', '0.4', '--speed', '-1'],
        ['--delay', '0.4', '--step', '0'],
        ['--delay', '0.4', '--site1', 'missing.yaml'],
        ['--delay', '0.4', '--speed', '500'],
    ],
    ids=[
        'one-direction-only',
        'negative-speed',
        'zero-step',
        'missing-site-file',
        'speed-too-high',
    ],
)
def test_cli_bad_loop_arguments_exit_2_with_one_line(argv, lambda_cli_error):
    err = lambda_cli_error(argv)
    assert err.count('\n') == 0 and 'error' in err

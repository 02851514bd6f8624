# SPDX-License-Identifier: Apache-2.0
"""Compensators: sliding observer against the analytic error, Lambert W verdicts,
WLTC-shaped speed trace for every compensator, kernel/Python-face identity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fcev_common.contract import COMPENSATOR_KINDS as COMPENSATOR_TYPES
from fcev_observer.compensators import (
    CompensatorConfig,
    make_compensator,
)
from fcev_observer.errors import ParameterError, UnstableGainError
from fcev_observer.link import Channel, LinkConfig, delivery_order, newest_usable
from fcev_observer.stability import FASTEST_PRODUCT, STABLE_PRODUCT_MAX, rightmost_root


def _cfg(**kw):
    return CompensatorConfig.from_dict(kw)


def _sine_amplitude(e, t, w):
    a = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    c = np.linalg.lstsq(a, e, rcond=None)[0]
    return float(np.hypot(c[0], c[1]))


# ------------------------------------------------------------------ sliding on a sine
W_RAD_S = 0.5  # below the cross-over lambda > 2*w*sin(w*t_d) for every case


@pytest.mark.parametrize('delay_s', [0.25, 0.4, 0.5])
@pytest.mark.parametrize('lam', [0.5, 1.0, 1.5])
def test_sliding_sine_error_matches_frequency_response(delay_s, lam, run_grid, constant_arrivals):
    dt = 0.002
    n = int(60.0 / dt)
    t = np.arange(n) * dt
    x = np.sin(W_RAD_S * t)
    arrival = constant_arrivals(n, dt, delay_s)
    est = run_grid(_cfg(type='sliding', **{'lambda': lam}), x, arrival, dt)
    raw = run_grid(_cfg(type='none'), x, arrival, dt)
    steady = t > 35.0
    err = _sine_amplitude((est - x)[steady], t[steady], W_RAD_S)
    err_raw = _sine_amplitude((raw - x)[steady], t[steady], W_RAD_S)
    # E(jw)/W(jw) = 1/(jw + lambda e^{-jw t_d}),  W = xdot(t - t_d) - xdot(t)
    s = 1j * W_RAD_S
    analytic = abs(W_RAD_S * (np.exp(-s * delay_s) - 1.0) / (s + lam * np.exp(-s * delay_s)))
    assert_allclose(err, analytic, rtol=0.02)
    # raw delayed signal: delay plus the one-step exchange lag
    assert_allclose(err_raw, abs(np.exp(-s * (delay_s + dt)) - 1.0), rtol=1e-3)
    assert err < err_raw


def _homogeneous_error(run_grid, constant_arrivals, product, delay_s, dt, duration_s):
    """Error of the observer on x_d = 0 from an initial offset of 1 (e_dot = -lambda e(t-t_d))."""
    n = int(duration_s / dt)
    cfg = _cfg(
        type='sliding', initial_value=1.0, allow_unstable=True, **{'lambda': product / delay_s}
    )
    e = run_grid(cfg, np.zeros(n), constant_arrivals(n, dt, delay_s), dt)
    return np.arange(n) * dt, e


@pytest.mark.parametrize('delay_s', [0.25, 0.5])
@pytest.mark.parametrize(
    ('factor', 'grows'), [(0.95, False), (1.05, True)], ids=['0.95pi/2', '1.05pi/2']
)
def test_stability_boundary_matches_lambert_w(delay_s, factor, grows, run_grid, constant_arrivals):
    product = factor * STABLE_PRODUCT_MAX
    t, e = _homogeneous_error(run_grid, constant_arrivals, product, delay_s, 0.001, 60.0)
    early = np.abs(e[(t > 10) & (t < 20)]).max()
    late = np.abs(e[(t > 50) & (t < 60)]).max()
    s0 = rightmost_root(product / delay_s, delay_s)
    assert (s0.real > 0) == grows
    assert (late > early) == grows
    # envelope rate over 40 s against Re(s_0)
    assert_allclose(math.log(late / early) / 40.0, s0.real, rtol=0.1)


@pytest.mark.parametrize('delay_s', [0.25, 0.4, 0.5])
def test_fastest_decay_rate_matches_re_s0(delay_s, run_grid, constant_arrivals):
    t, e = _homogeneous_error(
        run_grid, constant_arrivals, FASTEST_PRODUCT, delay_s, 0.001, 25.0 * delay_s
    )
    assert np.all(e > 0)  # non-oscillating
    window = (t > 5 * delay_s) & (t < 20 * delay_s)
    # e(t) ~ (a + b t) exp(s_0 t) at the double root: fit log e = c + log(t) + r t
    slope = np.polyfit(t[window], np.log(e[window]) - np.log(t[window]), 1)[0]
    s0 = rightmost_root(FASTEST_PRODUCT / delay_s, delay_s)
    assert_allclose(s0.real, -1.0 / delay_s, rtol=1e-12)
    assert_allclose(slope, s0.real, rtol=0.05)


# ------------------------------------------------------------ WLTC-shaped speed trace
MASS_KG, DELTA, G, F_RR, RHO, CD, AREA = 1600.0, 1.05, 9.81, 0.01, 1.2, 0.35, 2.8
# (time s, speed km/h) knots of an urban + extra-urban profile in the manner of WLTC
KNOTS = [
    (0, 0),
    (10, 0),
    (25, 50),
    (45, 50),
    (60, 0),
    (70, 0),
    (80, 35),
    (100, 35),
    (115, 0),
    (125, 0),
    (160, 90),
    (200, 100),
    (260, 100),
    (280, 70),
    (300, 70),
    (330, 120),
    (360, 120),
    (400, 0),
    (420, 0),
]


def _wltc_like(dt):
    """Speed [m/s] with smoothstep transitions between knots, and its acceleration."""
    t = np.arange(0.0, KNOTS[-1][0], dt)
    v = np.empty_like(t)
    a = np.empty_like(t)
    for (t0, v0), (t1, v1) in zip(KNOTS[:-1], KNOTS[1:]):
        m = (t >= t0) & (t < t1)
        u = (t[m] - t0) / (t1 - t0)
        dv = (v1 - v0) / 3.6
        v[m] = v0 / 3.6 + dv * (3 * u**2 - 2 * u**3)
        a[m] = dv * (6 * u - 6 * u**2) / (t1 - t0)
    return t, v, a


def _model_copy(force, v0, dt, mass_kg):
    """Local vehicle model (mass possibly wrong) driven by the tractive force [N]."""
    v = np.empty_like(force)
    v[0] = v0
    for k in range(force.size - 1):
        rolling = mass_kg * G * F_RR if v[k] > 0 else 0.0
        acc = (force[k] - rolling - 0.5 * RHO * CD * AREA * v[k] ** 2) / (mass_kg * DELTA)
        v[k + 1] = max(0.0, v[k] + dt * acc)
    return v


COMPENSATORS = {
    'none': {'type': 'none'},
    'sliding': {'type': 'sliding', 'lambda': 1.0},
    'extrapolation': {'type': 'extrapolation', 'order': 1, 'window': 5},
    'extrapolation_o2': {'type': 'extrapolation', 'order': 2, 'window': 20},
    'model_based': {'type': 'model_based'},
    'model_based_lp': {'type': 'model_based', 'filter_s': 0.5},
    'sliding_adaptive': {'type': 'sliding', 'adaptive': True},
}


@pytest.fixture(scope='module')
def wltc_errors(run_grid):
    dt = 0.01
    t, v, a = _wltc_like(dt)
    # true vehicle: force reproducing the profile exactly (inverse dynamics)
    force = (
        MASS_KG * DELTA * a
        + np.where(v > 0, MASS_KG * G * F_RR, 0.0)
        + 0.5 * RHO * CD * AREA * v**2
    )
    model = _model_copy(force, 0.0, dt, 1.05 * MASS_KG)  # mass +5 %
    out = {}
    for link in ('constant', 'jitter'):
        cfg = (
            {'model': 'constant', 'delay_s': 0.4}
            if link == 'constant'
            else {
                'model': 'jitter',
                'delay_s': 0.4,
                'jitter': {'distribution': 'normal', 'std_s': 0.03},
                'loss': {'model': 'bernoulli', 'rate': 0.02},
                'seed': 3,
            }
        )
        arrival = Channel(LinkConfig.from_dict(cfg)).schedule(t.size, int(dt * 1e9))
        for name, c in COMPENSATORS.items():
            est = run_grid(CompensatorConfig.from_dict(c), v, arrival, dt, model)
            out[link, name] = float(np.sqrt(np.mean((est - v) ** 2)))
    out['model_drift'] = float(np.sqrt(np.mean((model - v) ** 2)))
    return out


@pytest.mark.parametrize('link', ['constant', 'jitter'])
@pytest.mark.parametrize('name', [n for n in COMPENSATORS if n != 'none'])
def test_compensator_beats_raw_delayed_speed(wltc_errors, link, name):
    assert wltc_errors[link, name] < 0.5 * wltc_errors[link, 'none']


@pytest.mark.parametrize('link', ['constant', 'jitter'])
def test_model_based_beats_sliding_on_speed(wltc_errors, link):
    # the uncorrected model copy drifts far more than the corrected estimate
    assert wltc_errors['model_drift'] > 5 * wltc_errors[link, 'model_based']
    assert wltc_errors[link, 'model_based'] < 0.5 * wltc_errors[link, 'sliding']


def test_none_equals_newest_usable_sample(run_grid):
    dt = 0.01
    n = 3000
    x = np.cos(0.7 * np.arange(n) * dt) + 2.0
    cfg = {
        'model': 'jitter',
        'delay_s': 0.25,
        'jitter': {'distribution': 'normal', 'std_s': 0.02},
        'loss': {'model': 'gilbert_elliott', 'p_good_to_bad': 0.05, 'p_bad_to_good': 0.3},
        'seed': 8,
    }
    arrival = Channel(LinkConfig.from_dict(cfg)).schedule(n, int(dt * 1e9))
    est = run_grid(_cfg(type='none'), x, arrival, dt)
    idx = newest_usable(arrival, n, int(dt * 1e9))
    assert_array_equal(est, np.where(idx >= 0, x[np.maximum(idx, 0)], 0.0))


@pytest.mark.parametrize('ctype', COMPENSATOR_TYPES)
def test_python_face_runs_the_same_kernels(ctype, run_grid):
    """Compensator.receive/estimate (ROS node path) == njit grid loop (engine path)."""
    dt = 0.01
    dt_ns = 10_000_000
    n = 2500
    t = np.arange(n) * dt
    x = np.sin(0.8 * t) + 0.2 * t
    model = 0.97 * x + 0.05
    cfg = {
        'model': 'jitter',
        'delay_s': 0.3,
        'jitter': {'distribution': 'shifted_gamma', 'shape': 2.0, 'scale_s': 0.02},
        'loss': {'model': 'bernoulli', 'rate': 0.05},
        'reorder': True,
        'seed': 5,
    }
    arrival = Channel(LinkConfig.from_dict(cfg)).schedule(n, dt_ns)
    conf = {'type': ctype, 'lambda': 1.2, 'order': 2, 'window': 4, 'filter_s': 0.2}
    expected = run_grid(CompensatorConfig.from_dict(conf), x, arrival, dt, model)
    comp = make_compensator(conf, dt, delay_s=0.3)
    order = delivery_order(arrival)
    got = np.empty(n)
    got[0] = model[0] if ctype == 'model_based' else 0.0
    ptr = 0
    for k in range(n - 1):
        while ptr < order.size and arrival[order[ptr]] <= k * dt_ns:
            j = order[ptr]
            comp.receive(x[j], j * dt_ns, arrival[j])
            ptr += 1
        got[k + 1] = comp.estimate((k + 1) * dt_ns, model_now=model[k + 1])
    assert_array_equal(got, expected)
    status = comp.status()
    assert status['samples'] + status['late'] == ptr
    assert status['late'] > 0  # reordering on: some samples overtaken and dropped


# ------------------------------------------------------------------ other behaviour
def test_extrapolation_is_exact_on_polynomials():
    dt_ns = 10_000_000
    for order in range(4):
        comp = make_compensator(
            {'type': 'extrapolation', 'order': order, 'window': order + 3}, 0.01
        )
        poly = np.polynomial.Polynomial(np.arange(1.0, order + 2.0))
        for j in range(10):
            comp.receive(poly(j * 0.01), j * dt_ns, j * dt_ns + 400_000_000)
        assert_allclose(comp.estimate(50 * dt_ns), poly(0.5), rtol=1e-9)


def test_adaptive_gain_follows_measured_delay():
    dt_ns = 10_000_000
    comp = make_compensator({'type': 'sliding', 'adaptive': True, 'delay_filter_s': 0.2}, 0.01)
    for j in range(500):
        delay_ns = 250_000_000 if j < 250 else 500_000_000
        comp.receive(1.0, j * dt_ns, j * dt_ns + delay_ns)
        comp.estimate((j + 1) * dt_ns)
        if j == 249:
            assert_allclose(comp.delay_s, 0.25, rtol=1e-9)
            assert_allclose(comp.gain_per_s, FASTEST_PRODUCT / 0.25, rtol=1e-9)
    assert_allclose(comp.delay_s, 0.5, rtol=1e-3)
    assert_allclose(comp.gain_per_s * comp.delay_s, FASTEST_PRODUCT, rtol=1e-9)
    assert comp.stable


def test_late_and_invalid_samples_are_dropped_and_counted():
    comp = make_compensator({'type': 'none'}, 0.01)
    assert comp.receive(1.0, 100, 200)
    assert not comp.receive(2.0, 50, 210)  # older than the newest: late
    assert not comp.receive(float('nan'), 300, 400)
    assert comp.estimate(1000) == 1.0
    assert comp.status()['late'] == 1 and comp.status()['invalid'] == 1


def test_unstable_gain_is_refused_unless_allowed():
    with pytest.raises(UnstableGainError) as info:
        make_compensator({'type': 'sliding', 'lambda': 5.0}, 0.01, delay_s=0.4)
    msg = str(info.value)
    assert 'lambda = 5.0' in msg and 't_d = 0.4 s' in msg and '3.92699' in msg
    comp = make_compensator(
        {'type': 'sliding', 'lambda': 5.0, 'allow_unstable': True}, 0.01, delay_s=0.4
    )
    assert comp.gain_per_s == 5.0
    make_compensator({'type': 'sliding', 'lambda': 3.9}, 0.01, delay_s=0.4)


@pytest.mark.parametrize(
    ('config', 'key'),
    [
        ({'type': 'kalman'}, 'compensator.type'),
        ({'type': 'sliding', 'lambda': -1.0}, 'compensator.lambda'),
        ({'type': 'sliding', 'lambda_delay_product': 2.0}, 'compensator.lambda_delay_product'),
        ({'type': 'extrapolation', 'order': 4}, 'compensator.order'),
        ({'type': 'extrapolation', 'order': 2, 'window': 2}, 'compensator.window'),
        ({'type': 'model_based', 'filter_s': -0.1}, 'compensator.filter_s'),
        ({'type': 'sliding', 'gain': 1.0}, 'compensator.gain'),
        ({'type': 'sliding', 'adaptive': 'on'}, 'compensator.adaptive'),
    ],
)
def test_config_errors_name_key_and_range(config, key):
    with pytest.raises(ParameterError) as info:
        CompensatorConfig.from_dict(config)
    assert str(info.value).startswith(key + ' = ')


def test_model_based_requires_model_output():
    comp = make_compensator({'type': 'model_based'}, 0.01)
    with pytest.raises(ParameterError, match='model_now'):
        comp.estimate(10_000_000)


# ------------------------------------------------ sliding with irregular arrivals
@pytest.mark.parametrize(
    'pattern',
    ['regular', 'pairs', 'late_tenth'],
    ids=['one_per_step', 'two_every_other_step', 'every_tenth_one_step_late'],
)
def test_sliding_feed_forward_counts_every_sample_interval_once(pattern):
    """A ramp seen through a 250 ms delay: the estimate leads the delayed ramp by the
    same amount however the samples are grouped into steps (a network delivers them
    irregularly), because the feed-forward adds the change of the received signal."""
    dt_ns, slope = 10_000_000, 2.0  # ramp 2 units/s
    comp = make_compensator({'type': 'sliding', 'lambda': 0.5}, 0.01, 0.25)
    n = 3000
    est = np.zeros(n)
    sent = np.arange(n)
    if pattern == 'regular':
        arrival_step = sent + 25
    elif pattern == 'pairs':
        arrival_step = sent + 25 + (sent % 2 == 0)  # even ones one step late
    else:
        arrival_step = sent + 25 + (sent % 10 == 0)  # every tenth one step late
    j = 0
    for k in range(n):
        while j < n and arrival_step[j] <= k:
            comp.receive(slope * sent[j] * dt_ns * 1e-9, sent[j] * dt_ns, arrival_step[j] * dt_ns)
            j += 1
        est[k] = comp.estimate((k + 1) * dt_ns)
    t = (np.arange(n) + 1) * dt_ns * 1e-9
    # the sliding observer on a ramp: x_hat - x(t - t_d) -> slope/lambda * (1 - ...) after
    # the transient; the regular case is the reference for the grouping
    reference = make_compensator({'type': 'sliding', 'lambda': 0.5}, 0.01, 0.25)
    ref = np.zeros(n)
    for k in range(n):
        if k >= 25:
            reference.receive(slope * (k - 25) * dt_ns * 1e-9, (k - 25) * dt_ns, k * dt_ns)
        ref[k] = reference.estimate((k + 1) * dt_ns)
    tail = t > 20.0
    # grouping changes the estimate by at most one sample's change, never drifts
    assert np.max(np.abs(est[tail] - ref[tail])) <= 1.001 * slope * dt_ns * 1e-9
    # and the estimate tracks the undelayed ramp within the observer's steady lag
    assert np.all(np.abs(est[tail] - slope * t[tail]) < slope * 0.25 + slope * dt_ns * 1e-9)

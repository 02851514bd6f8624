# SPDX-License-Identifier: Apache-2.0
"""Offline engine on a 120 s WLTC segment: exchange semantics, determinism, physics."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fcev_bringup.direct import run_direct
from fcev_bringup.engine import (
    COMPENSATED_SIGNALS,
    balance_errors,
    reference_speed,
    simulate,
)
from fcev_bringup.experiment import parse_experiment
from fcev_observer.link import LOST_NS
from fcev_observer.link_statistics import link_statistics
from fcev_site1.site import SITE1_OUTPUTS, load_site1_params
from fcev_site2.params import load_site2_params
from fcev_site2.site import SITE2_OUTPUTS

SEGMENT = {'name': 'wltc_class3b', 'end_s': 120.0}
C = {name: i for i, (_, name) in enumerate(COMPENSATED_SIGNALS)}


def _experiment(**doc):
    base = {'cycle': SEGMENT, 'step_s': 0.01, 'recording_period_s': 0.01}
    base.update(doc)
    return parse_experiment(base)


@pytest.fixture(scope='module')
def matrix():
    """0 and 400 ms, every compensator kind, recorded at every step."""
    exp = _experiment(
        link={'delay_s': [0.0, 0.4]},
        compensation=[
            {'compensator': 'none'},
            {'compensator': 'sliding', 'lambda': 1.0},
            {'compensator': 'extrapolation', 'window': 50},
            {'compensator': 'model_based'},
        ],
    )
    return simulate(exp)


def test_zero_delay_without_compensation_equals_the_direct_loop_exactly(matrix):
    exp = _experiment()
    v_ref = reference_speed(exp)
    direct = run_direct(load_site1_params(), load_site2_params(), v_ref, dt_s=0.01, record_every=1)
    b = matrix.index('d0_none')
    assert matrix.site1.shape[1] == direct.site1.shape[0] == 12000
    assert_array_equal(matrix.site1[b], direct.site1[:, 0, :])
    assert_array_equal(matrix.site2[b], direct.site2[:, 0, :])
    assert_array_equal(matrix.site1_state[b], direct.site1_state[0])
    assert_array_equal(matrix.site2_state[b], direct.site2_state[0])


def test_jacobi_exchange_and_constant_delay_shift(matrix):
    """Site 1 sees site 2's speed of step k-1 at 0 ms, of step k-1-40 at 400 ms (ZOH)."""
    speed = matrix.site2[:, :, SITE2_OUTPUTS.index('vehicle_speed')]
    feedback = matrix.site1[:, :, SITE1_OUTPUTS.index('feedback_speed')]
    torque = matrix.site1[:, :, SITE1_OUTPUTS.index('torque_demand')]
    rx_torque = matrix.site2[:, :, SITE2_OUTPUTS.index('torque_demand')]
    for run_id, lag in (('d0_none', 1), ('d400_none', 41)):
        b = matrix.index(run_id)
        assert_array_equal(feedback[b, lag:], speed[b, :-lag])
        assert_array_equal(feedback[b, :lag], 0.0)  # initial value before the first arrival
        assert_array_equal(rx_torque[b, lag:], torque[b, :-lag])
    # the estimate a site used is the one recorded for that step
    b = matrix.index('d400_sliding_l1')
    assert_array_equal(matrix.estimates[b, :, C['vehicle_speed']], feedback[b])


def test_compensators_predict_the_speed_better_than_the_delayed_signal(matrix):
    """At 400 ms the sliding observer, extrapolation over 0.5 s and the model copy beat the raw
    delayed speed."""
    speed = matrix.site2[:, :, SITE2_OUTPUTS.index('vehicle_speed')]
    error = {
        r.id: np.sqrt(np.mean((matrix.estimates[i, :, C['vehicle_speed']] - speed[i]) ** 2))
        for i, r in enumerate(matrix.runs)
    }
    print(
        '\nRMS speed estimate error at 400 ms [m/s]: '
        + ', '.join(f'{k} {v:.4f}' for k, v in error.items() if k.startswith('d400'))
    )
    for kind in ('sliding_l1', 'extrapolation_w50', 'model_based'):
        assert error[f'd400_{kind}'] < 0.8 * error['d400_none']
    assert (
        error['d400_model_based'] < 0.05 * error['d400_none']
    )  # an exact copy of the remote model


def test_physics_checks_hold_in_every_run(matrix):
    """The kernel's balances close to rounding error with every compensator kind.

    The independent references (road load rebuilt from the outputs, Faraday with the
    published constants, the bus energy across the link) are test/test_engine_matrix.py's.
    """
    errors = balance_errors(matrix)
    assert np.all(errors['wheel'] < 1e-9)
    assert np.all(errors['faraday'] < 1e-9)
    # without compensation the sources deliver what the motors drew, but for the
    # requests still in flight at the end and one step of exchange lag
    for b, run in enumerate(matrix.runs):
        if run.compensator.kind == 'none':
            assert errors['bus_energy'][b] < 1e-3, run.id
    # every run drives the segment's distance up to its tracking error ∫|v - v_ref| dt
    v_ref = matrix.v_ref
    cycle_m = np.sum(0.5 * (v_ref[1:] + v_ref[:-1])) * matrix.dt_s
    speed = matrix.site2[:, :, SITE2_OUTPUTS.index('vehicle_speed')]
    tracking_m = np.sum(np.abs(speed - v_ref[None, :-1]), axis=1) * matrix.dt_s
    assert np.all(np.abs(matrix.final('site2.distance') - cycle_m) <= tracking_m)
    assert_allclose(matrix.final('site2.distance'), cycle_m, rtol=1e-2)


def test_same_seed_gives_identical_traces_other_seed_differs():
    doc = {
        'link': {
            'model': 'jitter',
            'delay_s': 0.25,
            'jitter': {'distribution': 'normal', 'std_s': 0.03},
            'loss': {'model': 'bernoulli', 'rate': 0.05},
        },
        'compensation': [{'compensator': 'sliding', 'lambda': 1.0}],
        'recording_period_s': 0.1,
        'reference': False,  # the jittery, lossy run only
    }
    a = simulate(_experiment(seeds=[5], **doc))
    b = simulate(_experiment(seeds=[5], **doc))
    c = simulate(_experiment(seeds=[6], **doc))
    for name in ('site1', 'site2', 'estimates', 'arrival12', 'arrival21', 'status'):
        assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.arrival12, c.arrival12)
    assert not np.array_equal(a.site2, c.site2)
    # about 5 % of the samples are lost, and the statistics count them
    lost = np.mean(a.arrival12 == LOST_NS)
    assert 0.04 < lost < 0.06


@pytest.mark.parametrize('case', ['constant', 'lossy', 'reordered'])
def test_link_statistics_labelled_cases(case):
    dt = 10
    if case == 'constant':
        arrival = np.arange(6, dtype=np.int64) * dt + 25
    elif case == 'lossy':
        arrival = np.array([25, LOST_NS, 45, LOST_NS, 65, 75], dtype=np.int64)
    else:  # sample 1 overtaken by sample 2
        arrival = np.array([25, 60, 45, 55, 65, 75], dtype=np.int64)
    st = link_statistics(arrival, dt, np.array([0, 50, 100], dtype=np.int64))
    assert_array_equal(st['received'], [1, 6, 6])
    if case == 'constant':
        assert_array_equal(st['delivered'], [0, 3, 6])
        assert_allclose(st['delay_mean'][1:], 25e-9)
        assert np.isnan(st['delay_mean'][0])
        assert_array_equal(st['gaps'], 0)
    elif case == 'lossy':
        assert_array_equal(st['delivered'], [0, 2, 4])
        assert_array_equal(st['lost'], [0, 2, 2])
        assert_array_equal(st['gaps'], [0, 1, 2])  # seq 1 missing at 50, seq 1 and 3 at 100
    else:
        assert_array_equal(st['late'], [0, 0, 1])  # sample 1 arrives after sample 2
        assert_allclose(st['delay_max'][2], 50e-9)

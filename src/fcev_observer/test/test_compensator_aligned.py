# SPDX-License-Identifier: Apache-2.0
"""Compensator ``model_aligned``: a model copy whose estimate for ``t_k`` is the copy's
output of step ``k-1`` (what an ideal link delivers) plus the delayed residual.

Facts checked: an exact copy of a known model gives the ideal-link value exactly on a
constant and on a jittery, lossy link (``model_based`` gives the value one step earlier,
the lead behind its torque p_n); a constant bias of the copy is removed by the first
sample it has a copy value for; the estimate is the previous copy output plus the
residual, held or low-passed; and both sites with exact copies, through a
jittery, lossy 300/500 ms link, reproduce the directly coupled loop bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fcev_observer.compensator_kernels import ST_RESIDUAL
from fcev_observer.compensators import CompensatorConfig, make_compensator
from fcev_observer.link import Channel, LinkConfig, delivery_order, newest_usable
from fcev_observer.model_copy import ModelCopy
from fcev_site1.cycle import load_cycle, reference_speed
from fcev_site1.site import NO1, Y1_SOURCE_POWER, Y1_TORQUE_DEMAND, load_site1_params, site1_step
from fcev_site2.params import load_site2_params
from fcev_site2.site import NO2, OUT_POWER_REQUEST, OUT_VEHICLE_SPEED, site2_step

DT = 0.01
DT_NS = 10_000_000
JITTERY = {
    'model': 'jitter',
    'delay_s': 0.5,
    'jitter': {'distribution': 'shifted_gamma', 'shape': 2.0, 'scale_s': 0.01},
    'loss': {'model': 'gilbert_elliott', 'p_good_to_bad': 0.01, 'p_bad_to_good': 0.49},
    'seed': 4,
}
LINKS = {
    'constant_500ms': {'model': 'constant', 'delay_s': 0.5},
    'constant_300ms': {'model': 'constant', 'delay_s': 0.3},
    'jitter_gilbert_elliott_500ms': JITTERY,
}


def _arrivals(link, n):
    return Channel(LinkConfig.from_dict(link)).schedule(n, DT_NS)


def _first_order_lag(n, tau_s=0.4):
    """A known remote model: first-order lag of a staircase input (steps every second,
    like the drive cycle's acceleration), explicit Euler [unit]."""
    u = 100.0 * np.sin(0.3 * np.floor(np.arange(n) * DT)) + 20.0
    y = np.zeros(n)
    for k in range(n - 1):
        y[k + 1] = y[k] + DT / tau_s * (u[k] - y[k])
    return y


@pytest.mark.parametrize('link', LINKS.values(), ids=LINKS.keys())
def test_an_exact_copy_gives_what_an_ideal_link_delivers_exactly(run_grid, link):
    n = 3000
    x = _first_order_lag(n)
    arrival = _arrivals(link, n)
    aligned = run_grid(CompensatorConfig.from_dict({'type': 'model_aligned'}), x, arrival, DT, x)
    # the ideal link delivers at step k the remote output of step k - 1
    assert_array_equal(aligned[2:], x[1:-1])
    # model_based with the same copy is one step ahead of that (once its newest sample is
    # no longer the one stamped t_0, which it compares with the copy's output for t_1)
    based = run_grid(CompensatorConfig.from_dict({'type': 'model_based'}), x, arrival, DT, x)
    later = newest_usable(arrival, n, DT_NS) >= 1
    assert later.sum() > n // 2
    assert_array_equal(based[later], x[later])


@pytest.mark.parametrize('link', LINKS.values(), ids=LINKS.keys())
def test_a_constant_bias_of_the_copy_is_removed_by_the_first_sample(run_grid, link):
    n = 3000
    x = _first_order_lag(n)
    arrival = _arrivals(link, n)
    est = run_grid(CompensatorConfig.from_dict({'type': 'model_aligned'}), x, arrival, DT, x + 5.0)
    # corrected from the first sample with a copy value (stamped t_1 or later) on
    corrected = newest_usable(arrival, n, DT_NS) >= 1
    ideal = np.concatenate(([0.0], x[:-1]))  # the remote output of the previous step
    assert not corrected[:2].any() and corrected.sum() > n // 2
    assert_array_equal(est[2:][~corrected[2:]], ideal[2:][~corrected[2:]] + 5.0)
    assert_allclose(est[corrected], ideal[corrected], rtol=0.0, atol=1e-10)


@pytest.mark.parametrize('filter_s', [0.0, 0.3], ids=['held', 'low_pass_0.3s'])
def test_the_estimate_is_the_previous_copy_output_plus_the_residual(filter_s):
    n = 2000
    rng = np.random.default_rng(2)
    x = _first_order_lag(n)
    model = 0.9 * x + 3.0 + rng.normal(0.0, 0.5, n)  # a wrong, noisy copy
    arrival = _arrivals(JITTERY, n)
    order = delivery_order(arrival)
    comp = make_compensator({'type': 'model_aligned', 'filter_s': filter_s}, DT, delay_s=0.5)
    est, residual = np.zeros(n), np.zeros(n)
    ptr = 0
    for k in range(n - 1):
        while ptr < order.size and arrival[order[ptr]] <= k * DT_NS:
            j = order[ptr]
            comp.receive(x[j], j * DT_NS, arrival[j])
            ptr += 1
        est[k + 1] = comp.estimate((k + 1) * DT_NS, model_now=model[k + 1])
        residual[k + 1] = comp.buffers.state[0, ST_RESIDUAL]
    assert_array_equal(est[2:], model[1:-1] + residual[2:])
    newest = newest_usable(arrival, n, DT_NS)
    used = newest >= 1  # samples with a copy value to compare with (stamped t_1 on)
    held = np.where(used, x[newest] - model[newest], 0.0)
    if filter_s == 0.0:  # the residual of the newest sample, held
        assert_allclose(residual, held, rtol=0.0, atol=1e-12)
    else:  # low-passed: smaller swings than the held residual's, same mean
        assert np.std(np.diff(residual[used])) < 0.5 * np.std(np.diff(held[used]))
        assert abs(residual[used].mean() - held[used].mean()) < 0.05 * np.abs(held).mean()


# ------------------------------------------------------------ both sites, closed loop
def _coupled_loop(link12, link21, n_s=120.0):
    """Both site kernels stepped as the engine does (``fcev_bringup.engine``), through
    the observer node's path (``Compensator`` and ``ModelCopy``); ``None`` links: the
    directly coupled loop (each site sees the other's output of the previous step).

    Returns the torque demand sent by site 1 and the vehicle speed of site 2 per step.
    """
    p1, p2 = load_site1_params(), load_site2_params()
    k1, k2 = p1.kernel(), p2.kernel()
    v_grid = reference_speed(load_cycle('wltc_class3b'), DT, 0.0, n_s)
    n = v_grid.size - 1
    v_ref = np.concatenate((v_grid, v_grid[-1:]))
    s1, s2 = p1.initial_state(1), p2.initial_state(1)
    o1, o2 = np.zeros((1, NO1)), np.zeros((1, NO2))
    est = np.zeros(4)  # torque, source power (at site 2); speed, power request (site 1)
    torque, speed = np.zeros(n), np.zeros(n)
    direct = link12 is None
    if not direct:
        sent = np.zeros((2, n, 2))
        arrival = np.stack([_arrivals(link12, n), _arrivals(link21, n)])
        order = [delivery_order(a) for a in arrival]
        ptr = [0, 0]
        comps = [make_compensator({'type': 'model_aligned'}, DT) for _ in range(4)]
        copy_of_site1 = ModelCopy('site2', p1, DT, v_grid)
        copy_of_site2 = ModelCopy('site1', p2, DT)
    for k in range(n):
        one = np.ones(1)
        site1_step(k1, s1, one * v_ref[k], one * v_ref[k + 1], one * est[2], one * est[3], DT, o1)
        site2_step(k2, s2, one * est[0], one * est[1], DT, o2)
        torque[k], speed[k] = o1[0, Y1_TORQUE_DEMAND], o2[0, OUT_VEHICLE_SPEED]
        out = (
            (o1[0, Y1_TORQUE_DEMAND], o1[0, Y1_SOURCE_POWER]),
            (o2[0, OUT_VEHICLE_SPEED], o2[0, OUT_POWER_REQUEST]),
        )
        if direct:
            est[:] = (*out[0], *out[1])
            continue
        sent[:, k] = out
        model = (*copy_of_site1.advance(k, *out[1]), *copy_of_site2.advance(k, *out[0]))
        for d in range(2):
            while ptr[d] < order[d].size and arrival[d, order[d][ptr[d]]] <= k * DT_NS:
                j = order[d][ptr[d]]
                for c in range(2):
                    comps[2 * d + c].receive(sent[d, j, c], j * DT_NS, arrival[d, j])
                ptr[d] += 1
        for c in range(4):
            est[c] = comps[c].estimate((k + 1) * DT_NS, model_now=model[c])
    return torque, speed


def test_exact_copies_at_both_sites_reproduce_the_directly_coupled_loop_bit_for_bit():
    ideal_torque, ideal_speed = _coupled_loop(None, None)
    link12 = {**JITTERY, 'delay_s': 0.3, 'seed': 6}
    torque, speed = _coupled_loop(link12, {**JITTERY, 'seed': 7})
    assert ideal_speed.max() > 10.0  # the car drove (WLTC's first 120 s)
    assert_array_equal(torque, ideal_torque)
    assert_array_equal(speed, ideal_speed)

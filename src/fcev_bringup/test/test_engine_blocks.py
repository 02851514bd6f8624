# SPDX-License-Identifier: Apache-2.0
"""The engine's bundles on their own: compensator rows, link schedules, model copies."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from fcev_bringup.engine.loop import N_KERNEL_PARAMS, kernel_row
from fcev_bringup.engine.simulate import compensation, copies, links, reference_speed
from fcev_bringup.experiment import load_site, parse_experiment
from fcev_observer.compensators import CompensatorKernel
from fcev_observer.link import Channel, delivery_order, newest_usable
from fcev_observer.model_copy import (
    PREDICTED,
    ModelCopy,
    advance_site1_copy,
    advance_site2_copy,
    extended_reference,
)

DOC = {
    'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 600.0},
    'step_s': 0.01,
    'link': {
        'model': 'jitter',
        'delay_s': 0.25,
        'jitter': {'distribution': 'normal', 'std_s': 0.02},
        'loss': {'model': 'bernoulli', 'rate': 0.05},
    },
    'compensation': [
        {'compensator': 'none'},
        {'compensator': 'sliding', 'lambda': 1.0},
        {'compensator': 'extrapolation', 'window': 50},
        {'compensator': 'model_based'},
    ],
    'reference': False,  # the jittery, lossy runs only
}


@pytest.fixture(scope='module')
def experiment():
    return parse_experiment(DOC)


def test_a_kernel_row_holds_every_field_of_the_compensator_kernel(experiment):
    cs = compensation(experiment.runs, experiment.step_s)
    assert N_KERNEL_PARAMS == len(CompensatorKernel._fields) == cs.params.shape[1]
    for b, run in enumerate(experiment.runs):
        kernel = run.compensator.observer_config('site2.torque_demand').kernel(experiment.step_s)
        assert kernel_row(cs.params, 4 * b) == kernel, run.id
    assert_array_equal(cs.hold, [run.compensator.kind == 'none' for run in experiment.runs])


def test_the_link_bundle_stacks_both_directions_of_every_run(experiment):
    n_steps = reference_speed(experiment).size - 1
    lk = links(experiment.runs, n_steps, experiment.dt_ns)
    assert lk.arrival.shape == (2, len(experiment.runs), n_steps)
    for b, run in enumerate(experiment.runs):
        for d, direction in enumerate(('site1_to_site2', 'site2_to_site1')):
            arrival = Channel(run.links[direction]).schedule(n_steps, experiment.dt_ns)
            assert_array_equal(lk.arrival[d, b], arrival)
            order = delivery_order(arrival)
            assert lk.n_order[d, b] == order.size < n_steps  # 5 % are lost
            assert_array_equal(lk.order[d, b, : order.size], order)
            newest = newest_usable(arrival, n_steps + 1, experiment.dt_ns)
            assert_array_equal(lk.newest[d, b], newest)


def test_the_engine_copies_step_as_the_observer_nodes_copies(experiment):
    """Both engines' model copies, driven by the same local outputs, agree bit for bit."""
    site1 = load_site('site1', experiment.site1, experiment.cycle)
    site2 = load_site('site2', experiment.site2, experiment.cycle)
    v_grid = reference_speed(experiment)
    v_ref = extended_reference(v_grid)
    dt = experiment.step_s
    cp = copies(experiment.runs, site1, site2, v_ref, dt)
    assert_array_equal(cp.run, [3])  # the model_based run
    assert_array_equal(cp.index, [-1, -1, -1, 0])
    node1, node2 = ModelCopy('site1', site2, dt), ModelCopy('site2', site1, dt, v_grid)
    rng = np.random.default_rng(3)
    p1, p2 = site1.kernel(), site2.kernel()
    for k in range(300):
        torque, power = rng.normal(200.0, 50.0), rng.normal(20e3, 5e3)
        speed, request = abs(rng.normal(10.0, 2.0)), rng.normal(20e3, 5e3)
        cp.of_site2.u1[0], cp.of_site2.u2[0] = torque, power
        cp.of_site1.u1[0], cp.of_site1.u2[0] = speed, request
        advance_site2_copy(p2, cp.of_site2, dt)
        advance_site1_copy(p1, cp.of_site1, v_ref, k, dt)
        at_site1 = tuple(cp.of_site2.out[0, c] for c in PREDICTED['site1'])
        at_site2 = tuple(cp.of_site1.out[0, c] for c in PREDICTED['site2'])
        assert node1.advance(k, torque, power) == at_site1, k
        assert node2.advance(k, speed, request) == at_site2, k
    assert at_site1[0] > 0.0 and at_site2[0] != 0.0  # the copies moved

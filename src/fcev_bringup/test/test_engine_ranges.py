# SPDX-License-Identifier: Apache-2.0
"""The offline engine's compensators hold each received signal's physical range (issue 14,
"Huge values"; docs/design.md, "Hostile input on the coupling topics").

The ranges come from the receiving site's own parameters
(:func:`fcev_common.link_health.coupling_ranges`), as in the observer and site nodes: a
physically absurd but finite sample is dropped and counted and moves neither the estimate
nor the site; the genuine values of a run never reach the ranges, so its numbers are those
without them, bit for bit.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from fcev_bringup.engine.loop import COMPENSATED_SIGNALS, N_SIGNALS, kernel_row
from fcev_bringup.experiment import load_site, parse_experiment
from fcev_common.link_health import coupling_ranges
from fcev_observer import compensators as comp
from fcev_site2.site import NO2, site2_step

# the module, not the function of the same name that fcev_bringup.engine exports
sm = importlib.import_module('fcev_bringup.engine.simulate')

MS = 1_000_000
DT_NS = 10 * MS
DELAY_NS = 250 * MS
DOC = {
    'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 600.0},
    'step_s': 0.01,
    'link': {'delay_s': 0.25},
    'compensation': [{'compensator': 'sliding', 'lambda': 1.0}, {'compensator': 'extrapolation'}],
    'reference': False,
}
#: Physically absurd but finite values of the signals site 2 receives: (signal, value).
ABSURD = [
    pytest.param('torque_demand', 1e6, id='torque demand 1e6 N m'),
    pytest.param('source_power', 1e9, id='source power 1e9 W'),
]


@pytest.fixture(scope='module')
def experiment():
    return parse_experiment(DOC)


@pytest.fixture(scope='module')
def sites(experiment):
    return (
        load_site('site1', experiment.site1, experiment.cycle),
        load_site('site2', experiment.site2, experiment.cycle),
    )


def _genuine(k: int) -> tuple[float, float]:
    """Site 1's sample of step ``k``: torque demand [N m], source power [W]."""
    return 100.0 + 5.0 * math.sin(0.1 * k), 2e4 + 100.0 * k


def _run_site2(experiment, cs: sm.Compensation, sites, absurd: tuple[int, float | None]):
    """Feed site 1's samples to the first run's site-2 compensators through the engine's
    kernel rows and step site 2 on their estimates; the estimates and site 2's final
    state. ``absurd``: the signal index and value of sample 20 (None: that signal's
    sample 20 is absent)."""
    params = sites[1]
    kernel = params.kernel()
    state, out = params.initial_state(1), np.zeros((1, NO2))
    estimates = []
    for k in range(60):
        values = list(_genuine(k))
        if k == 20:
            values[absurd[0]] = absurd[1]
        row = []
        for c in range(2):  # site 2's signals: rows 0 and 1 of run 0
            p = kernel_row(cs.params, c)
            if values[c] is not None:
                stamp = k * DT_NS
                comp.compensator_receive(p, cs.buffers, c, values[c], stamp, stamp + DELAY_NS)
            row.append(comp.compensator_estimate(p, cs.buffers, c, k * DT_NS + DELAY_NS, math.nan))
        estimates.append(row)
        site2_step(kernel, state, np.array(row[:1]), np.array(row[1:]), experiment.step_s, out)
    return np.asarray(estimates), state


def test_the_engine_compensators_hold_the_receiving_sites_physical_ranges(experiment, sites):
    cs = sm.compensation(experiment.runs, experiment.step_s, sm.signal_ranges(*sites))
    own = {'site1': sites[0], 'site2': sites[1]}
    for b, run in enumerate(experiment.runs):
        for c, (site, signal) in enumerate(COMPENSATED_SIGNALS):
            p = kernel_row(cs.params, N_SIGNALS * b + c)
            expected = coupling_ranges(site, own[site])[signal]
            assert (p.low, p.high) == (expected.low, expected.high), (run.id, signal)
            assert -1e7 < p.low < 0.0 < p.high < 1e7


@pytest.mark.parametrize(('signal', 'value'), ABSURD)
def test_a_physically_absurd_sample_is_dropped_by_the_engine_and_site_2_does_not_move(
    experiment, sites, signal, value
):
    """The run's compensator drops and counts the sample; its estimates, and site 2
    stepped on them, are those of the run with that sample absent; the former default
    range (+-1e9) took it and moved the site."""
    c = COMPENSATED_SIGNALS.index(('site2', signal))
    ranges = sm.signal_ranges(*sites)

    def bundle(with_ranges: bool) -> sm.Compensation:
        return sm.compensation(
            experiment.runs[:1], experiment.step_s, ranges if with_ranges else None
        )

    ranged = bundle(True)
    est, state = _run_site2(experiment, ranged, sites, (c, value))
    assert ranged.buffers.counters[c, comp.CT_OUT_OF_RANGE] == 1
    assert ranged.buffers.counters[c, comp.CT_SAMPLES] == 59
    est_absent, state_absent = _run_site2(experiment, bundle(True), sites, (c, None))
    assert np.array_equal(est, est_absent)
    assert np.array_equal(state, state_absent)
    _, state_unranged = _run_site2(experiment, bundle(False), sites, (c, value))
    assert not np.array_equal(state_unranged, state_absent)


def test_the_physical_ranges_change_no_number_of_a_normal_run(experiment, monkeypatch):
    ranged = sm.simulate(experiment)
    plain = sm.compensation
    monkeypatch.setattr(sm, 'compensation', lambda runs, dt_s, ranges=None: plain(runs, dt_s))
    unranged = sm.simulate(experiment)
    for name in ('site1', 'site2', 'estimates', 'site1_state', 'site2_state', 'totals'):
        assert np.array_equal(getattr(ranged, name), getattr(unranged, name)), name
    assert np.array_equal(ranged.status, unranged.status, equal_nan=True)

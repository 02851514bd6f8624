# SPDX-License-Identifier: Apache-2.0
"""The closed-loop verdict of ``fcev_observer.loop_stability`` against offline engine runs.

The linearised loop (driver PI, vehicle, both delays, observers, sampled at the engine
step) says for every run whether the loop is stable. The engine is nonlinear (motor
envelope, regeneration limit, brake split, standstill logic), so an unstable linear loop
shows up as a sustained oscillation, a limit cycle, and a stable one as transients of the
drive cycle that die out.

The data side needs no reference run: the coupling error of the torque demand, the value
site 2 used minus the value site 1 sent for the same time, its dominant frequency ``f_0``
(:func:`fcev_analysis.findings.dominant_oscillation`) and its coherence, the largest
normalised autocorrelation within 5 % of four periods ``4/f_0``. A mode of damping ratio
``zeta`` keeps ``exp(-8 pi zeta)`` of its coherence over four periods; a run oscillates
when the coherence is at least :data:`COHERENCE_MIN`, i.e. when it behaves like a limit
cycle or a mode damped less than ``zeta = ln(4)/(8 pi) = 0.055``.

Runs: the study's matrix (250, 400, 500 ms both ways; none and lambda 0.5, 1, 1.5),
300/500 ms asymmetric, and a pair on either side of the predicted limit at 250 and at
500 ms, on the first 600 s of WLTC class 3b.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcev_analysis.findings import dominant_oscillation
from fcev_bringup.engine import simulate
from fcev_bringup.experiment import parse_experiment
from fcev_common.contract import SITE1_TO_SITE2, SITE2_TO_SITE1
from fcev_observer.loop_stability import analyse_loop
from fcev_observer.stability import is_stable
from fcev_site1.site import SITE1_OUTPUTS
from fcev_site2.site import SITE2_OUTPUTS

#: Coherence over four periods at or above which a run oscillates [-] (module notes).
COHERENCE_MIN = 0.25
PERIOD_S = 0.1

EXTRA = [
    *(
        {
            'delay_s': 0.5,
            SITE1_TO_SITE2: {'delay_s': 0.3},
            SITE2_TO_SITE1: {'delay_s': 0.5},
            'compensator': 'sliding',
            'lambda': lam,
        }
        for lam in (1.0, 1.5)
    ),
    *({'delay_s': 0.5, 'compensator': 'sliding', 'lambda': lam} for lam in (0.75, 0.9)),
    *({'delay_s': 0.25, 'compensator': 'sliding', 'lambda': lam} for lam in (3.0, 3.5)),
]
PAPER = [
    f'd{d}_{c}'
    for d in (250, 400, 500)
    for c in ('none', 'sliding_l0.5', 'sliding_l1', 'sliding_l1.5')
]
RUNS = [
    *PAPER,
    'd300-500_sliding_l1',
    'd300-500_sliding_l1.5',
    'd500_sliding_l0.75',
    'd500_sliding_l0.9',
    'd250_sliding_l3',
    'd250_sliding_l3.5',
]


def _coherence(error: np.ndarray, f0: float) -> float:
    e = error - error.mean()
    lag = 4.0 / (f0 * PERIOD_S)
    lo, hi = math.floor(0.95 * lag), math.ceil(1.05 * lag)
    if not e.any() or hi >= e.size:
        return 0.0
    acf = np.array([np.dot(e[:-k], e[k:]) for k in range(lo, hi + 1)]) / np.dot(e, e)
    return float(acf.max())


@pytest.fixture(scope='module')
def runs():
    """Per run id: engine data (f_0, coherence, envelope share) and the model's verdict."""
    exp = parse_experiment(
        {
            'cycle': {'name': 'wltc_class3b', 'end_s': 600.0},
            'step_s': 0.01,
            'recording_period_s': PERIOD_S,
            'link': {'model': 'constant', 'delay_s': [0.25, 0.4, 0.5]},
            'compensation': [
                {'compensator': 'none'},
                {'compensator': 'sliding', 'lambda': [0.5, 1.0, 1.5]},
            ],
            'extra': EXTRA,
            'reference': False,  # the delayed runs only
        }
    )
    result = simulate(exp)
    sent = result.site1[:, :, SITE1_OUTPUTS.index('torque_demand')]
    used = result.site2[:, :, SITE2_OUTPUTS.index('torque_demand')]
    torque = result.site2[:, :, SITE2_OUTPUTS.index('motor_torque')]
    limit = result.site2[:, :, SITE2_OUTPUTS.index('motor_torque_limit')]
    moving = result.site2[:, :, SITE2_OUTPUTS.index('vehicle_speed')] > 2.0
    out = {}
    for i, run in enumerate(result.runs):
        f0, _, _ = dominant_oscillation(used[i] - sent[i], PERIOD_S)
        at_limit = (np.abs(torque[i]) >= 0.999 * limit[i]) & moving[i]
        lam = run.compensator.lambda_per_s if run.compensator.kind == 'sliding' else None
        delays = (run.delay_s[SITE1_TO_SITE2], run.delay_s[SITE2_TO_SITE1])
        out[run.id] = {
            'f0': f0,
            'coherence': _coherence(used[i] - sent[i], f0),
            'envelope_share': float(at_limit.sum() / moving[i].sum()),
            'loop': analyse_loop(*delays, lam),
            'error_system_stable': lam is None or all(is_stable(lam, t) for t in delays),
        }
    assert sorted(out) == sorted(RUNS)
    return out


@pytest.mark.parametrize('run_id', RUNS)
def test_the_engine_oscillates_exactly_when_the_closed_loop_is_unstable(runs, run_id):
    run = runs[run_id]
    oscillates = run['coherence'] >= COHERENCE_MIN
    assert oscillates == (not run['loop'].stable), (
        f'{run_id}: coherence {run["coherence"]:.2f} at {run["f0"]:.3f} Hz, loop '
        f'max |z| {run["loop"].worst.spectral_radius:.5f}'
    )


def test_an_unstable_loop_oscillates_at_the_frequency_of_its_rightmost_root(runs):
    unstable = {r: v for r, v in runs.items() if not v['loop'].stable}
    assert len(unstable) >= 6
    off = {
        r: (round(v['f0'], 3), round(v['loop'].worst.frequency_hz, 3))
        for r, v in unstable.items()
        if abs(v['f0'] - v['loop'].worst.frequency_hz) > 0.05 * v['loop'].worst.frequency_hz
    }
    assert not off, f'(engine f_0, predicted) [Hz] more than 5 % apart: {off}'


def test_the_error_system_criterion_misses_the_limit_cycles_of_the_paper_matrix(runs):
    """lambda t_d <= 0.75 < pi/2 everywhere, yet three runs of the matrix oscillate."""
    assert all(runs[r]['error_system_stable'] for r in PAPER)
    unstable = sorted(r for r in PAPER if not runs[r]['loop'].stable)
    assert unstable == ['d400_sliding_l1.5', 'd500_sliding_l1', 'd500_sliding_l1.5']
    assert sorted(r for r in PAPER if runs[r]['coherence'] >= COHERENCE_MIN) == unstable


def test_at_500_ms_the_unstable_gain_drives_the_motors_into_their_envelope(runs):
    """lambda 0.5 (stable) stays off the torque envelope; the limit cycle of 1.5 hits it."""
    stable, unstable = runs['d500_sliding_l0.5'], runs['d500_sliding_l1.5']
    assert stable['loop'].stable and not unstable['loop'].stable
    assert stable['envelope_share'] < 0.01
    assert unstable['envelope_share'] > 0.10

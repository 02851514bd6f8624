# SPDX-License-Identifier: Apache-2.0
"""``model_aligned`` in the offline engine (``fcev_bringup.engine``), full WLTC class 3b.

The sites and links of ``config/experiments/targets.yaml`` (issue 13, item 5): jittery,
lossy links at 500/500 and 300/500 ms. Facts checked: with exact copies every recorded
output of both sites equals the ideal-link reference bit for bit; ``model_based`` hands
site 2 the torque demand of the reference's same step, one step before the ideal link
does; with the two corners of a +-10 % mismatch of the copies, p_n stays <= 0.30 on all
four signals and H2, fuel cell and battery energy within 1 % of the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

engine = pytest.importorskip('fcev_bringup.engine', reason='the offline engine (fcev_bringup)')
experiment = pytest.importorskip('fcev_bringup.experiment')
indicators = pytest.importorskip('fcev_analysis.indicators')

JITTER = {'distribution': 'shifted_gamma', 'shape': 2.0, 'scale_s': 0.01}
LOSS = {'model': 'gilbert_elliott', 'p_good_to_bad': 0.01, 'p_bad_to_good': 0.49}
CORNERS = [
    {
        'site2': {
            'scale': {
                'vehicle.mass_kg': f,
                'vehicle.drag_coefficient': f,
                'motor.rated_efficiency': f,
            }
        },
        'site1': {
            'scale': {
                'fuel_cell.ohmic_resistance_ohm': f,
                'fuel_cell.activation_resistance_ohm': f,
                'battery.cell_resistance_ohm': f,
            }
        },
    }
    for f in (1.1, 0.9)
]
DELAYS = {'d520': 0.5, 'd320-520': 0.3}  # run-id prefix: mean delays; site 1 -> 2 minimum
SIGNALS = ('vehicle_speed', 'fuel_cell_power', 'battery_power', 'motor_torque')


@pytest.fixture(scope='module')
def result():
    spec = {
        'name': 'aligned',
        'cycle': {'name': 'wltc_class3b'},
        'step_s': 0.01,
        'recording_period_s': 0.1,
        'bags': False,
        'site1': {'overrides': {'fuel_cell.n_cells': 24}},
        'site2': {'overrides': {'motor.rated_efficiency': 0.88}},
        'link': {
            'model': 'jitter',
            'site1_to_site2': {'delay_s': list(DELAYS.values())},
            'site2_to_site1': {'delay_s': 0.5},
            'jitter': JITTER,
            'loss': LOSS,
        },
        'compensation': [
            {'compensator': 'none'},
            {'compensator': 'model_based'},
            {'compensator': 'model_aligned'},
            {'compensator': 'model_aligned', 'model_copy': CORNERS},
        ],
        'seeds': [1],
    }
    return engine.simulate(experiment.parse_experiment(spec))


def _index(result, run_id):
    return [run.id for run in result.runs].index(run_id)


@pytest.mark.parametrize('delay', DELAYS)
def test_exact_copies_give_the_ideal_link_reference_bit_for_bit(result, delay):
    ref, run = _index(result, 'reference'), _index(result, f'{delay}_model_aligned')
    assert result.site1[ref, :, 0].std() > 100.0  # a torque demand that varies
    assert_array_equal(result.site1[run], result.site1[ref])
    assert_array_equal(result.site2[run], result.site2[ref])
    assert_array_equal(result.totals[run], result.totals[ref])


@pytest.mark.parametrize('delay', DELAYS)
def test_model_based_hands_over_the_torque_one_step_before_the_ideal_link(result, delay):
    ref, run = _index(result, 'reference'), _index(result, f'{delay}_model_based')
    used = result.estimates[run, 1:, 0]  # torque demand used at steps 10, 20, ...
    k = np.arange(1, used.size + 1) * result.record_every
    sent = result.coupling12[ref, :, 0]  # the reference's torque demand at every step
    same_step = np.sqrt(np.mean((used - sent[k]) ** 2))
    ideal_link = np.sqrt(np.mean((used - sent[k - 1]) ** 2))  # what the ideal link hands over
    assert same_step < 0.1 * ideal_link


@pytest.fixture(scope='module')
def mismatch(result):
    t = result.record_times_ns * 1e-9
    ref = _index(result, 'reference')
    signals = [engine.manifest.recorded_signals(result, i) for i in range(len(result.runs))]
    out = {}
    for delay in DELAYS:
        none = _index(result, f'{delay}_none')
        for copy in ('mc0', 'mc1'):
            run = _index(result, f'{delay}_model_aligned_{copy}')
            p_n = {
                s: indicators.normalized_indicator(
                    signals[run][s], signals[ref][s], signals[none][s], t
                )[1]
                for s in SIGNALS
            }
            energy = {
                'h2': result.final('site1.h2_consumed'),
                'fc': result.total('fc_energy'),
                'battery': result.total('battery_energy'),
            }
            out[delay, copy] = p_n, {k: v[run] / v[ref] - 1.0 for k, v in energy.items()}
    return out


@pytest.mark.parametrize('copy', ['mc0', 'mc1'], ids=['copies_10pct_up', 'copies_10pct_down'])
@pytest.mark.parametrize('delay', DELAYS)
def test_mismatched_copies_keep_p_n_and_the_energies_within_the_targets(mismatch, delay, copy):
    p_n, energy = mismatch[delay, copy]
    assert max(p_n.values()) <= 0.30, p_n
    assert min(p_n.values()) > 0.0  # the mismatch does show
    assert max(abs(e) for e in energy.values()) <= 0.01, energy

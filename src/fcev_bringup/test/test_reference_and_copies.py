# SPDX-License-Identifier: Apache-2.0
"""The ideal-link reference of every experiment, and model copies with their own parameters.

An experiment on a jittery, lossy link has one reference run on an ideal link, shared
by all rows and seeds, and the analysis computes ``p_n`` of every row against it (not
against the jittery ``delay_s: 0`` row). A mismatch given to a compensator's model copy
reaches the copy (its kernel, the live graph's copy file, the manifest) and only the
copy: the site it copies runs its own parameters.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from numpy.testing import assert_array_equal

from fcev_analysis.indicators import compute_indicators, normalized_indicator
from fcev_analysis.runs import SIGNALS, load_run_specs, load_runs
from fcev_bringup.engine import run_experiment, simulate
from fcev_bringup.experiment import REFERENCE_ID, load_site, parse_experiment
from fcev_bringup.experiment_types import is_ideal_link
from fcev_common.contract import DIRECTION_NAMES
from fcev_observer.model_copy import ModelCopy
from fcev_observer.observer_node import model_copy
from fcev_site2.site import SITE2_OUTPUTS

SEGMENT = {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 649.0}
JITTERY = {
    'model': 'jitter',
    'delay_s': 0.25,
    'jitter': {'distribution': 'normal', 'std_s': 0.02},
    'loss': {'model': 'bernoulli', 'rate': 0.02},
}
MASS_FACTOR = 1.1
Y2 = {name: i for i, name in enumerate(SITE2_OUTPUTS)}


def _experiment(**doc):
    base = {'cycle': SEGMENT, 'step_s': 0.01, 'recording_period_s': 0.1}
    base.update(doc)
    return parse_experiment(base)


@pytest.fixture(scope='module')
def jittery():
    """Jittery, lossy link; a ``delay_s: 0`` extra row inherits jitter and loss."""
    return _experiment(
        link=JITTERY,
        compensation=[{'compensator': 'none'}, {'compensator': 'sliding', 'lambda': 1.0}],
        extra=[{'delay_s': 0.0, 'compensator': 'none'}],
        seeds=[1, 2],
    )


@pytest.fixture(scope='module')
def jittery_results(jittery, tmp_path_factory):
    out = tmp_path_factory.mktemp('jittery') / 'results'
    run_experiment(jittery, out, jobs=1)
    return out


def test_an_experiment_without_an_ideal_row_gets_one_ideal_reference_run(jittery):
    refs = [run for run in jittery.runs if run.reference]
    assert [run.id for run in refs] == [REFERENCE_ID]
    assert jittery.reference is refs[0]
    assert all(is_ideal_link(refs[0].links[d]) for d in DIRECTION_NAMES)
    assert refs[0].compensator.kind == 'none'
    # the jittery 0 ms rows (one per seed) are ordinary rows on the jittery, lossy link
    zero = [run for run in jittery.runs if run.id.startswith('d0_')]
    assert len(zero) == 2
    for run in zero:
        assert not run.reference
        assert run.links[DIRECTION_NAMES[0]].model == 'jitter'
        assert run.links[DIRECTION_NAMES[0]].loss.model == 'bernoulli'


@pytest.mark.parametrize(
    ('doc', 'reference_id'),
    [
        ({'link': {'delay_s': [0.0, 0.4]}}, 'd0_none'),
        ({'link': {'delay_s': 0.4}}, REFERENCE_ID),
        ({'link': {'delay_s': [0.0, 0.4]}, 'reference': False}, None),
    ],
    ids=['an-ideal-row-is-the-reference', 'added-when-missing', 'turned-off'],
)
def test_the_reference_is_the_ideal_uncompensated_row_or_an_added_run(doc, reference_id):
    exp = _experiment(**doc)
    assert (exp.reference.id if exp.reference else None) == reference_id
    assert sum(run.reference for run in exp.runs) == (reference_id is not None)


def test_the_manifest_marks_the_reference_and_p_n_of_every_row_uses_it(jittery_results):
    specs = load_run_specs(jittery_results)
    assert [s.run_id for s in specs if s.reference] == [REFERENCE_ID]
    runset = load_runs(specs)
    assert runset.reference.spec.run_id == REFERENCE_ID
    rows = compute_indicators(runset)
    assert {r.run_id for r in rows} == {
        s.run_id for s in specs if s.delay_s != (0.0, 0.0) and s.run_id != REFERENCE_ID
    }
    grid = runset.grid()
    ideal = runset.by_id[REFERENCE_ID]
    jittery_zero = runset.by_id['d0_none_s1']
    checked = 0
    for row in rows:
        run = runset.by_id[row.run_id]
        plain = runset.uncompensated(run.spec.delay_s, run.spec.link)
        v, v_d = (runset.resampled(r, row.signal, grid) for r in (run, plain))
        _, against_ideal = normalized_indicator(
            v, runset.resampled(ideal, row.signal, grid), v_d, grid
        )
        _, against_jittery = normalized_indicator(
            v, runset.resampled(jittery_zero, row.signal, grid), v_d, grid
        )
        assert row.p_n == pytest.approx(against_ideal, rel=1e-12, nan_ok=True), row
        if run.spec.compensator != 'none':
            assert abs(against_jittery - against_ideal) > 1e-6, row  # the choice matters
            checked += 1
    assert checked == 2 * len(SIGNALS)


@pytest.fixture(scope='module')
def mismatch():
    """400 ms: exact model copies, a copy of site 2 with 10 % more mass, no compensation."""
    return _experiment(
        link={'delay_s': 0.4},
        reference=False,
        compensation=[
            {'compensator': 'none'},
            {'compensator': 'model_based'},
            {
                'compensator': 'model_based',
                'model_copy': {'site2': {'scale': {'vehicle.mass_kg': MASS_FACTOR}}},
            },
        ],
    )


def test_a_mismatch_override_reaches_the_copy_parameters_and_not_the_site(mismatch):
    exact, mismatched = (r for r in mismatch.runs if r.compensator.kind == 'model_based')
    assert exact.id == 'd400_model_based'
    assert mismatched.id.startswith('d400_model_based_mc')
    site = load_site('site2', mismatch.site2)
    copy = mismatch.copy_params(mismatched, 'site2')
    assert copy.vehicle.mass_kg == pytest.approx(MASS_FACTOR * site.vehicle.mass_kg, rel=1e-15)
    assert mismatch.copy_params(exact, 'site2').vehicle.mass_kg == site.vehicle.mass_kg
    assert mismatch.copy_params(mismatched, 'site1').to_flat() == (
        load_site('site1', mismatch.site1, mismatch.cycle).to_flat()
    )
    resolved = mismatch.resolved(mismatched)
    assert resolved['site2']['values']['vehicle.mass_kg'] == site.vehicle.mass_kg
    copy_values = resolved['model_copies']['site2']['values']
    assert copy_values['vehicle.mass_kg'] == copy.vehicle.mass_kg
    assert resolved['compensator']['model_copy'] == {
        'site2': {
            'preset': None,
            'file': None,
            'overrides': {},
            'scale': {'vehicle.mass_kg': MASS_FACTOR},
        }
    }
    assert 'model_copies' not in mismatch.resolved(exact)


def test_the_live_graph_copy_file_carries_the_mismatch(mismatch, tmp_path):
    """The observer builds its copy from the file the graph writes (copy_params.to_flat)."""
    mismatched = mismatch.runs[-1]
    path = tmp_path / 'copy_site2.yaml'
    flat = mismatch.copy_params(mismatched, 'site2').to_flat()
    path.write_text(yaml.safe_dump({'/site2': {'ros__parameters': flat}}))
    observer = model_copy(
        'site1', {'model.params_file': str(path), 'model.preset': 'default'}, 0.01
    )
    copied = ModelCopy('site1', mismatch.copy_params(mismatched, 'site2'), 0.01)
    exact = ModelCopy('site1', load_site('site2', mismatch.site2), 0.01)
    torque_demand, source_power = 150.0, 20e3  # [N m], [W]
    for k in range(200):  # 2 s of a constant torque demand
        predicted = observer.advance(k, torque_demand, source_power)
        assert predicted == copied.advance(k, torque_demand, source_power)
        nominal = exact.advance(k, torque_demand, source_power)
    # 10 % more mass: the same drive force gives a lower speed after 2 s (the road load
    # grows with the mass too; 0.86 measured)
    assert 0.8 < predicted[0] / nominal[0] < 1 / MASS_FACTOR


def test_the_mismatched_copy_changes_the_estimate_and_the_vehicle_keeps_its_mass(mismatch):
    result = simulate(mismatch)
    none, exact, mismatched = (result.index(r.id) for r in mismatch.runs)
    # the estimates of site 2's signals at site 1 differ: the override reached the copy
    assert np.max(np.abs(result.estimates[exact] - result.estimates[mismatched])) > 1e-3
    # the uncompensated run is the same as on its own (the groups do not interact)
    alone = simulate(mismatch, [mismatch.runs[0]])
    assert_array_equal(result.site2[none], alone.site2[0])
    # site 2's own vehicle obeys Newton's law with its own mass, not the copy's
    veh = result.site2_params.vehicle
    out = result.site2[mismatched]
    v, acc = out[:, Y2['vehicle_speed']], out[:, Y2['acceleration']]
    force = out[:, Y2['drive_force']] - out[:, Y2['brake_force']]
    alpha = veh.road_grade_rad
    weight = veh.mass_kg * veh.gravity_m_s2
    rolling = weight * veh.rolling_resistance * np.cos(alpha) * (v > 0) + weight * np.sin(alpha)
    aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v**2
    moving = (v + acc * result.dt_s > 1e-9) & (np.abs(acc) > 0.1)
    inertia = veh.rotational_mass_factor * acc[moving]
    net = (force - rolling - aero)[moving]
    assert np.max(np.abs(veh.mass_kg * inertia - net)) <= 1e-6 * np.max(np.abs(net))
    assert np.min(np.abs(MASS_FACTOR * veh.mass_kg * inertia - net) / np.abs(net)) > 0.05

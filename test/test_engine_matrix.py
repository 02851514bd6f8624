# SPDX-License-Identifier: Apache-2.0
"""The study's matrix over the whole WLTC class 3b: physics in every run, Ctrl-C on the CLI.

Every physics check has a reference of its own, not the kernel's integrals compared
with each other: Newton's law and the road-load equations rebuilt from the recorded
outputs with the site-2 parameters, the work integrals rebuilt from the speed sent at
every step, Faraday's law with the published constants (``published_constants.py``),
and the bus energy rebuilt from the requests sent by site 2 and the link's arrivals.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fcev_bringup.engine import balance_errors, simulate
from fcev_bringup.experiment import load_experiment
from fcev_site1.cycle import wltc_class3b
from fcev_site2.site import SITE2_OUTPUTS

_spec = importlib.util.spec_from_file_location(
    'published_constants', Path(__file__).with_name('published_constants.py')
)
PUBLISHED = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(PUBLISHED)
Y2 = {name: i for i, name in enumerate(SITE2_OUTPUTS)}


@pytest.fixture(scope='module')
def paper():
    exp = load_experiment()
    return exp, simulate(exp)


def _road_load_n(veh, v):
    """Rolling (moving only), aerodynamic and grade resistance [N] (SPEC road load)."""
    alpha = veh.road_grade_rad
    rolling = veh.mass_kg * veh.gravity_m_s2 * veh.rolling_resistance * np.cos(alpha) * (v > 0)
    aero = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v**2
    grade = np.full_like(v, veh.mass_kg * veh.gravity_m_s2 * np.sin(alpha))
    return rolling, aero, grade


def _received_index(arrival_ns, dt_ns):
    """Newest sample site 1 holds at each step: the highest index arrived by ``t_{k-1}``."""
    n = arrival_ns.size
    order = np.argsort(arrival_ns, kind='stable')
    newest = np.maximum.accumulate(order)
    count = np.searchsorted(arrival_ns[order], (np.arange(n) - 1) * dt_ns, side='right')
    return np.where(count > 0, newest[np.maximum(count - 1, 0)], -1)


def test_newton_and_road_load_hold_at_every_recorded_step(paper):
    """m δ a = T i η_t / r - F_brake - m g f [v > 0] - ½ ρ C_d A v² - m g sin α, to rounding."""
    _, result = paper
    veh = result.site2_params.vehicle
    for b, run in enumerate(result.runs):
        out = result.site2[b]
        v, acc = out[:, Y2['vehicle_speed']], out[:, Y2['acceleration']]
        torque = out[:, Y2['motor_torque']]
        ratio, eta, radius = veh.transmission_ratio, veh.transmission_efficiency, veh.tyre_radius_m
        drive = np.where(
            torque >= 0, torque * ratio * eta / radius, torque * ratio / (eta * radius)
        )
        assert_allclose(out[:, Y2['drive_force']], drive, rtol=1e-12, atol=0, err_msg=run.id)
        brake = out[:, Y2['brake_force']]
        road = sum(_road_load_n(veh, v))
        inertia = veh.mass_kg * veh.rotational_mass_factor * acc
        moving = v + acc * result.dt_s > 1e-9  # not stopping within the step, not held at rest
        scale = np.abs(drive) + brake + np.abs(road) + np.abs(inertia)
        residual = np.abs(inertia - (drive - brake - road))
        assert moving.mean() > 0.5, run.id
        assert np.all(residual[moving] <= 1e-9 * scale[moving]), run.id


def test_work_integrals_equal_the_road_load_rebuilt_from_the_speed(paper, record_property):
    """W_roll, W_aero, distance and W_drive - W_brake = ΣW_road + ½ m δ v² from the sent speed.

    Site 2 sends its speed at every step: the work of each force over step k is
    F(v_k) (v_k + v_{k+1})/2 dt (the vehicle's own rule; steps in which the car stops
    deviate by less than 1e-7 of the total).
    """
    _, result = paper
    veh = result.site2_params.vehicle
    for b, run in enumerate(result.runs):
        v = result.coupling21[b, :, 0]
        v_end = result.final('site2.speed')[b]
        travel = 0.5 * (v + np.append(v[1:], v_end)) * result.dt_s
        rolling, aero, grade = (np.sum(f * travel) for f in _road_load_n(veh, v))
        kinetic = 0.5 * veh.mass_kg * veh.rotational_mass_factor * v_end**2
        fin = result.final
        assert_allclose(fin('site2.distance')[b], travel.sum(), rtol=1e-7, err_msg=run.id)
        assert_allclose(fin('site2.rolling_work')[b], rolling, rtol=1e-6, err_msg=run.id)
        assert_allclose(fin('site2.aero_work')[b], aero, rtol=1e-6, err_msg=run.id)
        drive, brake = fin('site2.drive_work')[b], fin('site2.brake_work')[b]
        error = abs(drive - brake - (rolling + aero + grade + kinetic)) / (drive + brake)
        record_property(f'{run.id}_wheel', float(error))
        assert error < 1e-6, run.id
    # the kernel's balance agrees (to rounding error, not 0.5 %)
    assert np.all(balance_errors(result)['wheel'] < 1e-9)


def test_hydrogen_follows_faraday_with_the_published_constants(paper):
    """m_H2 = (1 + f_purge) N M_H2 ∫ I dt / (2 F): total and every recorded mass flow."""
    _, result = paper
    fc = result.site1_params.fuel_cell
    per_coulomb = (
        (1 + fc.purge_fraction)
        * fc.n_cells
        * PUBLISHED.H2_MOLAR_MASS_KG_PER_MOL
        / (2 * PUBLISHED.FARADAY_C_PER_MOL)
    )
    h2 = result.final('site1.h2_consumed')
    assert_allclose(h2, per_coulomb * result.total('fc_charge'), rtol=1e-9)
    assert_allclose(
        result.signal('site1.h2_mass_flow'),
        per_coulomb * result.signal('site1.fc_current'),
        rtol=1e-12,
        atol=0,
    )
    assert np.all(h2 > 0.05)  # about 96 g over the cycle
    # stack efficiency on the published LHV: a PEM system's 40-70 %
    eff = result.total('fc_energy') / (h2 * PUBLISHED.H2_LHV_J_PER_KG)
    assert np.all((eff > 0.4) & (eff < 0.7))


def test_bus_energy_crosses_the_link_exactly(paper, record_property):
    """Sources + unserved = the requests site 1 received, rebuilt from the link's arrivals.

    Without compensation site 1 holds the newest request (and speed) that has arrived by
    the step before, at every step; summed over the run that is the motors' electrical
    energy less the requests still in flight at the end. Site 1 serves exactly what it
    was asked in every run.
    """
    _, result = paper
    dt = result.dt_s
    scale = result.total('requested_abs')
    source = result.coupling12[:, :, 1].sum(axis=1) * dt  # P_fc + P_bat sent by site 1
    unserved = result.total('unserved_energy')
    served = result.total('requested_energy') - unserved
    sources = result.total('fc_energy') + result.total('battery_energy')
    assert np.all(np.abs(sources - served) <= 1e-9 * scale)
    assert np.all(np.abs(source - served) <= 1e-9 * scale)
    checked = 0
    for b, run in enumerate(result.runs):
        if run.compensator.kind != 'none':
            continue
        request = result.coupling21[b, :, 1]
        j = _received_index(result.arrival21[b], result.dt_ns)
        held = np.where(j >= 0, request[np.maximum(j, 0)], 0.0)
        # step by step: what site 1 recorded as the request it served, and the speed its
        # driver saw, are the samples the link had delivered
        every = result.record_every
        assert_array_equal(result.signal('site1.power_request')[b], held[::every], err_msg=run.id)
        speed = np.where(j >= 0, result.coupling21[b, np.maximum(j, 0), 0], 0.0)
        assert_array_equal(result.signal('site1.feedback_speed')[b], speed[::every], err_msg=run.id)
        received = held.sum() * dt
        assert abs(result.total('requested_energy')[b] - received) <= 1e-9 * scale[b], run.id
        in_flight = request[j[-1] + 1 :].sum() * dt
        motor = result.final('site2.motor_electrical_energy')[b]
        assert abs(source[b] + unserved[b] - (motor - in_flight)) <= 1e-9 * scale[b], run.id
        record_property(f'{run.id}_bus_energy', float(abs(source[b] - motor) / abs(motor)))
        checked += 1
    assert checked == 4


def test_every_run_drives_the_cycle_within_its_tracking_error(paper):
    """|distance - ∫ v_ref dt| <= ∫ |v - v_ref| dt; without compensation 23.27 km (0.5 %)."""
    exp, result = paper
    assert len(result.runs) == 16 and result.n_steps == 180_000
    v_ref = result.v_ref
    cycle_m = np.sum(0.5 * (v_ref[1:] + v_ref[:-1])) * result.dt_s
    assert_allclose(cycle_m, wltc_class3b().distance_m(), rtol=1e-6)
    distance = result.final('site2.distance')
    for b, run in enumerate(result.runs):
        tracking = np.sum(np.abs(result.coupling21[b, :, 0] - v_ref[:-1])) * result.dt_s
        print(
            f'\n{run.id:<18} distance {distance[b] / 1e3:.3f} km  tracking {tracking:.1f} m  '
            f'SOC {result.final("site1.soc")[b]:.3f}',
            end='',
        )
        assert abs(distance[b] - cycle_m) <= tracking, run.id
    none = [b for b, r in enumerate(result.runs) if r.compensator.kind == 'none']
    assert_allclose(distance[none], cycle_m, rtol=5e-3)


def test_ctrl_c_keeps_finished_runs_and_a_consistent_manifest(tmp_path):
    out = tmp_path / 'paper'
    env = dict(os.environ)
    proc = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'fcev_bringup.cli',
            'experiment',
            '--out',
            str(out),
            '--jobs',
            '2',
            '--no-progress',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    kept = 0
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            kept = len(json.loads((out / 'manifest.json').read_text())['runs'])
        except (OSError, ValueError, KeyError):
            kept = 0
        if kept >= 1:
            break
        time.sleep(0.01)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    runs = json.loads((out / 'manifest.json').read_text())['runs']
    bags = sorted(p.name for p in (out / 'bags').iterdir())
    assert bags == sorted(r['id'] for r in runs)  # exactly the complete bags, no partial ones
    for r in runs:
        assert (out / r['bag'] / 'metadata.yaml').is_file()
    if proc.returncode == 130:
        assert 1 <= len(runs) < 16
        assert b'interrupted' in err
    else:  # the machine was fast enough to finish before the signal
        assert proc.returncode == 0 and len(runs) == 16

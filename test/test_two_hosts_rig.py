# SPDX-License-Identifier: Apache-2.0
"""Site 2's in-wheel motors as a rig process on site 2's emulated host, across the link.

The two-host harness (:func:`fcev_bringup.twohost.run_two_hosts`: two network
namespaces joined by the user-space delay line, DDS over UDPv4 with static peers, every
node on the wall clock from one common start) runs the headline segment (WLTC class 3b
589-629 s, 400 ms one way in both directions, sliding observers lambda 0.5 1/s) with the
motors as an ``fcev_rig`` process in site 2's namespace: a bench 5 % less efficient at
its rated point than the site's model (0.874 against 0.92; 20 ms torque lag, 5 kN*m/s
per motor), sampling on its own clock. The facts checked:

* the merged bag holds the rig's command topic at every step and its measurement topic
  at the bench's rate, both recorded on site 2's host;
* site 2 consumed the measurements: its power request is the measured power it used,
  step by step, and what it drew is the rig's measured energy within 0.5 %;
* the bench's energy is its efficiency map at its measured operating points, and it
  draws more than the site's motors would at those points by what the maps predict
  (offline ``src/fcev_bringup/test/test_motor_rig.py``: +13.37 %); against the offline
  engine on the run's measured link replayed (:mod:`fcev_bringup.link_replay`), the
  run draws what the engine with the same rig draws, and more than the all-model engine
  by that prediction.

The run is a like-for-like of the engine only while both sites stayed in normal
operation (:func:`node_processes.assert_running_throughout`). Needs root (namespaces,
TAP devices); skipped otherwise. ``-s`` prints the figures.
"""

from __future__ import annotations

import dataclasses
import time

import node_processes as np_
import numpy as np
import pytest

from fcev_bringup.engine import simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.link_replay import replay_experiment
from fcev_bringup.twohost import preflight, run_two_hosts, site_parameters
from fcev_common.contract import site_topics
from fcev_site2.motor import motors_power
from fcev_site2.params import MotorParams, Site2Params
from fcev_site2.site import STATE_MOTOR_ELECTRICAL_ENERGY

pytestmark = pytest.mark.realtime(75)

_REASON = preflight()
if _REASON is not None:
    pytest.skip(f'two-host harness unavailable: {_REASON}', allow_module_level=True)

NS = 1_000_000_000
STEP_S = 0.01
STEP_NS = 10_000_000
SEGMENT_S = 40.0
N_STEPS = round(SEGMENT_S / STEP_S)
DELAY_S = 0.4
COUPLING_OUT = (site_topics('site1').out, site_topics('site2').out)
#: Launch to common start [s]: as test_two_hosts.START_LEAD_S.
START_LEAD_S = 30.0
WORSE_MOTORS = {'rated_efficiency': 0.874}
#: The site's rig limits on the wall clock: a loaded 2-core machine stalls a process for
#: hundreds of ms now and then (test_rig_faults, rig_harness: the same values).
RIG = {
    'timeout_s': 1.0,
    'max_age_s': 0.2,
    'actuator': {'lag_s': 0.02, 'rate_limit_nm_per_s': 5000.0},
    'motor': WORSE_MOTORS,
}


def _experiment(rig: bool):
    data = {
        'name': 'two_hosts_rig',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 589.0 + SEGMENT_S},
        'step_s': STEP_S,
        'recording_period_s': STEP_S,
        'link': {'model': 'constant', 'delay_s': DELAY_S},
        'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
        'reference': False,
    }
    if rig:
        data['rigs'] = {'motor': RIG}
    return parse_experiment(data)


@pytest.fixture(scope='module')
def two_hosts(tmp_path_factory):
    """The two-host run with the motor rig, its bag's messages and its wall time [s]."""
    experiment = _experiment(rig=True)
    (run,) = experiment.runs
    out = tmp_path_factory.mktemp('two_hosts_rig')
    start = time.monotonic()
    result = run_two_hosts(experiment, run, out, DELAY_S, SEGMENT_S, start_lead_s=START_LEAD_S)
    wall = time.monotonic() - start
    print(f'\ntwo hosts with the motor rig: {wall:.1f} s of wall time')
    return result, np_.read_bag(result.bag)


@pytest.fixture(scope='module')
def replayed(two_hosts, tmp_path_factory):
    """The offline engine on the run's measured link: with the same rig, all-model."""
    result, _ = two_hosts
    with_rig = _experiment(rig=True)
    link = tmp_path_factory.mktemp('two_hosts_rig_link')
    replay = replay_experiment(with_rig, with_rig.runs[0], result.bag, link)
    model = dataclasses.replace(replay, rigs=())
    return {'rig': simulate(replay), 'model': simulate(model)}


def _steps(result, data, topic: str) -> list:
    """The messages of ``topic`` of steps 0 .. N_STEPS - 1 from the common start, one per
    step."""
    start_ns = round(result.start_time_s * NS)
    msgs = [m for _, m in data[topic] if np_.stamp_ns(m) >= start_ns]
    k = (np.array([np_.stamp_ns(m) for m in msgs]) - start_ns) / STEP_NS
    np.testing.assert_array_equal(k[:N_STEPS], np.arange(N_STEPS), err_msg=topic)
    return msgs[:N_STEPS]


def _measurements(result, data) -> list:
    """The rig's measurements sampled within the steps of the run (on the bench's clock:
    one every 10 ms at its own phase)."""
    start_ns = round(result.start_time_s * NS)
    end_ns = start_ns + N_STEPS * STEP_NS
    return [m for _, m in data['/site2/motor/measurement'] if start_ns <= np_.stamp_ns(m) < end_ns]


def _motor_power(motor: MotorParams, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Electrical power of ``motor`` at total torques and shaft speeds [W]."""
    kernel = Site2Params(motor=motor).kernel()
    return np.array([motors_power(kernel, t, w)[2] for t, w in zip(torque, speed)])


def test_the_rig_runs_on_site2s_host_on_the_wall_clock_and_its_topics_are_recorded_there(
    tmp_path,
):
    experiment = _experiment(rig=True)
    hosts = {
        site: site_parameters(experiment, experiment.runs[0], site, tmp_path / site, None, 1.0)
        for site in ('site1', 'site2')
    }
    assert 'rig_motor' not in hosts['site1'] and 'rig_motor' in hosts['site2']
    rig = hosts['site2']['rig_motor']
    assert (rig['component'], rig['use_sim_time'], rig['lockstep']) == ('motor', False, False)
    assert rig['motor.rated_efficiency'] == 0.874
    assert hosts['site2']['site2']['motor.source'] == 'rig'
    topics = {site: hosts[site][f'recorder_{site}']['topics'] for site in hosts}
    assert {'/site2/motor/command', '/site2/motor/measurement'} <= set(topics['site2'])
    assert not any('/motor/' in t for t in topics['site1'])


def test_the_bag_holds_the_rig_topics_recorded_on_site2s_host(two_hosts):
    result, data = two_hosts
    np_.assert_running_throughout(data, COUPLING_OUT)
    commands = _steps(result, data, '/site2/motor/command')
    measured = _measurements(result, data)
    assert [m.seq for m in commands] == list(range(N_STEPS))
    assert all(len(m.torque_setpoint) == 4 for m in commands)
    assert max(sum(m.torque_setpoint) for m in commands) > 500.0
    # the bench samples every 10 ms on its own clock: one per step, give or take the
    # steps a stalled process makes up at once (the stamps are its sample times)
    assert abs(len(measured) - N_STEPS) <= 0.01 * N_STEPS
    assert all(len(m.torque) == len(m.speed) == 4 for m in measured)
    stamps = np.array([np_.stamp_ns(m) for m in measured])
    assert np.all(np.diff(stamps) > 0)


def test_site2_consumed_the_measurements_its_bus_balance_closes_with_them(two_hosts):
    result, data = two_hosts
    np_.assert_running_throughout(data, COUPLING_OUT)
    state = _steps(result, data, '/site2/motor/state')
    out = _steps(result, data, '/site2/coupling/out')
    used = np.array([m.electrical_power for m in state])
    np.testing.assert_array_equal([m.power_request for m in out], used)
    drawn = used.sum() * STEP_S
    rig = sum(m.electrical_power for m in _measurements(result, data)) * STEP_S
    print(f'site 2 drew {drawn / 1e3:.3f} kJ, the rig measured {rig / 1e3:.3f} kJ')
    assert drawn > 1.0e5
    # one measurement per step on both sides; they differ by the few samples at the two
    # ends and by the steps a stalled process made up at once
    assert abs(drawn - rig) <= 5e-3 * abs(rig)


def test_the_bench_draws_more_than_the_sites_motors_by_what_the_maps_predict(two_hosts, replayed):
    result, data = two_hosts
    np_.assert_running_throughout(data, COUPLING_OUT)
    measured = _measurements(result, data)
    torque = np.array([sum(m.torque) for m in measured])
    speed = np.array([np.mean(m.speed) for m in measured])
    e_rig = sum(m.electrical_power for m in measured) * STEP_S
    e_bench = _motor_power(MotorParams(**WORSE_MOTORS), torque, speed).sum() * STEP_S
    e_points = _motor_power(MotorParams(), torque, speed).sum() * STEP_S
    predicted = e_bench / e_points - 1.0
    drawn = sum(m.electrical_power for m in _steps(result, data, '/site2/motor/state')) * STEP_S
    engine = {name: r.site2_state[0, STATE_MOTOR_ELECTRICAL_ENERGY] for name, r in replayed.items()}
    print(
        f"motors: rig {e_rig / 1e3:.3f} kJ, the site drew {drawn / 1e3:.3f} kJ; the site's "
        f'motors at the measured points {e_points / 1e3:.3f} kJ (prediction '
        f'{predicted:+.3%}); engine on the replayed link: with the rig '
        f'{engine["rig"] / 1e3:.3f} kJ ({drawn / engine["rig"] - 1:+.3%}), all-model '
        f'{engine["model"] / 1e3:.3f} kJ ({drawn / engine["model"] - 1:+.3%})'
    )
    # the bench's power is its map at its operating points (noise off)
    assert e_rig == pytest.approx(e_bench, rel=1e-9)
    # offline on this segment: +13.15 % over the all-model run, +13.37 % at link delay 0
    assert 0.10 < predicted < 0.17
    # the engine with the same rig on the replayed link: the bench's timing (its own
    # clock, the measurement taken 0-20 steps late instead of one) is not replayed; the
    # two-host energies of test_two_hosts agree within 1 %, twice that here
    assert drawn == pytest.approx(engine['rig'], rel=0.02)
    # against the all-model engine on the same link: the bench's extra losses, the drive
    # the same to within the 2 % above
    assert drawn / engine['model'] - 1.0 == pytest.approx(predicted, abs=0.03)

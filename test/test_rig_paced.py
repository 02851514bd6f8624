# SPDX-License-Identifier: Apache-2.0
"""Paced runs (``fcev run --mode paced``, real time) of the headline segment with a rig.

The headline configuration (``config/experiments/headline.yaml``: 400 ms both ways, the
sliding observer with lambda 0.5 1/s) on its first 40 s (WLTC class 3b 589-629 s), one
run each through the live graph on the wall clock (:func:`fcev_bringup.graph.run_graph`,
``mode='paced'``, real-time factor 1):

* all components as models (the reference);
* site 1's fuel cell as an ``fcev_rig`` process whose stack has 10 % more ohmic
  resistance than the site's model (0.1 s actuator lag, 5 kW/s);
* site 2's in-wheel motors as a rig 5 % less efficient at their rated point (0.874
  against 0.92; 20 ms torque lag, 5 kN*m/s per motor).

Every run records every step (``recording_period_s`` = the step), so the energies are
the sums the sites integrate. The facts checked: the bag holds the rig's command and
measurement topics at every step; the site consumed the measurements (its bus balance
closes with the measured power within 0.5 %); and the rig run differs from the all-model
run in the direction and by roughly the amount the changed component predicts: the
fuel cell burns more hydrogen per joule by what the polarisation curve gives at the
measured powers (``src/fcev_bringup/test/test_rigs.py`` offline: +2.78 %), the motors
draw more electrical energy by what the bench's efficiency map gives at the measured
operating points (offline ``test_motor_rig.py``: +13.37 %).

The paced graph is a like-for-like of the reference only while both sites stayed in
normal operation: each test first asserts that no coupling sample left ``running``
(:func:`node_processes.assert_running_throughout`). The site takes the measurements
queued on its subscription at each step (``fcev_common.rig_input``); for a loaded
machine the rig's limits are wider than the defaults (:data:`LIMITS`: why). ``-s``
prints the figures (wall time, energies, the measurements taken and how old they were
when used); docs/rigs.md, "Rigs in paced and two-host runs", has them.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import node_processes as np_
import numpy as np
import pytest

from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import run_graph
from fcev_common.contract import site_topics
from fcev_rig.model import RigParams
from fcev_site1.fuel_cell import steady_state_current_a
from fcev_site2.motor import motors_power
from fcev_site2.params import MotorParams, Site2Params

pytestmark = pytest.mark.realtime(53)

RUN = 'd400_sliding_l0.5'
STEP_S = 0.01
STEP_NS = 10_000_000
SEGMENT_S = 40.0
#: Steps every run must hold from step 0 on: the segment's 4000 but the last, which the
#: clock's end time (39.99 s) leaves to the drain of a loaded run.
N_STEPS = round(SEGMENT_S / STEP_S) - 1
COUPLING_OUT = (site_topics('site1').out, site_topics('site2').out)
#: Wall-time limit of one run: 40 s paced plus start (numba kernels, discovery: tens of
#: seconds at a load of 10-15 on 2 cores) and the drain [s].
RUN_TIMEOUT_S = 400.0
#: The rig's limits at its site. A paced site that wakes up late runs the steps due at
#: once, before it takes the measurements that arrived meanwhile, so it holds the last
#: one for as long as it stalled: with the defaults (0.05 s, 0.5 s) a fuel cell run at a
#: load average of 9 had 38 % of its measurements stale and 11 rig outages (the age on
#: /diagnostics up to 2.58 s), site 1 in its safe state for 1574 of 4000 steps; with
#: timeout_s 1.0 (test_rig_faults) one at a load of 8.5 still had 19 steps in it.
LIMITS = {'timeout_s': 3.0, 'max_age_s': 0.2}
#: Both sites' link timeout [s] in every run (default 0.5): at load averages of 17-25 the
#: link monitor of a site took the other's samples up to 1.09 s late and put it in its
#: safe state for 135-383 steps, in the all-model run as in the rig runs.
LINK_TIMEOUT = {'link.timeout_s': 3.0}
WORSE_STACK = {'ohmic_resistance_ohm': 0.00033, 'peak_power_w': 6300.0}
WORSE_MOTORS = {'rated_efficiency': 0.874}
RIGS = {
    'fuel_cell': {
        **LIMITS,
        'actuator': {'lag_s': 0.1, 'rate_limit_w_per_s': 5000.0},
        'fuel_cell': WORSE_STACK,
    },
    'motor': {
        **LIMITS,
        'actuator': {'lag_s': 0.02, 'rate_limit_nm_per_s': 5000.0},
        'motor': WORSE_MOTORS,
    },
}
#: Diagnostics status of each rig.
RIG_STATUS = {'fuel_cell': 'site1: rig fuel_cell', 'motor': 'site2: rig motor'}


def _experiment(which: str):
    """The headline run on 40 s, every step recorded; ``which`` a component of RIGS
    (as a rig) or ``model``."""
    data = {
        'name': f'rig_paced_{which}',
        'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 589.0 + SEGMENT_S},
        'step_s': STEP_S,
        'recording_period_s': STEP_S,
        'link': {'model': 'constant', 'delay_s': 0.4},
        'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
        'reference': False,
    }
    if which != 'model':
        data['rigs'] = {which: RIGS[which]}
    return parse_experiment(data)


#: The sites' parameters set last.
SITE_OVERRIDES = {site: LINK_TIMEOUT for site in ('site1', 'site2')}


class Paced(NamedTuple):
    """One paced run: its bag's messages and the run's outcome."""

    data: dict
    wall_time_s: float


@pytest.fixture(scope='module')
def paced(tmp_path_factory, ros_env_factory):
    """``paced(which)``: the paced run of ``_experiment(which)``, run once."""
    done: dict[str, Paced] = {}

    def get(which: str) -> Paced:
        if which not in done:
            experiment = _experiment(which)
            (run,) = experiment.runs
            out = tmp_path_factory.mktemp(f'paced_{which}')
            start = time.monotonic()
            result = run_graph(
                experiment,
                run,
                out / 'bags' / RUN,
                mode='paced',
                env=ros_env_factory(out / 'log'),
                timeout_s=RUN_TIMEOUT_S,
                site_overrides=SITE_OVERRIDES,
            )
            assert not result.interrupted
            done[which] = Paced(np_.read_bag(result.bag), time.monotonic() - start)
            print(f'\n{which}: paced run {done[which].wall_time_s:.1f} s of wall time')
        return done[which]

    return get


def _steps(run: Paced, topic: str) -> list:
    """The messages of ``topic`` of steps 0 .. N_STEPS - 1, checked to be one per step."""
    msgs = [m for _, m in run.data[topic]]
    k = np.array([np_.stamp_ns(m) for m in msgs]) / STEP_NS
    np.testing.assert_array_equal(k[:N_STEPS], np.arange(N_STEPS), err_msg=topic)
    return msgs[:N_STEPS]


def _column(run: Paced, topic: str, field: str) -> np.ndarray:
    return np.array([getattr(m, field) for m in _steps(run, topic)])


def _age_steps(used: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Per step ``k``: ``k - j`` for the latest ``j <= k`` whose measurement equals what
    the site used at ``k`` (relative 1e-9), -1 where none does."""
    out = np.full(used.size, -1)
    for k, value in enumerate(used):
        hit = np.flatnonzero(np.abs(measured[: k + 1] - value) <= 1e-9 * max(abs(value), 1.0))
        if hit.size:
            out[k] = k - hit[-1]
    return out


def _assert_every_step_used_a_measurement(ages: np.ndarray) -> None:
    """From the first step that had one, every step used one of the rig's measurements,
    none stamped after the step (age >= 0). Before it the component counts as delivering
    nothing: the rig's first sample reached the site at step 1-35 in the runs measured (a
    site that starts behind its clock), within ``timeout_s`` (else the safe state)."""
    first = int(np.argmax(ages >= 0))
    assert ages[first] >= 0 and first < round(LIMITS['timeout_s'] / STEP_S)
    assert np.all(ages[first:] >= 0), f'steps using no measurement: {np.flatnonzero(ages < 0)}'


def _print_ages(component: str, ages: np.ndarray) -> None:
    shares = ', '.join(f'{j}: {np.mean(ages == j):.1%}' for j in range(3))
    print(
        f'{component}: the measurement the site used was k steps old ({shares}, more: '
        f'{np.mean(ages > 2):.1%}, max {ages.max()}; none matched {np.mean(ages < 0):.1%})'
    )


def _healthy(run: Paced) -> None:
    """Both sites stayed running (no safe state: a rig that timed out would show)."""
    np_.assert_running_throughout(run.data, COUPLING_OUT)


def _rig_counts(run: Paced, component: str) -> dict[str, str]:
    """The last ``/diagnostics`` values of the rig's status at its site."""
    values = [
        {kv.key: kv.value for kv in s.values}
        for _, msg in run.data['/diagnostics']
        for s in msg.status
        if s.name == RIG_STATUS[component]
    ]
    assert values, f'no {RIG_STATUS[component]} status on /diagnostics'
    return values[-1]


def _fuel_cell(run: Paced) -> tuple[float, float]:
    """Hydrogen [kg] and fuel cell energy [J] over the steps (what the bag's fuel cell
    state says: the rig's measurement when it is a rig)."""
    fc = _steps(run, '/site1/fuel_cell/state')
    return fc[-1].h2_consumed, sum(m.power for m in fc) * STEP_S


def _motor_power(motor: MotorParams, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Electrical power of ``motor`` at total torques and shaft speeds [W]."""
    kernel = Site2Params(motor=motor).kernel()
    return np.array([motors_power(kernel, t, w)[2] for t, w in zip(torque, speed)])


def _measured_points(run: Paced) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Total torque [N*m], shaft speed [rad/s] and electrical power [W] of every rig
    measurement of the motors."""
    msgs = _steps(run, '/site2/motor/measurement')
    torque = np.array([sum(m.torque) for m in msgs])
    speed = np.array([np.mean(m.speed) for m in msgs])
    return torque, speed, np.array([m.electrical_power for m in msgs])


def _shaft_energy(run: Paced) -> float:
    """Mechanical energy of the motors over the steps (site 2's motor state) [J]."""
    torque = _column(run, '/site2/motor/state', 'torque')
    return float((torque * _column(run, '/site2/motor/state', 'speed')).sum() * STEP_S)


@pytest.mark.parametrize(
    ('component', 'command', 'measurement'),
    [
        ('fuel_cell', '/site1/fuel_cell/command', '/site1/fuel_cell/state'),
        ('motor', '/site2/motor/command', '/site2/motor/measurement'),
    ],
    ids=['fuel_cell', 'motor'],
)
def test_the_bag_holds_the_rigs_command_and_measurement_at_every_step(
    paced, component, command, measurement
):
    run = paced(component)
    _healthy(run)
    commands, measured = _steps(run, command), _steps(run, measurement)
    counts = _rig_counts(run, component)
    print(
        f'{component}: rig measurements received {counts["received"]}, accepted '
        f'{counts["accepted"]}, stale {counts["stale"]}, outages {counts["outages"]}'
    )
    assert int(counts['outages']) == 0 and int(counts['nonfinite']) == 0
    assert [m.seq for m in commands] == list(range(N_STEPS))
    if component == 'fuel_cell':
        assert max(m.power_setpoint for m in commands) > 2000.0  # the ECU drove the stack
        assert max(m.power for m in measured) > 2000.0
    else:
        assert all(len(m.torque_setpoint) == 4 for m in commands)
        assert all(len(m.torque) == len(m.speed) == 4 for m in measured)
        assert max(sum(m.torque_setpoint) for m in commands) > 500.0


def test_site1_consumed_the_fuel_cell_measurements_its_bus_balance_closes_with_them(paced):
    run = paced('fuel_cell')
    _healthy(run)
    measured = _column(run, '/site1/fuel_cell/state', 'power')
    battery = _column(run, '/site1/battery/power', 'power')
    source_power = _column(run, '/site1/coupling/out', 'source_power')
    source = source_power.sum()
    parts = (measured + battery).sum()
    print(
        f'site 1 bus: sources {source * STEP_S / 1e3:.3f} kJ, measured fuel cell + battery '
        f'{parts * STEP_S / 1e3:.3f} kJ ({parts / source - 1:+.4%})'
    )
    ages = _age_steps(source_power - battery, measured)
    _print_ages('fuel cell', ages)
    _assert_every_step_used_a_measurement(ages)
    assert measured.sum() > 0.2 * source  # the fuel cell delivered a share of it
    # the site's source power is the measured power it used plus the battery's: summed,
    # the measurements it used are the bag's up to the few steps by which the rig runs
    # ahead of or behind the site (lock-step: one step, 0.0 %)
    assert abs(parts - source) <= 5e-3 * abs(source)


def test_site2_consumed_the_motor_measurements_its_bus_balance_closes_with_them(paced):
    run = paced('motor')
    _healthy(run)
    used = _column(run, '/site2/motor/state', 'electrical_power')
    request = _column(run, '/site2/coupling/out', 'power_request')
    _, _, measured = _measured_points(run)
    drawn, rig = used.sum() * STEP_S, measured.sum() * STEP_S
    print(
        f'site 2 bus: drawn {drawn / 1e3:.3f} kJ, rig measured {rig / 1e3:.3f} kJ '
        f'({drawn / rig - 1:+.4%})'
    )
    ages = _age_steps(used, measured)
    _print_ages('motors', ages)
    # the power request site 1 serves is the measured power the site used, step by step
    np.testing.assert_array_equal(request, used)
    assert drawn > 1.0e5
    _assert_every_step_used_a_measurement(ages)
    # what the site drew is the rig's measured energy, but for the measurements it held
    # while it caught up after a stall (a paced site runs the due steps at once): at a
    # load average of 14-19, 13 % of the steps used one more than 2 steps old (up to 45),
    # and the fast-changing motor power summed +0.63 % (at 13-25, 8 %, up to 16: -0.07 %);
    # the fuel cell's smooth power closes within 0.5 % (above). Twice the larger figure.
    assert abs(drawn - rig) <= 1.2e-2 * abs(rig)


def test_more_resistance_burns_more_hydrogen_per_joule_as_the_polarisation_curve_predicts(
    paced,
):
    model, rig = paced('model'), paced('fuel_cell')
    _healthy(model)
    _healthy(rig)
    h2_model, e_model = _fuel_cell(model)
    h2_rig, e_rig = _fuel_cell(rig)
    # prediction: steady-state current at each measured power, R + R_a up by 0.03 mohm
    base = RigParams().fuel_cell
    worse = RigParams.from_flat({'fuel_cell': WORSE_STACK}).fuel_cell
    powers = _column(rig, '/site1/fuel_cell/state', 'power')
    i_old, i_new = (
        sum(
            steady_state_current_a(p, s.n_cells, s.open_circuit_voltage_v, s.total_resistance_ohm)
            for p in powers
        )
        for s in (base, worse)
    )
    predicted = i_new / i_old - 1.0
    measured = (h2_rig / e_rig) / (h2_model / e_model) - 1.0
    print(
        f'fuel cell: all-model H2 {h2_model * 1e3:.4f} g / {e_model / 1e3:.3f} kJ, rig '
        f'{h2_rig * 1e3:.4f} g / {e_rig / 1e3:.3f} kJ; H2 per joule {measured:+.3%}, '
        f'predicted {predicted:+.3%}'
    )
    # power following: the ECU asks the same energy of both stacks (offline rig against
    # model: 0.3 %); two paced runs differ by the timing of their exchanges and the
    # measurements the site held: rig against all-model -0.03, -0.5, -0.6 and -3.5 % in
    # four pairs at load averages of 8-20
    assert e_rig == pytest.approx(e_model, rel=0.05)
    # direction and size: the power profiles of two paced runs differ, and with them the
    # hydrogen per joule (offline, model against a rig with the model's stack: 0.03 %;
    # paced against offline, all-model: 0.2 %); one percentage point is five times that
    assert predicted > 0.02
    assert measured == pytest.approx(predicted, abs=0.01)


def test_less_efficient_motors_draw_what_the_bench_map_predicts_over_the_all_model_run(paced):
    model, rig = paced('model'), paced('motor')
    _healthy(model)
    _healthy(rig)
    torque, speed, measured = _measured_points(rig)
    e_rig = measured.sum() * STEP_S
    # the bench's power is its map at its measured operating points (noise off)
    e_bench = _motor_power(MotorParams(**WORSE_MOTORS), torque, speed).sum() * STEP_S
    assert e_rig == pytest.approx(e_bench, rel=1e-9)
    # prediction: the site's motors at the same operating points
    e_points = _motor_power(MotorParams(), torque, speed).sum() * STEP_S
    predicted = e_rig / e_points - 1.0
    e_model = _column(model, '/site2/motor/state', 'electrical_power').sum() * STEP_S
    mech = {name: _shaft_energy(run) for name, run in (('model', model), ('rig', rig))}
    measured_shift = e_rig / e_model - 1.0
    print(
        f'motors: all-model {e_model / 1e3:.3f} kJ, rig {e_rig / 1e3:.3f} kJ '
        f"({measured_shift:+.3%}); the site's motors at the measured points "
        f'{e_points / 1e3:.3f} kJ (prediction {predicted:+.3%}); shaft energy all-model '
        f"{mech['model'] / 1e3:.3f} kJ, rig {mech['rig'] / 1e3:.3f} kJ; the drive's share "
        f'{e_points / e_model - 1:+.3%}'
    )
    # the same drive: the shaft energy does not depend on the motors' losses; two paced
    # runs differ by the timing of their exchanges (offline rig against model: 0.02 %)
    assert mech['rig'] == pytest.approx(mech['model'], rel=0.02)
    # offline on this segment: +13.15 % over the all-model run, +13.37 % at link delay 0
    assert 0.10 < predicted < 0.17
    # direction and size against the all-model run: the shift is the bench's map at the
    # rig run's operating points times the drive's share, the site's motors over the rig
    # run's drive against the all-model run's (measured +1.9 % with the shaft energy
    # +0.8 %: site 2 drove with measurements held up to 45 steps, the operating points
    # spread wider; held up to 16 steps: -0.05 %); twice the larger
    assert measured_shift == pytest.approx(predicted, abs=0.04)

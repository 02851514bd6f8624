# SPDX-License-Identifier: Apache-2.0
"""Paced graph: each site uses at step k the estimate stamped for t_k (docs/design.md,
"Step hand-off in paced mode").

The selection (:class:`fcev_common.handoff.EstimateBuffer`) is tested on its own first:
the own step's estimate beats the next step's, a missing one falls back to the newest
older one and counts late, nothing stamped later is used, and estimates stamped ahead
(forged or a flood of them) never displace the one for the next step.

Then ``fcev run --mode paced`` of 30 s of the headline segment (WLTC from 589 s, 400 ms each
way, sliding observers, lambda 0.5 1/s) on simulated time at real-time factor 1, with a
probe that logs every estimate and the consumed inputs at every step: site 1's
``driver/state.feedback_speed`` and site 2's ``motor/state.supply_power``, found among
the estimates by value as :mod:`fcev_bringup.link_replay` does (steps whose estimate
equals a neighbouring step's are left out). No step may use an estimate stamped for a
later step; the fraction of steps that used the one for their own step is at least
:data:`ON_TIME`; the energies to the same step are within :data:`ENERGY_RTOL` of the
offline engine's on the same (nominal) link, the relay's.

Measured on this 2-core machine (30 s, site 1 / site 2 own-step fraction; energies
against the engine):

* before the hand-off (newest estimate), load average 8-10: own step 0.14-0.48 /
  0.37-0.55, a later step 3-10 %, estimates up to 2 s late (executor backlog);
  hydrogen -11 %, fuel-cell energy -8 to -10 %, battery -3 to +5 %;
* by stamp with the site's queue taken, load 3-7: 0.94 / 0.92, hydrogen -1.7 %; load
  12-20: 0.94 / 0.82, hydrogen -3.7 %;
* and the observer's queue taken too, load 10-13: 0.96 / 0.90, hydrogen -0.8 %,
  fuel-cell energy -0.6 %, battery +0.5 %, distance +0.01 %; load 20-23: 0.94 / 0.91,
  hydrogen +0.2 %, fuel-cell energy +0.1 %, battery +0.2 %, distance +0.005 %.

The late steps left are estimates published after the site's step ran (half of them
reached a probe only after the site's state of that step): an observer behind its clock
on a loaded machine, which no hand-off without waiting can recover.
"""

from __future__ import annotations

import dataclasses

import node_processes as np_
import numpy as np
import pytest
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.time import Time

from fcev_bringup.engine import simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import run_graph
from fcev_bringup.link_replay import CONSUMED, consumed_estimates
from fcev_common.contract import STATES, site_topics
from fcev_common.handoff import EstimateBuffer
from fcev_common.lockstep import ns_to_time
from fcev_msgs.msg import Site1Coupling
from fcev_site2.site2_node import Site2Node

pytestmark = pytest.mark.realtime(41)

MS = 1_000_000
HOUR = 3_600_000 * MS
SEGMENT_S = 30.0
DT = 0.01
DT_NS = 10_000_000
#: Lower bound of the fraction of steps (where the estimate is identifiable) that used the
#: estimate for their own step: 0.82-0.96 measured with the hand-off at load averages up
#: to 20, 0.14-0.55 without it (module documentation).
ON_TIME = 0.75
#: Relative distance of the energies and the distance from the engine's: within 3.7 %
#: measured with the hand-off, hydrogen -11 % without it.
ENERGY_RTOL = 0.06
#: Probe topics: the estimates, the consumed inputs and the energy states.
PROBED = {
    site_topics('site1').estimate: 'fcev_msgs/msg/Site2Coupling',
    site_topics('site2').estimate: 'fcev_msgs/msg/Site1Coupling',
    STATES.driver: 'fcev_msgs/msg/DriverState',
    STATES.motor: 'fcev_msgs/msg/MotorState',
    STATES.fuel_cell: 'fcev_msgs/msg/FuelCellState',
    STATES.battery_power: 'fcev_msgs/msg/BatteryPower',
    STATES.vehicle: 'fcev_msgs/msg/VehicleState',
}


def _buffer(*stamps_ms: float) -> EstimateBuffer:
    """A buffer at 10 ms steps holding one estimate per stamp, its value the stamp [ms]."""
    buf = EstimateBuffer(DT_NS, [0.0])
    for ms in stamps_ms:
        assert buf.put(round(ms * MS), [float(ms)]) == ''
    return buf


@pytest.mark.parametrize(
    'arrived_ms',
    [(100.0,), (100.0, 110.0), (90.0, 100.0, 110.0, 120.0), (110.0, 100.0)],
    ids=['own only', 'own and next', 'previous, own and two later', 'next arrived first'],
)
def test_a_step_takes_the_estimate_stamped_for_it_whatever_arrived_after(arrived_ms):
    buf = _buffer(*arrived_ms)
    assert buf.take(100 * MS)
    assert buf.values == [100.0] and buf.stamp_ns == 100 * MS
    assert (buf.on_time, buf.late) == (1, 0)


def test_a_missing_estimate_falls_back_to_the_newest_older_one_and_counts_late():
    buf = _buffer(90.0, 110.0)
    assert buf.take(90 * MS)
    assert not buf.take(100 * MS)  # the one for 100 ms never came
    assert buf.values == [90.0]
    assert (buf.on_time, buf.late, buf.max_lag_ns) == (1, 1, 10 * MS)
    assert buf.take(110 * MS) and buf.values == [110.0]


def test_an_estimate_that_arrives_after_its_step_is_the_fallback_of_the_next_step():
    buf = _buffer(90.0)
    buf.take(90 * MS)
    assert not buf.take(100 * MS)
    assert buf.put(100 * MS, [100.0]) == ''  # late, but newer than what is held
    assert not buf.take(110 * MS) and buf.values == [100.0]
    assert buf.max_lag_ns == 10 * MS


def test_no_step_uses_an_estimate_stamped_after_it():
    buf = _buffer(110.0, 120.0)
    assert not buf.take(100 * MS)
    assert buf.values == [0.0] and buf.stamp_ns == -1  # the initial values held
    assert buf.waiting == 2


def test_step_zero_takes_the_initial_values_and_is_not_counted():
    buf = _buffer(10.0)
    assert not buf.take(0, due=False)
    assert buf.values == [0.0] and (buf.on_time, buf.late) == (0, 0)


def test_on_an_observer_grid_of_another_phase_the_estimate_within_the_step_is_on_time():
    buf = _buffer(97.0, 107.0)  # an observer started 3 ms before the site's grid
    assert buf.take(100 * MS) and buf.values == [97.0]


@pytest.mark.parametrize(
    'forged_ms',
    [HOUR / MS, 100.0 + 400.0, 100.0 + 1990.0],
    ids=['an hour ahead', 'within the stamp tolerance', 'at the end of the span'],
)
def test_an_estimate_stamped_ahead_does_not_displace_the_one_for_the_step(forged_ms):
    buf = _buffer(90.0)
    buf.take(90 * MS)
    assert buf.put(round(forged_ms * MS), [-1.0]) == ''
    assert buf.put(100 * MS, [100.0]) == ''
    assert buf.take(100 * MS) and buf.values == [100.0]


def test_a_flood_stamped_ahead_is_evicted_before_the_estimate_for_the_next_step():
    buf = EstimateBuffer(DT_NS, [0.0], capacity=8)
    for j in range(8):
        assert buf.put(HOUR + j * DT_NS, [-1.0]) == ''
    assert buf.put(HOUR + 8 * DT_NS, [-1.0]) == 'full'  # the furthest ahead goes
    assert buf.put(100 * MS, [100.0]) == ''
    assert buf.waiting == 8 and buf.full == 2
    assert buf.take(100 * MS) and buf.values == [100.0]


@pytest.mark.parametrize(
    ('stamp_ms', 'refused'),
    [(100.0, 'stale'), (90.0, 'stale'), (110.0, 'duplicate')],
    ids=['the stamp taken', 'older than the stamp taken', 'a second one for a stamp'],
)
def test_an_estimate_that_can_never_be_chosen_is_refused_and_counted(stamp_ms, refused):
    buf = _buffer(100.0, 110.0)
    buf.take(100 * MS)
    assert buf.put(round(stamp_ms * MS), [-1.0]) == refused
    assert getattr(buf, refused) == 1
    assert buf.take(110 * MS) and buf.values == [110.0]


@pytest.mark.parametrize(
    ('kwargs', 'message'),
    [({'step_ns': 0}, 'step_ns = 0'), ({'step_ns': DT_NS, 'capacity': -1}, 'capacity = -1')],
    ids=['no step', 'negative capacity'],
)
def test_a_bad_buffer_parameter_is_named_in_the_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EstimateBuffer(**kwargs)


# ------------------------------------------------------------------ the site node
@pytest.fixture(scope='module')
def site2(ros_env_factory, tmp_path_factory):
    """A site-2 node, paced on simulated time that does not run, consuming its estimates
    (configured, never spun: its input is fed directly)."""
    env = ros_env_factory(tmp_path_factory.mktemp('ros_log'))
    args = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'lockstep:=false']
    args += ['-p', f'input_topic:={site_topics("site2").estimate.lstrip("/")}']
    rclpy.init(args=args, domain_id=int(env['ROS_DOMAIN_ID']))
    node = Site2Node()
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _estimate(k: int, stamp_ns: int | None = None, torque: float | None = None):
    """Site 1's estimate for step ``k`` (stamped ``t_k`` unless ``stamp_ns``)."""
    msg = Site1Coupling(seq=k, torque_demand=float(k) if torque is None else torque)
    msg.source_power = 1e3
    msg.header.stamp = ns_to_time(k * DT_NS if stamp_ns is None else stamp_ns)
    return msg


@pytest.mark.parametrize(
    'lead_s', [0.4, 3600.0], ids=['0.4 s ahead (within the tolerance)', 'an hour ahead']
)
def test_a_forged_estimate_stamped_ahead_does_not_displace_the_sites_own(site2, lead_s):
    """The receiver takes the estimate stamped 0.4 s ahead (and then drops the genuine ones
    as late), or drops the one an hour ahead: either way every step uses its own."""
    inp = site2.coupling_input
    assert inp.handoff is not None
    base = 1000 if lead_s < 1 else 2000  # a stream of its own per case (the node is shared)
    inp.start(0)
    inp.step(base * DT_NS, {})
    inp.handoff.late = 0
    rx = inp.input
    drops = (rx.late, rx.ahead)
    clock = site2.get_clock()
    clock.set_ros_time_override(Time(nanoseconds=base * DT_NS + MS))
    inp._on_input(_estimate(base + 1))
    for k in range(base + 1, base + 20):
        clock.set_ros_time_override(Time(nanoseconds=k * DT_NS))
        if k == base + 5:
            inp._on_input(_estimate(k + 40, k * DT_NS + round(lead_s * 1e9), torque=-999.0))
        inp._on_input(_estimate(k + 1))  # the next step's, arrived before the step runs
        values, _ = inp.step(k * DT_NS, {})
        assert values[0] == float(k), k
    assert inp.handoff.late == 0
    late, ahead = rx.late - drops[0], rx.ahead - drops[1]
    assert (late >= 14, ahead) == ((True, 0) if lead_s < 1 else (False, 1))


def test_the_sites_late_steps_are_reported_on_its_link_diagnostics(site2, monkeypatch):
    """A step whose estimate has not arrived counts in ``estimates_late`` with its lag."""
    inp = site2.coupling_input
    base = 3000
    site2.get_clock().set_ros_time_override(Time(nanoseconds=base * DT_NS))
    inp._on_input(_estimate(base))
    inp.step(base * DT_NS, {})
    late = inp.handoff.late
    for k in (base + 1, base + 2):  # their estimates never come
        inp.step(k * DT_NS, {})
    published = []
    monkeypatch.setattr(site2._pub_diag, 'publish', published.append)
    site2.publish_diagnostics()
    (link,) = [s for s in published[0].status if s.name == 'site2: link']
    values = {kv.key: kv.value for kv in link.values}
    assert int(values['estimates_late']) == late + 2
    assert float(values['estimate_max_lag_s']) >= 2 * DT - 1e-9
    assert 'estimates_refused' in values


# ------------------------------------------------------------------ the paced graph
def _experiment():
    return parse_experiment(
        {
            'name': 'paced_handoff',
            'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 589.0 + SEGMENT_S},
            'step_s': DT,
            'recording_period_s': 0.1,
            'link': {'model': 'constant', 'delay_s': 0.4},
            'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
            'reference': False,
        }
    )


def _by_step(lines: list[dict], topic: str) -> dict[int, dict]:
    """The probed messages of ``topic`` by step index (stamp / dt)."""
    return {m['msg']['header']['stamp'] // DT_NS: m['msg'] for m in lines if m['topic'] == topic}


@pytest.fixture(scope='module')
def paced(tmp_path_factory, ros_env_factory):
    """The probe's lines of the paced run and the graph's result."""
    tmp = tmp_path_factory.mktemp('paced_handoff')
    env = ros_env_factory(tmp / 'ros_log')
    experiment = _experiment()
    out = tmp / 'probe.jsonl'
    with np_.Processes(env, tmp / 'logs') as procs:
        procs.script(
            'probe', np_.PROBE, '--out', str(out), *(f'{t}:{k}' for t, k in PROBED.items())
        )
        result = run_graph(
            experiment, experiment.runs[0], tmp / 'bag', mode='paced', env=env, timeout_s=300.0
        )
        procs.stop('probe')
    return np_.read_lines(out), result


@pytest.fixture(scope='module')
def engine():
    """The offline engine's run, every step recorded (the energies to any step)."""
    return simulate(dataclasses.replace(_experiment(), recording_period_s=DT))


def _consumed(lines: list[dict], site: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, the step of the estimate each consumed, and whether it was identifiable
    (its value differs from the estimates for the neighbouring steps)."""
    state, field, est_field = CONSUMED[site]
    est = _by_step(lines, site_topics(site).estimate)
    states = _by_step(lines, state)
    seq = np.array(sorted(est), np.int64)
    values = np.array([est[j][est_field] for j in seq])
    steps = np.array(sorted(k for k in states if k > 0), np.int64)
    used = consumed_estimates(seq, values, steps, np.array([states[k][field] for k in steps]))
    value = dict(zip(seq.tolist(), values.tolist()))
    clear = np.array(
        [
            k in value and value[k] != value.get(k - 1) and value[k] != value.get(k + 1)
            for k in steps.tolist()
        ]
    )
    return steps, used, clear


@pytest.mark.parametrize('site', ['site1', 'site2'])
def test_no_step_uses_an_estimate_stamped_for_a_later_step(paced, site):
    lines, _ = paced
    steps, used, clear = _consumed(lines, site)
    on_time = np.mean(used[clear] == steps[clear])
    print(
        f'{site}: {steps.size} steps, {clear.sum()} identifiable: own step {on_time:.3f}, '
        f'later step {np.mean(used[clear] > steps[clear]):.3f}, '
        f'earlier {np.mean(used[clear] < steps[clear]):.3f}, '
        f'largest lag {int(np.max(steps - used))} steps'
    )
    assert clear.sum() > 0.5 * SEGMENT_S / DT
    assert not np.any(used[clear] > steps[clear])
    assert on_time >= ON_TIME


def test_energies_are_near_the_engines(paced, engine):
    lines, _ = paced
    # the estimates carry the other site's status: the engine has no safe state
    off = sum(
        1
        for m in lines
        if m['topic'] in PROBED and 'status' in m['msg'] and m['msg']['status'] != 0
    )
    if off:
        pytest.skip(f'{off} estimates say a site left the running state: no like-for-like')
    fc = _by_step(lines, STATES.fuel_cell)
    bp = _by_step(lines, STATES.battery_power)
    veh = _by_step(lines, STATES.vehicle)
    n = min(max(fc), max(bp), max(veh))  # the last step every energy topic has
    assert n >= 0.9 * SEGMENT_S / DT
    assert all(k in fc and k in bp for k in range(n)), 'states missing'
    ours = {
        'h2_consumed_g': fc[n]['h2_consumed'] * 1e3,
        'fc_energy_kj': sum(fc[k]['power'] for k in range(n)) * DT / 1e3,
        'battery_energy_kj': sum(bp[k]['power'] for k in range(n)) * DT / 1e3,
        'distance_m': veh[n]['distance'],
    }
    theirs = {
        'h2_consumed_g': engine.signal('site1.h2_consumed')[0, n] * 1e3,
        'fc_energy_kj': engine.signal('site1.fc_power')[0, :n].sum() * DT / 1e3,
        'battery_energy_kj': engine.signal('site1.bat_power')[0, :n].sum() * DT / 1e3,
        'distance_m': engine.signal('site2.distance')[0, n],
    }
    for key, value in ours.items():
        print(
            f'{key}: paced {value:.4f}, engine {theirs[key]:.4f} ({value / theirs[key] - 1:+.3%})'
        )
    for key, value in ours.items():
        assert value == pytest.approx(theirs[key], rel=ENERGY_RTOL), key

# SPDX-License-Identifier: Apache-2.0
"""A lock-step run with a component as a rig process equals the offline engine with the
same rig parameters (sensor noise off), on every state topic, to within 1e-9 relative.

The headline segment (400 ms both ways, sliding observer lambda 0.5 1/s) with, one run
each, site 1's fuel cell as a bench whose stack has 10 % more ohmic resistance than the
site's model (0.1 s actuator lag, 5 kW/s rate limit), site 2's in-wheel motors as a
bench 5 % less efficient at their rated point (20 ms torque lag, 5 kN*m/s per motor), and
site 2's road load on a chassis dynamometer emulating a car 10 % heavier than the site's
model (20 ms wheel torque lag, 20 kN*m/s):
real processes (site1, site2, relay, observers, the ``fcev_rig`` rig, clock, recorder)
against the compiled engine. The bag also holds the command (and the measurement) topic,
and the site consumed the rig's measurements: its bus balances with the measured power.
One more run has both of site 2's rigs at once, each its own ``fcev_rig`` process.
A further run has site 1's battery pack on a cycler whose cells have 10 % more internal
resistance (20 ms power lag, 1 MW/s); its measurement travels as ``sensor_msgs/BatteryState``
(float32 fields), rounded the same way in the engine.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

from fcev_common.contract import STATES, site_topics

pytestmark = pytest.mark.realtime(11)

#: The sites' model states and coupling outputs (the contract's names).
STATE_TOPICS = (*STATES, site_topics('site1').out, site_topics('site2').out)
RUN = 'd400_sliding_l0.5'
#: The rig of each run: the component's entry of the experiment's ``rigs`` section.
RIGS = {
    'fuel_cell': {
        'timeout_s': 0.5,
        'max_age_s': 0.05,
        'actuator': {'lag_s': 0.1, 'rate_limit_w_per_s': 5000.0},
        'fuel_cell': {'ohmic_resistance_ohm': 0.00033, 'peak_power_w': 6300.0},
    },
    'battery': {
        'timeout_s': 0.5,
        'max_age_s': 0.05,
        'actuator': {'lag_s': 0.02, 'rate_limit_w_per_s': 1.0e6},
        'battery': {'cell_resistance_ohm': 0.011},
    },
    'motor': {
        'timeout_s': 0.5,
        'max_age_s': 0.05,
        'actuator': {'lag_s': 0.02, 'rate_limit_nm_per_s': 5000.0},
        'motor': {'rated_efficiency': 0.874},
    },
    'road_load': {
        'timeout_s': 0.5,
        'max_age_s': 0.05,
        'actuator': {'lag_s': 0.02, 'rate_limit_nm_per_s': 20000.0},
        'vehicle': {'mass_kg': 1760.0},
    },
}
#: Runs with several rigs at one site (each its own process): the components, by run name.
COMBINED = {'motor_and_road_load': ('motor', 'road_load')}


def _experiment(component: str):
    """The experiment of one rig (a component) or of several (a :data:`COMBINED` name)."""
    from fcev_bringup.experiment import parse_experiment

    components = COMBINED.get(component, (component,))

    return parse_experiment(
        {
            'name': f'rig_lockstep_{component}',
            'cycle': {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 609.0},
            'step_s': 0.01,
            'link': {'delay_s': 0.4},
            'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
            'reference': False,
            'rigs': {c: RIGS[c] for c in components},
        }
    )


def _by_stamp(bag: Path, topic: str, value: Callable[[Any], Any]) -> dict[int, Any]:
    """Stamp -> ``value(msg)`` of each message of ``topic``."""
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f'{bag}: no topic {topic}'
        out = {}
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            out[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = value(msg)
    return out


def _fields(msg: Any) -> dict[str, object]:
    """The message's float and float-array fields (arrays as lists)."""
    values = {name: getattr(msg, name) for name in msg.__dataclass_fields__}
    return {
        name: (value if isinstance(value, float) else [float(x) for x in value])
        for name, value in values.items()
        if isinstance(value, float) or getattr(value, 'dtype', None) == 'float64'
    }


def _messages(bag: Path, topic: str) -> dict[int, dict[str, object]]:
    """Stamp -> the message's float and float-array fields (arrays as lists)."""
    return _by_stamp(bag, topic, _fields)


@pytest.fixture(scope='module')
def runs(tmp_path_factory, ros_env_factory):
    """``runs(component)``: (offline bag, lock-step bag) of the run with that rig, run once."""
    from fcev_bringup.engine import run_experiment
    from fcev_bringup.graph import run_graph

    done: dict[str, tuple[Path, Path]] = {}

    def both(component: str) -> tuple[Path, Path]:
        if component not in done:
            experiment = _experiment(component)
            (run,) = [r for r in experiment.runs if r.id == RUN]
            offline = tmp_path_factory.mktemp(f'offline_{component}')
            run_experiment(experiment, offline, jobs=1)
            live = tmp_path_factory.mktemp(f'live_{component}')
            env = ros_env_factory(live / 'log')
            result = run_graph(
                experiment, run, live / 'bags' / RUN, mode='lockstep', env=env, timeout_s=600
            )
            assert not result.interrupted
            done[component] = (offline / 'bags' / RUN, live / 'bags' / RUN)
        return done[component]

    return both


@pytest.mark.parametrize('topic', STATE_TOPICS)
@pytest.mark.parametrize('component', [*sorted(RIGS), *COMBINED])
def test_every_state_topic_equals_the_engine_with_the_same_rig(runs, component, topic):
    offline, live = runs(component)
    engine, graph = _messages(offline, topic), _messages(live, topic)
    assert sorted(graph) == sorted(engine) and len(engine) >= 200
    worst = 0.0
    for stamp, fields in engine.items():
        for name, value in fields.items():
            other = graph[stamp][name]
            scale = max(abs(value), abs(other))
            if scale > 0.0:
                worst = max(worst, abs(other - value) / scale)
    assert worst <= 1e-9, f'{topic}: largest relative difference {worst:.3g}'


def test_the_bag_holds_the_command_and_site1_consumed_the_measurements(runs):
    _, live = runs('fuel_cell')
    command = _messages(live, '/site1/fuel_cell/command')
    state = _messages(live, '/site1/fuel_cell/state')
    assert sorted(command) == sorted(state)
    assert max(c['power_setpoint'] for c in command.values()) > 2000.0
    battery = _messages(live, '/site1/battery/power')
    out = _messages(live, '/site1/coupling/out')
    # on the recording grid: the bus energy the site delivered is the measured fuel cell
    # energy (the rig's topic) plus the battery's, to within 0.5 % (the site uses each
    # measurement one step after it was taken)
    source = sum(out[t]['source_power'] for t in out)
    parts = sum(state[t]['power'] + battery[t]['power'] for t in out)
    fuel_cell = sum(state[t]['power'] for t in out)
    assert fuel_cell > 0.2 * source
    assert abs(parts - source) <= 5e-3 * abs(source)


def test_the_bag_holds_the_motor_topics_and_site2_consumed_the_measurements(runs):
    _, live = runs('motor')
    command = _messages(live, '/site2/motor/command')
    measured = _messages(live, '/site2/motor/measurement')
    assert sorted(command) == sorted(measured) and len(command) >= 200
    assert all(len(c['torque_setpoint']) == 4 for c in command.values())
    assert all(len(m['torque']) == len(m['speed']) == 4 for m in measured.values())
    assert max(sum(c['torque_setpoint']) for c in command.values()) > 500.0
    state = _messages(live, '/site2/motor/state')
    out = _messages(live, '/site2/coupling/out')
    # the power request site 1 serves is the measured power the site used, step by step
    assert all(out[t]['power_request'] == state[t]['electrical_power'] for t in out)
    # on the recording grid: what the site drew is the rig's measured power, to within
    # 0.5 % (the site uses each measurement one step after it was taken)
    drawn = sum(state[t]['electrical_power'] for t in out)
    rig = sum(measured[t]['electrical_power'] for t in out)
    assert drawn > 1.0e5
    assert abs(drawn - rig) <= 5e-3 * abs(rig)


def _speeds(bag: Path, topic: str) -> dict[int, float]:
    """Stamp -> ``twist.linear.x`` of a ``geometry_msgs/TwistStamped`` topic."""
    return _by_stamp(bag, topic, lambda msg: msg.twist.linear.x)


def test_the_bag_holds_the_dynamometer_topics_and_site2_drove_on_its_speed(runs):
    _, live = runs('road_load')
    command = _messages(live, '/site2/road_load/command')
    measured = _speeds(live, '/site2/road_load/measurement')
    assert sorted(command) == sorted(measured) and len(command) >= 200
    # WLTC 589-609 s: the car stands for 11.5 s, then accelerates (no braking on this
    # segment): the site's wheel torque, + driving, is never negative and reaches 300 N*m
    assert max(c['wheel_torque'] for c in command.values()) > 300.0
    assert min(c['wheel_torque'] for c in command.values()) >= 0.0
    vehicle = _messages(live, '/site2/vehicle/state')
    # the dynamometer's speed at stamp t is the one at t + dt, what the site used at its
    # next step: on the recording grid the two differ by at most the change of one step
    worst = max(abs(vehicle[t]['speed'] - measured[t]) for t in measured)
    accel = max(abs(vehicle[t]['acceleration']) for t in measured)
    assert max(measured.values()) > 8.0 and worst <= 1.5 * accel * 0.01 + 1e-9


def test_the_bag_holds_the_battery_topics_and_site1_consumed_the_measurements(runs):
    _, live = runs('battery')
    command = _messages(live, '/site1/battery/command')
    state = _messages(live, '/site1/battery/state')
    assert sorted(command) == sorted(state) and len(command) >= 200
    assert max(c['power_setpoint'] for c in command.values()) > 5000.0
    assert all(s['current'] < 0.0 for t, s in state.items() if command[t]['power_setpoint'] > 1e3)
    fuel_cell = _messages(live, '/site1/fuel_cell/state')
    out = _messages(live, '/site1/coupling/out')
    # on the recording grid: the bus energy the site delivered is the fuel cell's plus what
    # the cycler measured (BatteryState: current < 0 discharging), to within 0.5 % (the site
    # uses each measurement one step after it was taken)
    source = sum(out[t]['source_power'] for t in out)
    battery = sum(-state[t]['voltage'] * state[t]['current'] for t in out)
    parts = sum(fuel_cell[t]['power'] for t in out) + battery
    assert battery > 0.2 * source
    assert abs(parts - source) <= 5e-3 * abs(source)
    # and the cycler delivered what it was commanded, to within its lag
    commanded = sum(command[t]['power_setpoint'] for t in out)
    assert abs(battery - commanded) <= 5e-3 * abs(commanded)

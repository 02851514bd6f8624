# SPDX-License-Identifier: Apache-2.0
"""Parameters changed while the platform runs, through the nodes' parameter services.

Site 2 (preset ``paper_literal``, vehicle mass set to 1700 kg), its observer (sliding,
lambda 0.5 1/s, configured delay 0.25 s), the delay relay (0.4 s towards site 2), a
publisher of site-1 samples at 100 Hz and a recorder run on the wall clock. A client in
the test (rclpy's ``AsyncParameterClient``, the calls ``ros2 param`` makes) then

* queries model parameters: they hold the values in force (the preset's, the user's);
* sets lambda to 0.3: accepted, logged, in the observer's status gain and in the bag;
* sets lambda to 5.0: refused, because lambda*t_d = 2 > pi/2 for the measured 0.4 s
  (although stable for the configured 0.25 s), with the stable range as the reason;
* sets a read-only parameter: refused, saying so;
* switches the compensator to extrapolation (accepted) and to model_based (refused: no
  model copy), and changes site 2's safe-state deceleration and link timeout (a timeout
  below the measured delay refused).

Every accepted change, and none of the refused ones, is in the bag on
``/parameter_changes``.
"""

from __future__ import annotations

import math
import re
import time

import node_processes as np_
import pytest
import rclpy
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rosbags.highlevel import AnyReader

from fcev_common import qos
from fcev_common.contract import PARAMETER_CHANGES_TOPIC, relative, site_topics
from fcev_common.parameters import DYNAMIC_NOTE, FIXED_NOTE
from fcev_common.typestore import fcev_typestore
from fcev_msgs.msg import ObserverStatus
from fcev_site2.params import load_site2_params

DELAY_S = 0.4
STATUS = relative(site_topics('site2').observer_status)
SIGNALS = ('torque_demand', 'source_power')


class Client:
    """A node of the test's own rclpy context with parameter clients and a status log."""

    def __init__(self, domain_id: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node('live_parameter_client', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.params = {
            name: AsyncParameterClient(self.node, name) for name in ('/site2', '/observer_site2')
        }
        self.status: list[tuple[float, ObserverStatus]] = []
        self.node.create_subscription(
            ObserverStatus, STATUS, lambda m: self.status.append((time.monotonic(), m)), qos.STATE
        )

    def spin_until(self, cond, timeout_s: float, what: str, procs) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            procs.check_running()
            assert time.monotonic() < deadline, f'{what} not within {timeout_s:g} s'
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, future, procs):
        self.spin_until(future.done, 30.0, 'the parameter service answer', procs)
        return future.result()

    def get(self, node: str, names: list[str], procs) -> dict:
        reply = self.call(self.params[node].get_parameters(names), procs)
        return {n: parameter_value_to_python(v) for n, v in zip(names, reply.values)}

    def describe(self, node: str, names: list[str], procs) -> dict:
        reply = self.call(self.params[node].describe_parameters(names), procs)
        return {d.name: d for d in reply.descriptors}

    def set(self, node: str, procs, **values):
        params = [Parameter(name.replace('__', '.'), value=v) for name, v in values.items()]
        [result] = self.call(self.params[node].set_parameters(params), procs).results
        return result

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def session(tmp_path_factory, ros_env_factory):
    """The running platform, every change of the module docstring, their answers, the bag."""
    tmp = tmp_path_factory.mktemp('live_parameters')
    env = ros_env_factory(tmp / 'ros_log')
    bag = tmp / 'bag'
    out: dict = {}
    client = Client(int(env['ROS_DOMAIN_ID']))
    wall = {'use_sim_time': False, 'lockstep': False}
    recorder = {
        'bag_path': bag,
        'topics': f"['{STATUS}', '{relative(PARAMETER_CHANGES_TOPIC)}']",
        'flush_period_s': 0.2,
    }
    site2 = {'preset': 'paper_literal', 'vehicle.mass_kg': 1700.0, 'link.timeout_s': 1.0}
    observer = {
        'site': 'site2',
        'compensator.type': 'sliding',
        'compensator.lambda': 0.5,
        'compensator.delay_s': 0.25,
        'compensator.delay_filter_s': 0.2,
        'status_period_s': 0.2,
    }
    try:
        with np_.Processes(env, tmp / 'logs') as procs:
            procs.node('recorder', 'fcev_bringup', 'recorder', params={**wall, **recorder})
            procs.node('site2', 'fcev_site2', 'site2', params={**wall, **site2})
            procs.node(
                'observer',
                'fcev_observer',
                'observer',
                '-r',
                '__node:=observer_site2',
                params={**wall, **observer},
            )
            procs.node(
                'delay_relay',
                'fcev_observer',
                'delay_relay',
                params={**wall, 'site1_to_site2.delay_s': DELAY_S},
            )
            procs.publisher(tmp / 'sent.txt', f'{site_topics("site1").out}:Site1Coupling')
            for name, params in client.params.items():
                client.spin_until(
                    lambda p=params: p.services_are_ready(),
                    120.0,
                    f'parameter services of {name}',
                    procs,
                )
            # the observer has measured the relay's delay
            client.spin_until(
                lambda: client.status and client.status[-1][1].delay > 0.39,
                120.0,
                'a status with the measured delay',
                procs,
            )
            # the bag must hold statuses from before the first change: the recorder has
            # subscribed to both topics, and a few status periods pass
            procs.wait_for_log('recorder', 'recording 2 topics', 120.0)
            client.spin_for(1.0)
            out['model'] = client.get(
                '/site2',
                [
                    'motor.peak_power_w',
                    'motor.rated_power_w',
                    'vehicle.mass_kg',
                    'vehicle.tyre_radius_m',
                ],
                procs,
            )
            out['descriptors'] = {
                **client.describe('/site2', ['motor.peak_power_w', 'link.timeout_s'], procs),
                **client.describe('/observer_site2', ['compensator.lambda'], procs),
            }
            out['gain'] = client.set('/observer_site2', procs, compensator__lambda=0.3)
            changed_at = time.monotonic()
            client.spin_until(
                lambda: (
                    {m.signal for t, m in client.status if t > changed_at and m.gain == 0.3}
                    == set(SIGNALS)
                ),
                30.0,
                'both statuses with the new gain',
                procs,
            )
            out['gain_seen_s'] = time.monotonic() - changed_at
            out['unstable'] = client.set('/observer_site2', procs, compensator__lambda=5.0)
            out['read_only'] = client.set('/observer_site2', procs, compensator__delay_s=0.5)
            out['model_read_only'] = client.set('/site2', procs, vehicle__mass_kg=1500.0)
            out['to_extrapolation'] = client.set(
                '/observer_site2', procs, compensator__type='extrapolation'
            )
            out['to_model_based'] = client.set(
                '/observer_site2', procs, compensator__type='model_based'
            )
            out['deceleration'] = client.set('/site2', procs, safe_state__deceleration_mps2=3)
            # above any one-way delay a loaded machine measures (2.04 s seen at load 9)
            out['timeout'] = client.set('/site2', procs, link__timeout_s=5.0)
            out['short_timeout'] = client.set('/site2', procs, link__timeout_s=0.3)
            switched_at = time.monotonic()
            client.spin_until(
                lambda: any(
                    t > switched_at and m.compensator == 'extrapolation' for t, m in client.status
                ),
                30.0,
                'a status of the new compensator',
                procs,
            )
            out['values'] = {
                **client.get('/observer_site2', ['compensator.lambda', 'compensator.type'], procs),
                **client.get('/site2', ['safe_state.deceleration_mps2', 'link.timeout_s'], procs),
            }
            client.spin_for(0.5)  # a last status period
            procs.check_running()
            for name in ('recorder', 'publisher', 'delay_relay', 'observer', 'site2'):
                assert procs.stop(name) == 0, procs.log(name)
            out['logs'] = {name: procs.log(name) for name in ('observer', 'site2')}
    finally:
        client.close()
    out['status'] = [m for _, m in client.status]
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        out['bag'] = {}
        for conn, log_time, raw in reader.messages():
            out['bag'].setdefault(conn.topic, []).append(
                (log_time, reader.deserialize(raw, conn.msgtype))
            )
    return out


def test_model_parameters_return_the_values_in_force(session):
    preset = load_site2_params(preset='paper_literal').to_flat()
    assert session['model'] == {
        'motor.peak_power_w': 2500.0,
        'motor.rated_power_w': 800.0,  # the preset's
        'vehicle.mass_kg': 1700.0,  # the user's
        'vehicle.tyre_radius_m': preset['vehicle.tyre_radius_m'],
    }  # the dataclass default


def test_fixed_parameters_are_read_only_and_say_so_dynamic_ones_say_they_may_change(session):
    d = session['descriptors']
    assert d['motor.peak_power_w'].read_only
    assert d['motor.peak_power_w'].description.endswith(FIXED_NOTE)
    for name in ('link.timeout_s', 'compensator.lambda'):
        assert not d[name].read_only and d[name].description.endswith(DYNAMIC_NOTE)


def test_a_stable_gain_is_accepted_and_the_observer_status_shows_it(session):
    assert session['gain'].successful, session['gain'].reason
    assert session['gain_seen_s'] < 2.0  # status period 0.2 s
    assert re.search(
        r'parameter compensator\.lambda = 0\.3 \(was 0\.5\) from t = \d+\.\d{3} s',
        session['logs']['observer'],
    )


def test_a_gain_unstable_for_the_measured_delay_is_refused_with_the_stable_range(session):
    result = session['unstable']
    assert not result.successful
    match = re.search(
        r'compensator\.lambda = 5\.0: must be in the stable range 0 < lambda < '
        r'pi/\(2\*t_d\) = ([\d.]+) for the delay t_d = ([\d.]+) s',
        result.reason,
    )
    assert match, result.reason
    lambda_max, delay = float(match[1]), float(match[2])
    # the measured delay (the relay's 0.4 s, plus the observer's callback latency on a
    # loaded machine), for which 5 1/s is unstable; not the configured 0.25 s, for which
    # it would be stable (5 * 0.25 = 1.25 < pi/2); at a load average of 9 the measured
    # delay reached 2.04 s, so the upper bound only excludes absurd values
    assert DELAY_S - 0.01 < delay < 25 * DELAY_S
    assert lambda_max == pytest.approx(math.pi / 2 / delay, rel=1e-5)
    assert 'parameter change refused' in session['logs']['observer']


@pytest.mark.parametrize('key', ['read_only', 'model_read_only'])
def test_a_read_only_parameter_is_refused_saying_so(session, key):
    result = session[key]
    assert not result.successful
    assert 'read-only' in result.reason


def test_the_compensator_switches_at_run_time_but_not_to_a_model_copy_it_lacks(session):
    assert session['to_extrapolation'].successful, session['to_extrapolation'].reason
    refused = session['to_model_based']
    assert not refused.successful and 'model copy' in refused.reason
    last = session['status'][-2:]
    assert {m.signal for m in last} == set(SIGNALS)
    assert all(m.compensator == 'extrapolation' and m.delay > 0.39 for m in last)


def test_site_safe_state_and_link_timing_change_within_their_limits(session):
    assert session['deceleration'].successful and session['timeout'].successful
    refused = session['short_timeout']
    assert not refused.successful
    match = re.search(r'must exceed the measured one-way delay (\d+\.\d+) s', refused.reason)
    assert match, refused.reason
    # the relay's delay at least (more on a loaded machine: the site's callbacks lag)
    assert float(match.group(1)) >= DELAY_S
    assert session['values'] == {
        'compensator.lambda': 0.3,
        'compensator.type': 'extrapolation',
        'safe_state.deceleration_mps2': 3.0,
        'link.timeout_s': 5.0,
    }


def test_every_accepted_change_and_no_refused_one_is_in_the_bag(session):
    # In the order they were made: a late-joining recorder gets each node's kept changes
    # (TRANSIENT_LOCAL) in whatever order the writers answer.
    events: list[ParameterEvent] = sorted(
        (m for _, m in session['bag'][PARAMETER_CHANGES_TOPIC]),
        key=lambda e: (e.stamp.sec, e.stamp.nanosec),
    )
    changes = [
        (e.node, p.name, Parameter.from_parameter_msg(p).value)
        for e in events
        for p in e.changed_parameters
    ]
    assert changes == [
        ('/observer_site2', 'compensator.lambda', 0.3),
        ('/observer_site2', 'compensator.type', 'extrapolation'),
        ('/site2', 'safe_state.deceleration_mps2', 3.0),
        ('/site2', 'link.timeout_s', 5.0),
    ]
    # the status in the bag: 0.5 before the change, 0.3 from it to the switch of compensator
    stamp = [e.stamp.sec * 1_000_000_000 + e.stamp.nanosec for e in events]
    status = [
        (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m)
        for _, m in session['bag'][site_topics('site2').observer_status]
    ]
    before = {m.gain for t, m in status if t < stamp[0]}
    between = {m.gain for t, m in status if stamp[0] < t < stamp[1]}
    assert before == {0.5} and between == {0.3}

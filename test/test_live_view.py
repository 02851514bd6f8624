# SPDX-License-Identifier: Apache-2.0
"""The live view serves the graph's topics to a Foxglove WebSocket client, thinned and intact.

A publisher process sends coupling samples at 100 Hz on the six coupling topics of the graph
(sent, received and estimated samples of both directions, with their real message types;
``seq`` = tick index, every float field ``seq * 0.5``, stamp = the tick's wall time, all
logged). The ``live_view`` node runs beside it on a free port. A WebSocket client speaking
the Foxglove protocol (subprotocol ``foxglove.sdk.v1``: the SDK's name of
``foxglove.websocket.v1``, the same messages) connects, reads ``serverInfo`` and the
advertised channels, subscribes to them and decodes the binary message frames (opcode 1,
subscription id, log time, JSON payload). It must see a channel per topic with a JSON
schema of the ROS type, and messages whose values are exactly the published ones for
their ``seq`` (vehicle speed, torque demand, ...), whose stamp is the logged send time, at
most ``max_rate_hz`` per channel although 100 Hz are published.

With a host that is not a loopback address and with a busy port the node refuses to
start, naming the parameter; the pure parts (JSON of every message type of the graph, the rate
gate) and the shipped Foxglove layout (every plotted path names an exposed channel and a
numeric field of its schema) are checked without processes.
"""

from __future__ import annotations

import json
import re
import socket
import struct
import subprocess
import time
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import BatteryState
from websockets.sync.client import connect

from fcev_bringup.live_channels import (
    DEFAULT_TOPICS,
    RateGate,
    json_schema,
    message_class,
    message_json,
)
from fcev_common.contract import BAG_TOPICS, DIRECTIONS
from fcev_msgs.msg import VehicleState

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'src' / 'fcev_bringup' / 'config' / 'foxglove_layout.json'
SUBPROTOCOL = 'foxglove.sdk.v1'
#: The coupling topics of the graph (sent, received, estimated per direction) and the
#: short name of their message type, as the publisher script takes it.
COUPLING = {
    topic: d.message_type.rsplit('/', 1)[1]
    for d in DIRECTIONS
    for topic in (d.topic_out, d.topic_in, d.topic_estimate)
}
#: Coupling fields per message type.
FIELDS = {d.message_type.rsplit('/', 1)[1]: d.fields for d in DIRECTIONS}
PUBLISH_HZ = 100.0
MAX_RATE_HZ = 10.0
LISTEN_S = 4.0
#: What the client sees over LISTEN_S: the rate gate passes at most LISTEN_S * rate + 2
#: messages; at least half of the allowed rate must arrive on a 2-core machine under load.
MIN_COUNT = int(0.5 * LISTEN_S * MAX_RATE_HZ)
MAX_COUNT = int(LISTEN_S * MAX_RATE_HZ) + 2


class FoxgloveClient:
    """A minimal client of the Foxglove WebSocket protocol (JSON text + binary frames)."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}
        self.subscriptions: dict[int, int] = {}
        self.messages: dict[str, list[tuple[int, dict]]] = {}

    def pump(self, duration_s: float) -> None:
        """Handle every frame that arrives within ``duration_s``; subscribe to new channels."""
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(frame, bytes):
                self._data(frame)
            else:
                self._control(json.loads(frame))

    def _control(self, op: dict) -> None:
        if op['op'] == 'serverInfo':
            self.server_info = op
        elif op['op'] == 'advertise':
            new = []
            for channel in op['channels']:
                self.channels[channel['id']] = channel
                sub_id = len(self.subscriptions) + 1
                self.subscriptions[sub_id] = channel['id']
                new.append({'id': sub_id, 'channelId': channel['id']})
            self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': new}))

    def _data(self, frame: bytes) -> None:
        assert frame[0] == 1, f'binary opcode {frame[0]}: expected 1 (message data)'
        sub_id, log_time_ns = struct.unpack_from('<IQ', frame, 1)
        topic = self.channels[self.subscriptions[sub_id]]['topic']
        self.messages.setdefault(topic, []).append((log_time_ns, json.loads(frame[13:])))


def _wait_for_log(procs, name: str, pattern: str, timeout_s: float) -> re.Match:
    deadline = time.monotonic() + timeout_s
    while not (found := re.search(pattern, procs.log(name))):
        procs.check_running()
        assert time.monotonic() < deadline, procs.log(name)
        time.sleep(0.05)
    return found


@pytest.fixture(scope='module')
def live(tmp_path_factory, ros_env_factory):
    """A publisher of the coupling topics, the live view and a client that listened."""
    tmp = tmp_path_factory.mktemp('live_view')
    sent_log = tmp / 'sent.txt'
    with np_.Processes(ros_env_factory(tmp / 'ros_log'), tmp / 'logs') as procs:
        procs.script(
            'publisher',
            np_.PUBLISHER,
            '--log',
            str(sent_log),
            '--rate-hz',
            str(PUBLISH_HZ),
            *(f'{t}:{k}' for t, k in COUPLING.items()),
        )
        topics = ','.join(f'"{t}"' for t in COUPLING)
        procs.node(
            'live_view',
            'fcev_bringup',
            'live_view',
            '-p',
            'port:=0',
            '-p',
            f'topics:=[{topics}]',
            '-p',
            f'max_rate_hz:={MAX_RATE_HZ}',
            '-p',
            'discovery_period_s:=0.1',
        )
        url = _wait_for_log(
            procs, 'live_view', r'live view on (ws://127\.0\.0\.1:\d+)', 60.0
        ).group(1)
        _wait_for_log(procs, 'live_view', 'exposing all 6 topics', 60.0)
        started = time.monotonic()
        cpu_before = procs.cpu_seconds('live_view')
        with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            client = FoxgloveClient(ws)
            client.pump(1.0)  # serverInfo, advertise, subscribe; the first messages
            client.messages.clear()
            client.pump(LISTEN_S)
        cpu_share = (procs.cpu_seconds('live_view') - cpu_before) / (time.monotonic() - started)
        procs.check_running()
        code = procs.stop('live_view')
        log = procs.log('live_view')
        procs.stop('publisher')
    sent = np.loadtxt(sent_log, dtype=np.int64, ndmin=2)
    return {
        'client': client,
        'url': url,
        'code': code,
        'log': log,
        'cpu_share': cpu_share,
        'sent_stamp': dict(zip(sent[:, 0].tolist(), sent[:, 1].tolist())),
    }


def test_the_server_introduces_itself_on_the_foxglove_subprotocol(live):
    client = live['client']
    assert client.ws.subprotocol == SUBPROTOCOL
    assert client.server_info['name'] == 'fcev live view'


def test_every_topic_is_advertised_as_a_json_channel_with_the_ros_type_schema(live):
    channels = {c['topic']: c for c in live['client'].channels.values()}
    assert set(channels) == set(COUPLING)
    for topic, kind in COUPLING.items():
        channel = channels[topic]
        assert channel['encoding'] == 'json'
        assert channel['schemaEncoding'] == 'jsonschema'
        assert channel['schemaName'] == f'fcev_msgs/msg/{kind}'
        schema = json.loads(channel['schema'])
        assert schema['properties']['seq'] == {'type': 'integer'}
        assert schema['properties']['header']['properties']['stamp']['type'] == 'number'
        for field in FIELDS[kind]:
            assert schema['properties'][field]['type'] == 'number'


@pytest.mark.parametrize('topic', sorted(COUPLING), ids=sorted(COUPLING))
def test_every_message_carries_exactly_the_published_values(live, topic):
    received = live['client'].messages.get(topic, [])
    assert received, f'no message on {topic}'
    for _, msg in received:
        for field in FIELDS[COUPLING[topic]]:
            assert msg[field] == msg['seq'] * 0.5, (topic, field, msg)
        sent_ns = live['sent_stamp'][msg['seq']]
        assert msg['header']['stamp'] == pytest.approx(sent_ns * 1e-9, abs=1e-6)


def test_the_vehicle_speed_arrives_in_order_on_the_delayed_and_estimated_channels(live):
    messages = live['client'].messages
    for topic in ('/site2/coupling/out', '/site1/coupling/in', '/site1/coupling/estimate'):
        seqs = [m['seq'] for _, m in messages[topic]]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), topic
        speeds = [m['vehicle_speed'] for _, m in messages[topic]]
        assert speeds == [0.5 * s for s in seqs]


@pytest.mark.parametrize('topic', sorted(COUPLING), ids=sorted(COUPLING))
def test_each_channel_is_thinned_to_its_maximum_rate(live, topic):
    received = live['client'].messages[topic]
    assert MIN_COUNT <= len(received) <= MAX_COUNT, (len(received), MIN_COUNT, MAX_COUNT)


def test_log_times_are_the_reception_times_on_the_node_clock(live):
    for topic, received in live['client'].messages.items():
        for log_time_ns, msg in received:
            # after the send (not the stamp itself), within the pauses of a loaded machine
            lag_s = (log_time_ns - live['sent_stamp'][msg['seq']]) * 1e-9
            assert 0.0 < lag_s < 2.0, (topic, lag_s)


def test_the_view_costs_little_cpu_and_stops_cleanly(live):
    # 600 messages/s arrive, 60/s are decoded and sent: about 0.1 of a core measured
    assert live['cpu_share'] < 0.3, live['cpu_share']
    assert live['code'] == 0, live['log'][-2000:]


@pytest.mark.parametrize(
    'host,allowed',
    [('0.0.0.0', 'loopback address'), ('192.0.2.1', 'loopback address'), ('', 'is empty')],
    ids=['any-address', 'remote-address', 'empty'],
)
def test_a_host_that_is_not_loopback_is_refused_naming_the_parameter(ros_env, host, allowed):
    done = subprocess.run(
        [
            np_.executable('fcev_bringup', 'live_view'),
            '--ros-args',
            '-p',
            f'host:={host}' if host else 'host:=""',
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert 'parameter host' in done.stderr and allowed in done.stderr
    assert 'allow_remote' in done.stderr or not host


def test_an_invalid_topic_is_refused_naming_the_parameter(ros_env):
    done = subprocess.run(
        [
            np_.executable('fcev_bringup', 'live_view'),
            '--ros-args',
            '-p',
            'topics:=["/site1/coupling/out", "/bad name"]',
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert "parameter topics: '/bad name'" in done.stderr


def test_a_busy_port_is_refused_naming_the_parameter(ros_env):
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = subprocess.run(
            [np_.executable('fcev_bringup', 'live_view'), '--ros-args', '-p', f'port:={port}'],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 2, done.stderr
    assert f'parameter port = {port}' in done.stderr


# --- without processes -----------------------------------------------------------------


def _message_classes() -> dict[str, type]:
    return {topic: message_class(kind) for topic, kind in DEFAULT_TOPICS}


def test_the_default_topics_are_every_bag_topic_and_both_observer_statuses():
    topics = set(_message_classes())
    assert topics == {t for t, _ in BAG_TOPICS} | {
        '/site1/observer/status',
        '/site2/observer/status',
    }


def _leaves(schema: dict, prefix: str = '') -> dict[str, str]:
    """Dotted path -> JSON type of every scalar field of an object schema."""
    out = {}
    for name, sub in schema['properties'].items():
        if sub['type'] == 'object':
            out.update(_leaves(sub, f'{prefix}{name}.'))
        else:
            out[f'{prefix}{name}'] = sub['type']
    return out


def test_every_message_of_the_graph_becomes_json_matching_its_schema():
    for topic, cls in _message_classes().items():
        schema = json_schema(cls)
        obj = json.loads(json.dumps(message_json(cls()), allow_nan=False))
        assert set(obj) == set(schema['properties']), topic
        leaves = _leaves(schema)
        for path, kind in leaves.items():
            value = obj
            for part in path.split('.'):
                value = value[part]
            expected = {
                'number': (int, float),
                'integer': int,
                'boolean': bool,
                'string': str,
                'array': list,
            }[kind]
            assert isinstance(value, expected), (topic, path, value)


def test_stamps_become_seconds_and_non_finite_floats_become_null():
    vehicle = VehicleState(speed=12.25, acceleration=float('nan'), distance=float('inf'))
    vehicle.header.stamp.sec, vehicle.header.stamp.nanosec = 1_700_000_000, 250_000_000
    obj = message_json(vehicle)
    assert obj['header']['stamp'] == pytest.approx(1_700_000_000.25, abs=1e-6)
    assert (obj['speed'], obj['acceleration'], obj['distance']) == (12.25, None, None)
    battery = message_json(BatteryState(cell_voltage=[3.5, 3.75], present=True))
    assert battery['cell_voltage'] == [3.5, 3.75] and battery['present'] is True
    diag = message_json(
        DiagnosticArray(
            status=[
                DiagnosticStatus(
                    level=DiagnosticStatus.ERROR,
                    name='/site1: link',
                    values=[KeyValue(key='k', value='v')],
                )
            ]
        )
    )
    assert diag['status'] == [
        {
            'level': 2,
            'name': '/site1: link',
            'message': '',
            'hardware_id': '',
            'values': [{'key': 'k', 'value': 'v'}],
        }
    ]


@pytest.mark.parametrize(
    'arrival_hz,expected',
    [(100.0, 200), (20.0, 200), (10.0, 100)],
    ids=['faster-thinned', 'equal-all', 'slower-all'],
)
def test_the_rate_gate_passes_at_most_its_rate_over_ten_seconds(arrival_hz, expected):
    gate = RateGate(20.0)
    rng = np.random.default_rng(7)
    period_ns = 1e9 / arrival_hz
    # arrivals jittered by up to 10 % of their period, in order
    times = np.arange(int(10 * arrival_hz)) * period_ns
    times = np.sort(times + rng.uniform(0.0, 0.1 * period_ns, times.size)).astype(np.int64)
    passed = [int(t) for t in times if gate.admit(int(t))]
    assert abs(len(passed) - expected) <= 1, len(passed)


def test_the_rate_gate_lets_no_burst_through_after_a_pause():
    gate = RateGate(20.0)
    ms = 1_000_000
    arrivals = [*range(0, 1000 * ms, 10 * ms), *range(3000 * ms, 4000 * ms, 1 * ms)]
    passed = np.array([t for t in arrivals if gate.admit(t)])
    for start in range(0, 4000 * ms, 10 * ms):
        in_window = np.count_nonzero((passed >= start) & (passed < start + 500 * ms))
        assert in_window <= 0.5 * 20 + 2, (start, in_window)


def _plot_paths(layout: dict) -> list[str]:
    return [
        series['value']
        for config in layout['configById'].values()
        for series in config.get('paths', [])
    ]


def _panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panel_ids(node['first']) + _panel_ids(node['second'])


def test_the_layout_is_installed_with_the_package():
    installed = Path(get_package_share_directory('fcev_bringup')) / 'config' / LAYOUT.name
    assert installed.read_text() == LAYOUT.read_text()


def test_the_layout_places_every_configured_panel_once():
    layout = json.loads(LAYOUT.read_text())
    placed = _panel_ids(layout['layout'])
    assert sorted(placed) == sorted(layout['configById'])


def test_every_plotted_path_is_a_numeric_field_of_an_exposed_channel():
    layout = json.loads(LAYOUT.read_text())
    schemas = {topic: _leaves(json_schema(cls)) for topic, cls in _message_classes().items()}
    paths = _plot_paths(layout)
    assert len(paths) >= 15
    for path in paths:
        match = re.fullmatch(r'(/[\w/]+?)(?:\{[^}]*\})?\.([\w.]+)', path)
        assert match, path
        topic, field = match.groups()
        assert topic in schemas, path
        assert schemas[topic].get(field) in ('number', 'integer'), path


def test_the_layout_shows_each_estimate_beside_the_delayed_and_the_sent_signal():
    paths = set(_plot_paths(json.loads(LAYOUT.read_text())))
    for d in DIRECTIONS:
        for field in d.fields:
            for topic in (d.topic_out, d.topic_in, d.topic_estimate):
                assert f'{topic}.{field}' in paths, (topic, field)


def test_the_layout_shows_speed_reference_powers_torque_link_and_health():
    layout = json.loads(LAYOUT.read_text())
    paths = set(_plot_paths(layout))
    for path in (
        '/site2/vehicle/state.speed',
        '/site1/driver/state.reference_speed',
        '/site1/fuel_cell/state.power',
        '/site1/battery/power.power',
        '/site2/motor/state.torque',
        '/site2/motor/state.electrical_power',
    ):
        assert path in paths, path
    assert any(p.startswith('/link/statistics') and p.endswith('.delay_last') for p in paths)
    shown = {c.get('topicPath', '').split('.')[0] for c in layout['configById'].values()}
    for topic in (
        '/diagnostics',
        '/link/statistics',
        '/site1/observer/status',
        '/site2/observer/status',
    ):
        assert topic in shown, topic

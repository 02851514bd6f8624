# SPDX-License-Identifier: Apache-2.0
"""Live view: the signals of a running test on a Foxglove WebSocket server.

An optional node that subscribes to the topics of the graph and serves them to the
Foxglove app (or any client of the Foxglove WebSocket protocol, subprotocol
``foxglove.sdk.v1``) on ``ws://host:port``: one JSON channel per topic, named after the
topic, with the fields of the ROS message (:mod:`fcev_bringup.live_channels`: header
stamps in seconds, NaN and infinities as ``null``) and a JSON schema titled with the ROS
type. ``config/foxglove_layout.json`` arranges them: vehicle speed against the reference,
fuel cell, battery and motor power, motor torque, each coupling signal as sent, as
delayed by the link and as estimated by the observer, link statistics, observer status
and diagnostics.

The view never slows the test: its subscriptions are best effort and volatile (a
reliable publisher never waits for it), each channel passes at most ``max_rate_hz``
messages per second (:class:`fcev_bringup.live_channels.RateGate`, on the monotonic
clock), a message is decoded only when a client subscribes to its channel and is let
through, and the server sends from its own threads, dropping the oldest messages of a
client that cannot keep up. Topics are found as they appear (``discovery_period_s``);
each channel is advertised once its topic has a publisher. A message's log time is its
reception time on the node clock (simulated time with ``use_sim_time``), so a delayed
signal shows its delay beside the sent one.

The server has no authentication and listens on ``127.0.0.1`` by default; another
``host`` than a loopback address needs ``allow_remote: true`` (a trusted network only).
``port: 0`` picks a free port; the node logs the address it serves on.
"""

from __future__ import annotations

import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message

from fcev_bringup.live_channels import (
    DEFAULT_TOPICS,
    RateGate,
    channel_topic,
    check_host,
    json_schema,
    message_class,
    message_json,
)
from fcev_common import qos
from fcev_common.entry import run_nodes
from fcev_common.parameters import ConfigError, Param, declare

try:
    import foxglove
except ImportError:  # optional dependency: only this node needs it (see main)
    foxglove = None

__all__ = ['LiveViewNode', 'main']

#: Subscriptions of the live view: best effort and volatile, so that no publisher (reliable
#: or transient local) ever waits for it; a short history, since it shows the newest only.
LIVE_VIEW_QOS = qos.keep_last(10, QoSReliabilityPolicy.BEST_EFFORT, QoSDurabilityPolicy.VOLATILE)

PARAMETERS = (
    Param(
        'host',
        '127.0.0.1',
        'Address the WebSocket server listens on; a loopback address '
        'unless allow_remote is set [-].',
    ),
    Param(
        'port', 8765, 'TCP port of the WebSocket server; 0 picks a free one [-].', low=0, high=65535
    ),
    Param(
        'allow_remote',
        False,
        'Allow a host that is not a loopback address (the server '
        'has no authentication: trusted networks only) [-].',
    ),
    Param(
        'topics',
        [t for t, _ in DEFAULT_TOPICS],
        'Topics to expose, relative ones in the '
        'node namespace; each channel is named after the topic without the namespace [-].',
    ),
    Param(
        'max_rate_hz',
        20.0,
        'Maximum rate of the messages of one channel [Hz].',
        low=0.1,
        high=1000.0,
    ),
    Param(
        'discovery_period_s',
        0.5,
        'Wall time between passes that look for the topics not yet exposed [s].',
        low=0.01,
        high=60.0,
    ),
)


class _Exposed:
    """One exposed topic: its channel, message class and rate gate."""

    __slots__ = ('channel', 'cls', 'gate')

    def __init__(self, channel, cls: type, gate: RateGate) -> None:
        self.channel = channel
        self.cls = cls
        self.gate = gate


class LiveViewNode(Node):
    """Serves the listed topics as JSON channels of a Foxglove WebSocket server."""

    def __init__(self) -> None:
        super().__init__('live_view')
        p = declare(self, PARAMETERS)
        try:
            host = check_host(p['host'], p['allow_remote'])
        except ValueError as err:
            raise ConfigError(str(err)) from None
        topics = [t for t in p['topics'] if t]
        if not topics:
            raise ConfigError('parameter topics is empty: list the topics to expose')
        self._max_rate_hz = p['max_rate_hz']
        self._wanted: dict[str, str] = {}  # resolved topic name -> channel name
        for topic in topics:
            try:
                self._wanted[self.resolve_topic_name(topic)] = channel_topic(topic)
            except RuntimeError:  # rclpy's RCLError: not a valid topic name
                raise ConfigError(
                    f'parameter topics: {topic!r} is not a valid topic name'
                ) from None
        self._exposed: dict[str, _Exposed] = {}
        self._subs = []
        self._fox_context = foxglove.Context()
        try:
            self._fox_server = foxglove.start_server(
                name='fcev live view', host=host, port=p['port'], context=self._fox_context
            )
        except RuntimeError as err:
            raise ConfigError(
                f'parameter port = {p["port"]}: cannot serve on {host}:{p["port"]} ({err})'
            ) from None
        self.url = f'ws://{host}:{self._fox_server.port}'
        self.get_logger().info(
            f'live view on {self.url}: {len(self._wanted)} topics at most '
            f'{self._max_rate_hz:g} Hz each'
        )
        self._discovery = self.create_timer(
            p['discovery_period_s'], self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._discover()

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._exposed or name not in self._wanted or not types:
                continue
            if len(types) > 1:
                self.get_logger().warning(f'{name} has several types {types}; exposing {types[0]}')
            self._expose(name, types[0])
        if len(self._exposed) == len(self._wanted):
            self._discovery.cancel()
            self.get_logger().info(f'exposing all {len(self._exposed)} topics')

    def _expose(self, name: str, type_name: str) -> None:
        try:
            cls = message_class(type_name)
        except ValueError as err:
            self.get_logger().error(f'{name}: {err}; not exposed')
            self._wanted.pop(name)
            return
        channel = foxglove.Channel(
            self._wanted[name], schema=json_schema(cls), context=self._fox_context
        )
        exposed = _Exposed(channel, cls, RateGate(self._max_rate_hz))
        self._exposed[name] = exposed
        self._subs.append(
            self.create_subscription(
                cls, name, lambda data, e=exposed: self._forward(e, data), LIVE_VIEW_QOS, raw=True
            )
        )
        self.get_logger().info(f'exposing {name} ({type_name}) as channel {self._wanted[name]}')

    def _forward(self, exposed: _Exposed, data: bytes) -> None:
        if not exposed.channel.has_sinks() or not exposed.gate.admit(time.monotonic_ns()):
            return
        msg = deserialize_message(data, exposed.cls)
        exposed.channel.log(message_json(msg), log_time=self.get_clock().now().nanoseconds)

    def close(self) -> None:
        """Stop the server and close the channels."""
        for exposed in self._exposed.values():
            exposed.channel.close()
        self._fox_server.stop()


def main(argv=None) -> int:
    if foxglove is None:
        print(
            'live_view: the Python package foxglove-sdk is not installed (pip install '
            'foxglove-sdk; its version is pinned in requirements.lock)',
            file=sys.stderr,
        )
        return 2
    return run_nodes(
        'live_view', __doc__.split('\n\n')[0], PARAMETERS, lambda: [LiveViewNode()], argv
    )


if __name__ == '__main__':
    raise SystemExit(main())

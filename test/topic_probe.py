# SPDX-License-Identifier: Apache-2.0
"""Record what arrives on ROS topics, with arrival times, for the system tests.

usage: topic_probe.py --out FILE [--ready FILE] [--executor single|events] TOPIC:PKG/msg/TYPE [...]

Each message is written as one JSON line ``{"topic", "arrival_ns", "received_ns",
"msg"}``: ``arrival_ns`` is this process's wall clock when the callback ran,
``received_ns`` the middleware's reception time (also wall clock), ``msg`` the message
as nested dicts (``header.stamp`` as integer nanoseconds ``stamp_ns``). Subscriptions
are RELIABLE and VOLATILE (no replay of a transient-local history on match), depth
1000. ``--ready`` is created once every topic has at least one publisher. Runs until
SIGINT/SIGTERM. ``--executor events`` spins the probe with rclpy's events executor, as
the graph's nodes are spun (``fcev_common.entry``): its callbacks are then those of a
receiving node, but that executor passes no message info, so ``received_ns`` is null.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from fcev_common.entry import EXECUTORS, make_executor

PROFILE = QoSProfile(
    depth=1000, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE
)


def _message_class(msgtype: str):
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def to_plain(msg):
    """Nested dicts/lists of a ROS message; Time fields become integer ns."""
    if (
        hasattr(msg, 'sec')
        and hasattr(msg, 'nanosec')
        and len(msg.get_fields_and_field_types()) == 2
    ):
        return msg.sec * 1_000_000_000 + msg.nanosec
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, (list, tuple)):
        return [to_plain(m) for m in msg]
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    return msg


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('topics', nargs='+', help='TOPIC:PKG/msg/TYPE')
    parser.add_argument('--out', required=True)
    parser.add_argument('--ready', default='')
    parser.add_argument('--executor', choices=sorted(EXECUTORS), default='single')
    args = parser.parse_args()
    events = args.executor == 'events'
    rclpy.init()
    node = Node('topic_probe')
    out = open(args.out, 'w', buffering=1)
    topics = []
    for spec in args.topics:
        topic, msgtype = spec.split(':')
        topics.append(topic)

        def callback(msg, info, topic=topic) -> None:
            arrival = time.time_ns()
            out.write(
                json.dumps(
                    {
                        'topic': topic,
                        'arrival_ns': arrival,
                        'received_ns': None if info is None else info['received_timestamp'],
                        'msg': to_plain(msg),
                    }
                )
                + '\n'
            )

        node.create_subscription(
            _message_class(msgtype),
            topic,
            (lambda msg, cb=callback: cb(msg, None)) if events else callback,
            PROFILE,
        )

    def check_ready() -> None:
        if all(node.count_publishers(t) for t in topics):
            Path(args.ready).touch()
            ready_timer.cancel()

    if args.ready:
        ready_timer = node.create_timer(0.05, check_ready)
    spin(node, out, executor=make_executor(args.executor) if events else None)
    return 0


def spin(node: Node, *files, executor=None) -> None:
    """Spin ``node`` (with ``executor``, default rclpy's global one) until SIGINT/SIGTERM
    or an external shutdown; then close ``files``, destroy the node and shut rclpy down
    (every test script's way out)."""
    try:
        if executor is None:
            rclpy.spin(node)
        else:  # the events executor's spin() does not return on a signal: poll
            executor.add_node(node)
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for f in files:
            f.close()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    raise SystemExit(main())

# SPDX-License-Identifier: Apache-2.0
"""Publish coupling samples at a fixed rate on the wall clock, for the system tests.

usage: coupling_publisher.py --log FILE [--rate-hz 100] [--invalid-every N]
                             [--wait-for-subscribers] TOPIC:TYPE [TOPIC:TYPE ...]

``TYPE`` is ``Site1Coupling`` or ``Site2Coupling``. Every tick publishes one sample per
topic with ``seq`` = tick index and ``header.stamp`` = the wall time of the tick; the
float fields carry ``seq * 0.5``, except that with ``--invalid-every N`` every N-th
sample (seq % N == N - 1) carries NaN in the first field and +inf in the second. Each
published sample appends ``seq stamp_ns`` to the log file (flushed per line), so a test
knows exactly what was sent before it signalled a receiver. With
``--wait-for-subscribers`` the first tick waits until every topic has a matched
subscriber; on the way out the publisher waits up to 15 s (less than the tests allow
a stop) for every sample to be acknowledged. Runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import signal

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from fcev_common import qos
from fcev_msgs.msg import Site1Coupling, Site2Coupling

TYPES = {
    'Site1Coupling': (Site1Coupling, ('torque_demand', 'source_power')),
    'Site2Coupling': (Site2Coupling, ('vehicle_speed', 'power_request')),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('topics', nargs='+', help='TOPIC:TYPE')
    parser.add_argument('--log', required=True)
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument('--invalid-every', type=int, default=0)
    parser.add_argument('--wait-for-subscribers', action='store_true')
    args = parser.parse_args()
    # A signal only sets a flag, so a tick is never cut between publish and log.
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('coupling_publisher')
    pubs = []
    for spec in args.topics:
        topic, kind = spec.split(':')
        msg_type, fields = TYPES[kind]
        pubs.append((node.create_publisher(msg_type, topic, qos.COUPLING), msg_type, fields))
    log = open(args.log, 'w', buffering=1)
    seq = 0

    def tick() -> None:
        nonlocal seq
        stamp = node.get_clock().now()
        invalid = args.invalid_every and seq % args.invalid_every == args.invalid_every - 1
        for pub, msg_type, fields in pubs:
            msg = msg_type(seq=seq)
            msg.header.stamp = stamp.to_msg()
            setattr(msg, fields[0], math.nan if invalid else seq * 0.5)
            setattr(msg, fields[1], math.inf if invalid else seq * 0.5)
            pub.publish(msg)
        log.write(f'{seq} {stamp.nanoseconds}\n')
        seq += 1

    try:
        while args.wait_for_subscribers and not stop:
            if all(pub.get_subscription_count() > 0 for pub, _, _ in pubs):
                break
            rclpy.spin_once(node, timeout_sec=0.05)
        node.create_timer(1.0 / args.rate_hz, tick)
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.05)
    except ExternalShutdownException:
        pass
    finally:
        for pub, _, _ in pubs:  # reliable: the last samples reach the receivers before exit
            pub.wait_for_all_acked(Duration(seconds=15.0))
        log.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

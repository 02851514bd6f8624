# SPDX-License-Identifier: Apache-2.0
"""A fuel cell rig that misbehaves on purpose, for the system tests (run as a script).

usage: fake_fuel_cell_rig.py --out FILE [--nan-at N] [--range-at N] [--stale-at N]
                             [--silent-from N]

Answers every command on ``/site1/fuel_cell/command`` with a measurement on
``/site1/fuel_cell/state`` stamped like the command, whose power is the set-point plus the
command's ``seq`` [W] (so that each measurement can be told apart). The command of seq
``--nan-at`` gets a NaN power, ``--range-at`` a power of 5 MW, ``--stale-at`` a stamp 1 s
old (power 777 W); from ``--silent-from`` on the rig answers nothing. Each measurement
published is written as a JSON line ``{"seq", "stamp_ns", "power", "kind"}``.
"""

from __future__ import annotations

import argparse
import json
import math

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from fcev_msgs.msg import FuelCellCommand, FuelCellState

PROFILE = QoSProfile(
    depth=1000, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE
)
NS = 1_000_000_000


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', required=True)
    for name in ('nan-at', 'range-at', 'stale-at', 'silent-from'):
        parser.add_argument(f'--{name}', type=int, default=-1)
    args = parser.parse_args()
    rclpy.init()
    node = Node('fake_fuel_cell_rig')
    out = open(args.out, 'w', buffering=1)
    pub = node.create_publisher(FuelCellState, '/site1/fuel_cell/state', PROFILE)

    def on_command(cmd: FuelCellCommand) -> None:
        seq = cmd.seq
        if 0 <= args.silent_from <= seq:
            return
        stamp_ns = cmd.header.stamp.sec * NS + cmd.header.stamp.nanosec
        power, kind = cmd.power_setpoint + seq, 'valid'
        if seq == args.nan_at:
            power, kind = math.nan, 'nan'
        elif seq == args.range_at:
            power, kind = 5.0e6, 'out_of_range'
        elif seq == args.stale_at:
            power, kind, stamp_ns = 777.0, 'stale', stamp_ns - NS
        msg = FuelCellState(
            stack_voltage=14.0,
            current=(power / 14.0) if math.isfinite(power) else 0.0,
            power=power,
            power_command=cmd.power_command,
            h2_mass_flow=1e-5,
            h2_consumed=1e-6 * seq,
            efficiency=0.5,
        )
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS)
        pub.publish(msg)
        record = {'seq': seq, 'stamp_ns': stamp_ns, 'power': power, 'kind': kind}
        out.write(json.dumps(record) + '\n')

    node.create_subscription(FuelCellCommand, '/site1/fuel_cell/command', on_command, PROFILE)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        out.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

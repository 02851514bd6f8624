# SPDX-License-Identifier: Apache-2.0
"""A rig that misbehaves on purpose, for the system tests (run as a script).

usage: fake_rig.py --component fuel_cell|battery|motor|road_load --out FILE [--nan-at N]
                   [--range-at N] [--stale-at N] [--incomplete-at N] [--silent-from N]

Answers every command of the component (``/site1/fuel_cell/command``,
``/site2/motor/command``) with a measurement on its measurement topic stamped like the
command, whose power is told apart by the command's ``seq``: the fuel cell's power is the
set-point plus ``seq`` [W], the battery's too (current ``-power / 350 V``); the
motors draw ``1000 + seq`` [W] (each motor's torque the
set-point, its speed the dynamometer's); the road load's "power" is the speed it measures,
``1 + seq / 10`` [m/s]. The command of seq ``--nan-at`` gets a NaN power,
``--range-at`` a power of 50 MW, ``--stale-at`` a stamp 1 s old (power 777 W; the road
load's speed 55.5 m/s, within its range, far from the valid ones),
``--incomplete-at`` (motor) one motor too few; from ``--silent-from`` on the rig answers
nothing. Each measurement published is written as a JSON line ``{"seq", "stamp_ns",
"power", "kind"}``.
"""

from __future__ import annotations

import argparse
import json
import math

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from topic_probe import PROFILE, spin

from fcev_msgs.msg import (
    BatteryCommand,
    FuelCellCommand,
    FuelCellState,
    MotorCommand,
    MotorMeasurement,
    RoadLoadCommand,
)

NS = 1_000_000_000


def fuel_cell_state(cmd: FuelCellCommand, power: float, incomplete: bool) -> FuelCellState:
    return FuelCellState(
        stack_voltage=14.0,
        current=(power / 14.0) if math.isfinite(power) else 0.0,
        power=power,
        power_command=cmd.power_command,
        h2_mass_flow=1e-5,
        h2_consumed=1e-6 * cmd.seq,
        efficiency=0.5,
    )


def battery_state(cmd: BatteryCommand, power: float, incomplete: bool) -> BatteryState:
    """A 350 V pack delivering ``power`` [W]: current ``-power / 350`` (BatteryState's sign:
    < 0 discharging), SOC 0.6 (the site's SOC target), 25 C."""
    return BatteryState(
        voltage=350.0, current=-power / 350.0, percentage=0.6, temperature=25.0, present=True
    )


def motor_measurement(cmd: MotorCommand, power: float, incomplete: bool) -> MotorMeasurement:
    torque = list(cmd.torque_setpoint)[: -1 if incomplete else None]
    return MotorMeasurement(
        torque=torque, speed=[cmd.speed_setpoint] * len(torque), electrical_power=power
    )


def road_load_measurement(cmd: RoadLoadCommand, speed: float, incomplete: bool) -> TwistStamped:
    msg = TwistStamped()
    msg.twist.linear.x = speed
    return msg


#: component -> (command topic and type, measurement topic and type, measurement,
#: the valid power of a command)
COMPONENTS = {
    'fuel_cell': (
        ('/site1/fuel_cell/command', FuelCellCommand),
        ('/site1/fuel_cell/state', FuelCellState),
        fuel_cell_state,
        lambda cmd: cmd.power_setpoint + cmd.seq,
    ),
    'battery': (
        ('/site1/battery/command', BatteryCommand),
        ('/site1/battery/state', BatteryState),
        battery_state,
        lambda cmd: cmd.power_setpoint + cmd.seq,
    ),
    'motor': (
        ('/site2/motor/command', MotorCommand),
        ('/site2/motor/measurement', MotorMeasurement),
        motor_measurement,
        lambda cmd: 1000.0 + cmd.seq,
    ),
    'road_load': (
        ('/site2/road_load/command', RoadLoadCommand),
        ('/site2/road_load/measurement', TwistStamped),
        road_load_measurement,
        lambda cmd: 1.0 + 0.1 * cmd.seq,
    ),
}
#: The in-range value of the stale measurement, where 777 is not (default 777).
STALE_VALUES = {'road_load': 55.5}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--component', choices=sorted(COMPONENTS), default='fuel_cell')
    parser.add_argument('--out', required=True)
    for name in ('nan-at', 'range-at', 'stale-at', 'incomplete-at', 'silent-from'):
        parser.add_argument(f'--{name}', type=int, default=-1)
    args = parser.parse_args()
    (command_topic, command_type), (topic, state_type), build, valid = COMPONENTS[args.component]
    rclpy.init()
    node = Node('fake_rig')
    out = open(args.out, 'w', buffering=1)
    pub = node.create_publisher(state_type, topic, PROFILE)

    def on_command(cmd) -> None:
        seq = cmd.seq
        if 0 <= args.silent_from <= seq:
            return
        stamp_ns = cmd.header.stamp.sec * NS + cmd.header.stamp.nanosec
        power, kind = valid(cmd), 'valid'
        if seq == args.nan_at:
            power, kind = math.nan, 'nan'
        elif seq == args.range_at:
            power, kind = 5.0e7, 'out_of_range'
        elif seq == args.stale_at:
            power, kind = STALE_VALUES.get(args.component, 777.0), 'stale'
            stamp_ns -= NS
        elif seq == args.incomplete_at:
            kind = 'incomplete'
        msg = build(cmd, power, kind == 'incomplete')
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS)
        pub.publish(msg)
        record = {'seq': seq, 'stamp_ns': stamp_ns, 'power': power, 'kind': kind}
        out.write(json.dumps(record) + '\n')

    node.create_subscription(command_type, command_topic, on_command, PROFILE)
    spin(node, out)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

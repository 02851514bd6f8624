# SPDX-License-Identifier: Apache-2.0
"""Deterministic sample messages and a two-process DDS round trip for fcev_msgs.

Used by ``test_interfaces.py``:

* ``python roundtrip.py echo`` subscribes to ``/roundtrip/in/<Type>`` for every
  fcev_msgs message type and republishes each message unchanged on
  ``/roundtrip/out/<Type>``; it serves ``/roundtrip/analyze`` (fcev_msgs/srv/Analyze)
  by echoing the request's directory into the response. It runs until SIGINT.
"""

from __future__ import annotations

import importlib
import sys

from rosidl_parser.definition import (
    AbstractNestedType,
    BasicType,
    BoundedString,
    NamespacedType,
    UnboundedString,
)

MESSAGE_TYPES = (
    'Site1Coupling',
    'Site2Coupling',
    'FuelCellState',
    'FuelCellCommand',
    'BatteryPower',
    'BatteryCommand',
    'DriverState',
    'MotorState',
    'MotorCommand',
    'MotorMeasurement',
    'RoadLoadCommand',
    'VehicleState',
    'LinkStatistics',
    'ObserverStatus',
    'StepDone',
    'IndicatorRow',
    'EnergyRow',
    'AnalysisSummary',
)


def message_class(namespaced: str):
    """Return the rclpy class of ``pkg/msg/Name`` (or ``pkg/Name``)."""
    parts = namespaced.split('/')
    module = importlib.import_module(f'{parts[0]}.msg')
    return getattr(module, parts[-1])


def _value(slot, counter: list[int]):
    counter[0] += 1
    n = counter[0]
    if isinstance(slot, AbstractNestedType):
        return [_value(slot.value_type, counter) for _ in range(2)]
    if isinstance(slot, (UnboundedString, BoundedString)):
        return f'text-{n}'
    if isinstance(slot, NamespacedType):
        cls = getattr(importlib.import_module('.'.join(slot.namespaces)), slot.name)
        return fill(cls(), counter)
    assert isinstance(slot, BasicType), slot
    kind = slot.typename
    if kind == 'boolean':
        return n % 2 == 1
    if kind in ('float', 'double'):
        return n * 1.25 - 1e3 / n
    if kind.startswith('uint') or kind in ('octet', 'char'):
        return n * 7 + 3
    return -n * 5


def fill(msg, counter: list[int] | None = None):
    """Fill every field of ``msg`` with distinct deterministic values; return it."""
    counter = [0] if counter is None else counter
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES):
        setattr(msg, name, _value(slot, counter))
    return msg


def to_dict(msg):
    """Plain nested dict/list form of a ROS message, for comparisons."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)):
        return [to_dict(item) for item in msg]
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    return msg


def sample(type_name: str):
    """The deterministic sample of ``fcev_msgs/msg/<type_name>``."""
    return fill(message_class(f'fcev_msgs/msg/{type_name}')())


def echo() -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    from fcev_msgs.srv import Analyze

    qos = QoSProfile(
        depth=10,
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )
    rclpy.init()
    try:
        node = Node('roundtrip_echo')
        keep = []
        for name in MESSAGE_TYPES:
            cls = message_class(f'fcev_msgs/msg/{name}')
            pub = node.create_publisher(cls, f'/roundtrip/out/{name}', qos)
            keep.append(
                node.create_subscription(
                    cls, f'/roundtrip/in/{name}', lambda msg, pub=pub: pub.publish(msg), qos
                )
            )

        def analyze(request, response):
            response.success = True
            response.message = f'echo: {request.directory}'
            response.report = request.directory + '/report/index.html'
            return response

        node.create_service(Analyze, '/roundtrip/analyze', analyze)
        print('ready', flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    if sys.argv[1:] != ['echo']:
        raise SystemExit('usage: roundtrip.py echo')
    raise SystemExit(echo())

# SPDX-License-Identifier: Apache-2.0
"""Container: several FCEV nodes in one process, as an rclcpp component container.

    container NAME=PACKAGE/EXECUTABLE... [--ros-args [-r FROM:=TO]... [--params-file FILE]...]

Each ``NAME=PACKAGE/EXECUTABLE`` builds the node class of that executable
(:data:`COMPOSABLE`) named ``NAME``; all of them are spun by one executor
(:func:`fcev_common.entry.run_nodes`). The ROS arguments are the process's and apply to
every node: a namespace, a ``/clock`` remap, and parameter files, whose sections are
keyed by node name, so each node takes its own. The nodes keep their topics, QoS and
step reports; messages between them still go through DDS, delivered inside the
process's participant instead of across processes, which is most of what a lock-step
graph of one process per node spends per step (docs/performance.md, "Composed stepping
nodes"). A lock-step ``fcev run`` runs its stepping nodes in one container
(:data:`fcev_bringup.graph.COMPOSED`; docs/design.md, "Processes").
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from typing import NamedTuple

from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from fcev_common.entry import run_nodes
from fcev_common.parameters import ConfigError

__all__ = ['COMPOSABLE', 'NodeSpec', 'main', 'parse_specs']

#: (package, executable) -> ``module:class`` of the node it runs; the class takes rclpy
#: ``Node`` keyword arguments.
COMPOSABLE = {
    ('fcev_site1', 'site1'): 'fcev_site1.site1_node:Site1Node',
    ('fcev_site2', 'site2'): 'fcev_site2.site2_node:Site2Node',
    ('fcev_observer', 'delay_relay'): 'fcev_observer.relay_node:DelayRelayNode',
    ('fcev_observer', 'observer'): 'fcev_observer.observer_node:ObserverNode',
}
_USAGE = 'NAME=PACKAGE/EXECUTABLE'


class NodeSpec(NamedTuple):
    """One node of the container."""

    name: str
    package: str
    executable: str


def parse_specs(args: Sequence[str]) -> list[NodeSpec]:
    """The node specs of the container's (non-ROS) arguments.

    Raises
    ------
    ConfigError
        An argument that is not ``NAME=PACKAGE/EXECUTABLE`` with a composable
        executable, a name given twice, or no node at all.
    """
    allowed = ', '.join(f'{p}/{e}' for p, e in COMPOSABLE)
    specs: list[NodeSpec] = []
    for arg in args:
        name, sep, target = arg.partition('=')
        package, slash, exe = target.partition('/')
        if not (sep and slash and name.isidentifier() and package and exe):
            raise ConfigError(f'argument {arg!r}: must be {_USAGE}')
        if (package, exe) not in COMPOSABLE:
            raise ConfigError(f'argument {arg!r}: {package}/{exe} is not one of {allowed}')
        if name in {s.name for s in specs}:
            raise ConfigError(f'argument {arg!r}: node name {name} is given twice')
        specs.append(NodeSpec(name, package, exe))
    if not specs:
        raise ConfigError(f'no node given: arguments {_USAGE}... ({allowed})')
    return specs


def _build(spec: NodeSpec) -> Node:
    module, _, cls = COMPOSABLE[spec.package, spec.executable].partition(':')
    node_type = getattr(importlib.import_module(module), cls)
    return node_type(cli_args=['--ros-args', '-r', f'__node:={spec.name}'])


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    plain = remove_ros_args(args)[1:]
    summary = '\n\n'.join(__doc__.split('\n\n')[:2])
    if any(a in ('-h', '--help') for a in plain):
        return run_nodes('container', summary, (), list, args)
    try:
        specs = parse_specs(plain)
    except ConfigError as err:
        print(f'container: {err}', file=sys.stderr)
        return 2
    return run_nodes('container', summary, (), lambda: [_build(s) for s in specs], args)


if __name__ == '__main__':
    raise SystemExit(main())

# SPDX-License-Identifier: Apache-2.0
"""Entry point of every node executable: ``--help``, clean start-up errors, clean exit.

Managed nodes (:class:`fcev_common.managed.ManagedNode`) configure and activate
themselves here when their ``autostart`` parameter is set; a failed transition is a
start-up error like any other. The executor is rclpy's C++ ``EventsExecutor`` unless the
environment variable ``FCEV_EXECUTOR`` says ``single`` (rclpy's ``SingleThreadedExecutor``;
:data:`EXECUTORS`), or a node has a callback that takes the message info (its
``needs_message_info`` is true), which only the ``SingleThreadedExecutor`` passes.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from fcev_common.managed import ManagedNode
from fcev_common.parameters import ConfigError, Param, describe

__all__ = [
    'DEFAULT_EXECUTOR',
    'EXECUTORS',
    'EXECUTOR_ENV',
    'executor_class',
    'make_executor',
    'run_node',
    'run_nodes',
]

#: Environment variable naming the executor that spins the process's nodes.
EXECUTOR_ENV = 'FCEV_EXECUTOR'
#: Its values: rclpy's C++ ``EventsExecutor`` (callbacks dispatched from the middleware's
#: events: a lock-step graph's CPU per step about halves, and so does a paced graph's,
#: whose relayed samples reach their callbacks with a third of the timing error;
#: docs/performance.md), or rclpy's ``SingleThreadedExecutor`` (rebuilds the wait set in
#: Python for every callback).
EXECUTORS = {'single': SingleThreadedExecutor, 'events': EventsExecutor}
#: The executor without ``FCEV_EXECUTOR``.
DEFAULT_EXECUTOR = 'events'


def executor_class(name: str) -> type:
    """The executor class called ``name`` in :data:`EXECUTORS`."""
    if name not in EXECUTORS:
        raise ConfigError(
            f'environment variable {EXECUTOR_ENV} = {name!r}: must be one of {sorted(EXECUTORS)}'
        )
    return EXECUTORS[name]


def make_executor(name: str):
    """The executor called ``name`` in :data:`EXECUTORS` (after ``rclpy.init``)."""
    return executor_class(name)()


def run_nodes(
    executable: str,
    summary: str,
    params: Sequence[Param],
    factory: Callable[[], Sequence[Node]],
    argv: Sequence[str] | None = None,
) -> int:
    """Run the nodes that ``factory`` creates until shutdown; return the exit code.

    ``--help`` prints the usage and the parameters. A :class:`ConfigError` (or a
    ``ValueError`` from a model's parameter check) at start-up prints one line naming
    the parameter and stops with exit code 2; so does a managed node whose autostart
    fails (:meth:`~fcev_common.managed.ManagedNode.autostart`). The process ends when
    every node is a managed node that went through the shutdown transition. Nodes with
    a ``close()`` method get it called on every way out (SIGINT/Ctrl-C, SIGTERM, a node
    shutting the context down, a shutdown transition, errors).
    """
    args = list(sys.argv if argv is None else argv)
    plain = remove_ros_args(args)
    if any(a in ('-h', '--help') for a in plain[1:]):
        print(
            f'usage: {executable} [--ros-args [-p NAME:=VALUE]... [--params-file FILE]'
            f' [-r FROM:=TO]...]\n\n{summary}\n\nparameters:\n{describe(params)}'
        )
        return 0
    stop: list[int] = []

    def request_stop(signum: int, frame: object) -> None:
        stop.append(signum)

    # Own handlers: a signal only sets a flag that the spin loop checks between callbacks,
    # so it never interrupts rclpy inside a callback or while it builds a wait set.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    nodes: list[Node] = []
    try:
        try:
            name = os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR)
            executor_class(name)  # a bad name is refused before the nodes are built
            nodes = list(factory())
            if any(getattr(node, 'needs_message_info', False) for node in nodes):
                name = 'single'  # the events executor cannot pass a message's info
            executor = make_executor(name)
            for node in nodes:
                if isinstance(node, ManagedNode):
                    node.autostart()
        except (ConfigError, ValueError) as err:
            print(f'{executable}: {err}', file=sys.stderr)
            return 2
        # Everything built so far lives as long as the process: keep it out of the
        # garbage collector's full passes, which would otherwise pause a real-time node
        # for tens of milliseconds.
        gc.collect()
        gc.freeze()
        for node in nodes:
            executor.add_node(node)
        managed = [node for node in nodes if isinstance(node, ManagedNode)]
        all_managed = len(managed) == len(nodes) > 0
        while not stop and rclpy.ok() and not (all_managed and all(n.finalized for n in managed)):
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def run_node(
    executable: str,
    doc: str,
    params: Sequence[Param],
    node_type: Callable[[], Node],
    argv: Sequence[str] | None = None,
) -> int:
    """:func:`run_nodes` for a process of one node of ``node_type``; its ``--help`` summary
    is the first paragraph of ``doc`` (the node module's docstring)."""
    return run_nodes(executable, doc.split('\n\n')[0], params, lambda: [node_type()], argv)

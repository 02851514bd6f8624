# SPDX-License-Identifier: Apache-2.0
"""An rclpy context of the tests' own: nodes, a feeder that publishes, a spinning executor.

``coupling_samples.py`` (samples for the coupling receiver's tests) is loaded here, once,
by path (``--import-mode=importlib``: this directory is not on ``sys.path``) and
registered as the module ``coupling_samples``, which the tests import.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from fcev_common import qos
from fcev_common.lockstep import ns_to_time

if 'coupling_samples' not in sys.modules:
    _spec = importlib.util.spec_from_file_location(
        'coupling_samples', Path(__file__).with_name('coupling_samples.py')
    )
    sys.modules['coupling_samples'] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules['coupling_samples'])


class Graph:
    """Nodes in one context on a DDS domain of their own, spun by one executor."""

    def __init__(self, domain_id: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.nodes: list[Node] = []
        self.feeder = self.node('feeder')
        self._clock_pub = self.feeder.create_publisher(Clock, '/clock', qos.STEP)
        self._publishers: dict[str, object] = {}

    def node(self, name: str, *, sim_time: bool = False) -> Node:
        """A node of this graph; ``sim_time`` makes its clock follow ``/clock``."""
        overrides = [Parameter('use_sim_time', value=True)] if sim_time else []
        node = Node(name, context=self.ctx, parameter_overrides=overrides)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def publish(self, topic: str, msg: object, profile=qos.COUPLING) -> None:
        """Publish ``msg`` on ``topic`` from the feeder node."""
        if topic not in self._publishers:
            self._publishers[topic] = self.feeder.create_publisher(type(msg), topic, profile)
        self._publishers[topic].publish(msg)

    def clock(self, t_ns: int, *, wait_for: Node | None = None) -> None:
        """Publish simulated time ``t_ns``; optionally spin until ``wait_for``'s clock shows it."""
        self._clock_pub.publish(Clock(clock=ns_to_time(t_ns)))
        if wait_for is not None:
            self.spin_until(
                lambda: wait_for.get_clock().now().nanoseconds == t_ns,
                what=f'{wait_for.get_name()} clock at {t_ns} ns',
            )

    def spin_until(
        self, cond: Callable[[], bool], *, timeout_s: float = 10.0, what: str = 'condition'
    ) -> None:
        """Spin until ``cond()`` holds; fail the test after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                pytest.fail(f'{what} not reached within {timeout_s:g} s')
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time (to show that nothing more happens)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def graph(ros_env_factory, tmp_path):
    """A fresh :class:`Graph` on a DDS domain of its own (root conftest's isolation)."""
    domain_id = int(ros_env_factory(tmp_path / 'ros_log')['ROS_DOMAIN_ID'])
    g = Graph(domain_id)
    try:
        yield g
    finally:
        g.close()

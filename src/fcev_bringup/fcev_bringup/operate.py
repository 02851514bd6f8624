# SPDX-License-Identifier: Apache-2.0
"""Operate a running graph: lifecycle transitions and e-stops (``fcev lifecycle``, ``fcev estop``).

The managed nodes of a site (:mod:`fcev_common.managed`) are driven through their
``lifecycle_msgs`` services: ``<node>/get_state`` (GetState) and ``<node>/change_state``
(ChangeState, by transition label). The nodes of a site are its site node, which must
be running, and those of its observer and recorder that are running
(:data:`SITE_NODES`); ``both`` adds the shared ``delay_relay`` and ``recorder`` of a
one-host graph. Nodes are brought up from the recorders to the sites (so that the
recorder writes before the sites step) and taken down in the opposite order.

A transition that a node refuses fails with the node's own error message, read from
``/rosout`` (e.g. the parameter and its range for a failed configure). A node that is
not there, or has no lifecycle services, is an error naming it before anything changes.

The e-stop services of a site node (``<site>/estop/engage``, ``<site>/estop/reset``,
std_srvs/Trigger; :mod:`fcev_common.site_safety`) are called by :func:`call_estop`,
optionally at a given UNIX time (the two-host harness uses this to engage at a known
instant).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import rclpy
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_srvs.srv import Trigger

from fcev_common.contract import ESTOP_SERVICES, LIFECYCLE_TRANSITIONS, SITES

from .errors import FcevBringupError

__all__ = [
    'ACTIONS',
    'SITE_NODES',
    'Operator',
    'OperateError',
    'Outcome',
    'call_estop',
    'lifecycle',
    'select_nodes',
]

#: Lifecycle transitions, and ``state`` (report only).
ACTIONS = (*LIFECYCLE_TRANSITIONS, 'state')
#: States a transition starts from, and the state it leads to.
_FROM = {
    'configure': ('unconfigured',),
    'activate': ('inactive',),
    'deactivate': ('active',),
    'cleanup': ('inactive',),
    'shutdown': ('unconfigured', 'inactive', 'active'),
}
_GOAL = {
    'configure': 'inactive',
    'activate': 'active',
    'deactivate': 'inactive',
    'cleanup': 'unconfigured',
    'shutdown': 'finalized',
}
#: site -> (the site node, which must run; its other managed nodes, taken where running)
SITE_NODES: dict[str, tuple[str, tuple[str, ...]]] = {
    site: (site, (f'observer_{site}', f'recorder_{site}')) for site in SITES
}
#: Managed nodes shared by both sites on one host.
SHARED_NODES = ('delay_relay', 'recorder')
#: Bring-up order by name prefix: recorders, the relay, observers, sites.
_RANK = (('recorder', 0), ('delay_relay', 1), ('observer', 2))


class OperateError(FcevBringupError):
    """A node is not there, is not managed, or does not answer in time."""


@dataclass(frozen=True)
class Outcome:
    """What one node did.

    Attributes
    ----------
    node : str
        Fully qualified node name.
    before, after : str
        Lifecycle state before and after.
    ok : bool
        The transition succeeded (or was not needed).
    message : str
        ``done in 1.23 s``, ``already active``, or the node's error.
    """

    node: str
    before: str
    after: str
    ok: bool
    message: str

    def line(self) -> str:
        arrow = self.before if self.before == self.after else f'{self.before} -> {self.after}'
        return f'{self.node}: {arrow} ({self.message})'


def _rank(name: str) -> int:
    return next((r for prefix, r in _RANK if name.startswith(prefix)), 3)


def _qualified(namespace: str, name: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'


def _required(site: str, explicit: Sequence[str], namespace: str) -> list[str]:
    """The nodes that must be running: those named, else the site nodes."""
    if explicit:
        return [n if n.startswith('/') else _qualified(namespace, n) for n in explicit]
    return [_qualified(namespace, SITE_NODES[s][0]) for s in (SITES if site == 'both' else (site,))]


def select_nodes(
    site: str, explicit: Sequence[str], running: set[str], namespace: str = '/'
) -> list[str]:
    """Fully qualified names of the nodes to drive, in bring-up order.

    Parameters
    ----------
    site : str
        ``site1``, ``site2`` or ``both``.
    explicit : sequence of str
        Node names given with ``--node``: exactly these, each must be running.
    running : set of str
        Fully qualified names of the nodes discovered.
    namespace : str
        Namespace of the platform (``/`` or ``/a``).

    Raises
    ------
    OperateError
        A required node is not running.
    """
    required = _required(site, explicit, namespace)
    if explicit:
        wanted = required
    else:
        sites = SITES if site == 'both' else (site,)
        optional = [_qualified(namespace, n) for s in sites for n in SITE_NODES[s][1]]
        if site == 'both':
            optional += [_qualified(namespace, n) for n in SHARED_NODES]
        wanted = required + [n for n in optional if n in running]
    missing = [n for n in required if n not in running]
    if missing:
        seen = ', '.join(sorted(running)) or 'none'
        raise OperateError(
            f'node {", ".join(missing)} is not running (nodes seen: {seen}); '
            'start it, or name the nodes to drive with --node'
        )
    return sorted(wanted, key=lambda n: _rank(n.rsplit('/', 1)[-1]))


class Operator:
    """A short-lived ROS node that calls the lifecycle and e-stop services.

    Parameters
    ----------
    timeout_s : float
        Time to wait for discovery, a service and each answer [s].
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = Node(f'fcev_operate_{id(self) % 100000}', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._logs: list[Log] = []
        rosout = QoSProfile(
            depth=1000,
            reliability=QoSReliabilityPolicy.RELIABLE,
            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.node.create_subscription(Log, '/rosout', self._logs.append, rosout)

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def spin_until(self, done, timeout_s: float | None = None) -> bool:
        """Spin until ``done()`` holds or the timeout passes; return ``done()``."""
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while not done() and time.monotonic() < deadline:
            self._executor.spin_once(timeout_sec=0.05)
        return bool(done())

    def running(self, wanted: Sequence[str] = ()) -> set[str]:
        """Fully qualified names of the nodes discovered (waits for ``wanted``)."""

        def names() -> set[str]:
            return {_qualified(ns, n) for n, ns in self.node.get_node_names_and_namespaces()}

        self.spin_until(lambda: set(wanted) <= names())
        return names()

    def _call(self, srv_type, name: str, request, what: str):
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=self.timeout_s):
                raise OperateError(
                    f'{what}: no service {name} within {self.timeout_s:g} s '
                    '(is the node running, and a managed FCEV node?)'
                )
            future = client.call_async(request)
            if not self.spin_until(future.done):
                raise OperateError(f'{what}: {name} did not answer within {self.timeout_s:g} s')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def state(self, node: str) -> str:
        """Lifecycle state label of ``node``."""
        return self._call(
            GetState, f'{node}/get_state', GetState.Request(), node
        ).current_state.label

    def _errors(self, node: str, since_ns: int) -> list[str]:
        logger = node.lstrip('/').replace('/', '.')
        return [
            m.msg
            for m in self._logs
            if m.name == logger
            and m.level >= Log.ERROR
            and m.stamp.sec * 1_000_000_000 + m.stamp.nanosec >= since_ns
        ]

    def transition(self, node: str, action: str) -> Outcome:
        """Run lifecycle transition ``action`` on ``node`` (``state``: report only)."""
        before = self.state(node)
        if action == 'state':
            return Outcome(node, before, before, True, 'state')
        if before == _GOAL[action] and action != 'shutdown' or before == 'finalized':
            return Outcome(node, before, before, True, f'already {before}')
        if before not in _FROM[action]:
            need = ' or '.join(_FROM[action])
            return Outcome(
                node, before, before, False, f'{action} needs the node {need}, it is {before}'
            )
        since = time.time_ns() - 50_000_000
        start = time.monotonic()
        request = ChangeState.Request()
        request.transition.label = action
        answer = self._call(ChangeState, f'{node}/change_state', request, node)
        took = time.monotonic() - start
        if answer.success:  # (a finalized node may end its process: no state to ask)
            return Outcome(node, before, _GOAL[action], True, f'{action} done in {took:.2f} s')
        after = self.state(node)
        # the node logs why before it answers; /rosout may arrive later (a loaded machine)
        self.spin_until(lambda: self._errors(node, since))
        why = '; '.join(self._errors(node, since))  # the node's 'configure failed: ...'
        return Outcome(node, before, after, False, why or f"{action} failed: see the node's log")

    def trigger(self, service: str, at_s: float | None = None) -> tuple[bool, str, float, float]:
        """Call a std_srvs/Trigger ``service`` (at UNIX time ``at_s``, if given).

        Returns ``(success, message, called_at_s, answered_at_s)`` (UNIX times).
        """
        client = self.node.create_client(Trigger, service)
        try:
            wait = self.timeout_s if at_s is None else max(self.timeout_s, at_s - time.time())
            if not client.wait_for_service(timeout_sec=wait):
                raise OperateError(
                    f'no service {service} within {wait:g} s (is the site node running?)'
                )
            if at_s is not None:
                time.sleep(max(0.0, at_s - time.time()))
            called = time.time()
            future = client.call_async(Trigger.Request())
            if not self.spin_until(future.done):
                raise OperateError(f'{service} did not answer within {self.timeout_s:g} s')
            answered = time.time()
            result = future.result()
            return result.success, result.message, called, answered
        finally:
            self.node.destroy_client(client)


def lifecycle(
    action: str, site: str, nodes: Sequence[str] = (), namespace: str = '/', timeout_s: float = 30.0
) -> list[Outcome]:
    """Run ``action`` on the managed nodes of ``site`` (see the module documentation).

    Raises
    ------
    OperateError
        A node is missing or does not answer; nothing is changed when a node is missing.
    """
    if action not in ACTIONS:
        raise OperateError(f'action {action!r}: must be one of {", ".join(ACTIONS)}')
    with Operator(timeout_s) as op:
        running = op.running(_required(site, nodes, namespace))
        chosen = select_nodes(site, nodes, running, namespace)
        for node in chosen:  # every node answers (is managed) before any of them changes
            op.state(node)
        order = chosen if action in ('configure', 'activate', 'state') else chosen[::-1]
        outcomes = []
        for node in order:
            outcome = op.transition(node, action)
            outcomes.append(outcome)
            if not outcome.ok:
                break
        return outcomes


def call_estop(
    action: str, site: str, namespace: str = '/', at_s: float | None = None, timeout_s: float = 30.0
) -> tuple[bool, str, float, float]:
    """Engage or reset the e-stop of ``site``; ``(success, message, called, answered)``."""
    if action not in ESTOP_SERVICES:
        raise OperateError(f'e-stop action {action!r}: must be one of {", ".join(ESTOP_SERVICES)}')
    service = _qualified(namespace, site) + ESTOP_SERVICES[action].removeprefix('~')
    with Operator(timeout_s) as op:
        return op.trigger(service, at_s)

# SPDX-License-Identifier: Apache-2.0
"""Stepping protocol shared by every node that steps the co-simulation.

A :class:`Stepper` drives a node's ``step(k, t_ns)`` callback and, in lock-step mode,
makes the result independent of machine load (the non-real-time mode of the
Distributed Co-Simulation Protocol):

* The ``clock`` node publishes simulated time on ``/clock`` as a horizon: a node runs
  every step up to it, in order, each once its inputs are complete. The clock extends it
  as the stepping nodes report their steps on their step topics (one step at a time by
  default: ``t_k`` once every node has reported ``k - 1``; up to its ``lookahead_steps``
  ahead of the slowest node otherwise), and begins with ``t_0``.
* Each report (``fcev_msgs/StepDone`` on ``/fcev/step_done/<node>``, inside the nodes'
  namespace: ``/<ns>/fcev/step_done/<node>``, :func:`step_topic`) carries, per output
  topic of the node, how many messages it has published so far. A subscriber therefore
  knows exactly which messages belong to a step: before a node runs step ``k`` it waits
  until every input has received the count its upstream node reported for step
  ``k - lag`` (``lag`` 1 for the other site's data, which is used one step later; 0
  within a step, e.g. a relay forwarding what a site published in the same step), and
  consumes exactly those.

In paced mode (simulated time driven by a real-time clock, or the wall clock on real
rigs) no step waits: step ``k`` is due at ``t_k = t_0 + k dt`` on the node clock, and
every input releases whatever has arrived. ``t_0`` is a common start time that both
sites are given (``start_time_ns``; on two hosts their clocks are synchronised), or the
time the node became ready. A timer anchored at ``t_0`` wakes the node once per period;
the steps due by then run, so a late wake-up (machine load) is caught up in a burst
instead of silently stretching time, and counted as an overrun.

Node names that parameters give (upstream nodes, stepping nodes) are relative to the
node's namespace unless they start with ``/`` (:func:`node_name`), so a graph started
under a namespace keeps its protocol to itself; ``/clock`` is remapped per graph (see
:mod:`fcev_common.contract`).

Time inside is integer nanoseconds; the step period is a parameter of the node.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from fcev_common import qos
from fcev_common.contract import CLOCK_TOPIC
from fcev_msgs.msg import StepDone

__all__ = [
    'STEP_TOPIC',
    'StepInput',
    'Stepper',
    'announce_ready',
    'is_step_topic',
    'node_name',
    'ns_to_time',
    'step_topic',
    'time_to_ns',
]

STEP_TOPIC = '/fcev/step_done'
#: Paced mode on the wall clock: the start timer fires this early, then sleeps to t_0.
_ANCHOR_LEAD_NS = 20_000_000


def step_topic(node: str) -> str:
    """Topic on which the node named ``node`` (fully qualified) reports its steps:
    ``/site1`` -> ``/fcev/step_done/site1``, ``/a/site1`` -> ``/a/fcev/step_done/site1``."""
    namespace, _, name = node.rpartition('/')
    return f'{namespace}{STEP_TOPIC}/{name}'


def is_step_topic(topic: str) -> bool:
    """Whether the fully qualified ``topic`` is a step topic (of any namespace)."""
    return f'{STEP_TOPIC}/' in topic


def node_name(node: Node, name: str) -> str:
    """Fully qualified name of the node called ``name`` as seen from ``node``: a name
    without a leading ``/`` is in ``node``'s namespace (``site1`` -> ``/a/site1``)."""
    if name.startswith('/'):
        return name
    return f'{node.get_namespace().rstrip("/")}/{name}'


def announce_ready(node: Node, publisher=None) -> Any:
    """Report ``node`` ready for step 0 on its step topic; return the publisher used.

    The clock starts simulated time, in either mode, once every stepping node has said
    so: a node that joins late would miss the first steps (and the recorder their
    messages). Nodes without a :class:`Stepper` (the paced relay and recorder) call this.
    """
    name = node.get_fully_qualified_name()
    if publisher is None:
        publisher = node.create_publisher(StepDone, step_topic(name), qos.STEP)
    publisher.publish(StepDone(node=name, step=StepDone.READY))
    return publisher


def ns_to_time(t_ns: int) -> Time:
    """``builtin_interfaces/Time`` of an integer-nanosecond time."""
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def time_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@dataclass
class StepInput:
    """Messages of one input topic, released to the node step by step."""

    topic: str
    upstreams: tuple[str, ...]
    lag: int
    pending: deque = field(default_factory=deque)
    received: int = 0
    released: int = 0

    def push(self, msg: Any) -> None:
        self.pending.append(msg)
        self.received += 1

    def release(self, count: int | None) -> list:
        """Pop the messages up to total ``count`` (all when ``None``)."""
        n = len(self.pending) if count is None else count - self.released
        out = [self.pending.popleft() for _ in range(n)]
        self.released += n
        return out


class Stepper:
    """Runs ``step(k, t_ns, inputs)`` for a node in lock-step or paced mode.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that steps.
    step_period_ns : int
        Step period [ns].
    lockstep : bool
        Wait for the clock and the upstream reports (True) or step on a timer of the
        node clock (False).
    step : callable
        ``step(k, t_ns, released)`` with ``released`` a dict topic -> list of the
        messages that belong to this step, in arrival order.
    start_time_ns : int, optional
        Paced mode: time of step 0 on the node clock [ns]; ``None`` starts when the
        node is ready. A start time in the past is refused at :meth:`ready`.
    report_period_steps : int
        Lock-step: report step ``k`` only when ``k + 1`` is a multiple of it or ``k`` is
        the last step due (the clock's horizon); 1 reports every step. Only for a node
        whose reports no other node takes as a step input (the recorder, whose reports
        only move the clock's horizon).

    Attributes
    ----------
    overruns : int
        Paced mode: steps that ran more than one period after they were due.
    max_lateness_ns : int
        Paced mode: largest ``now - t_k`` when step ``k`` ran [ns].
    """

    def __init__(
        self,
        node: Node,
        *,
        step_period_ns: int,
        lockstep: bool,
        step: Callable[[int, int, dict[str, list]], None],
        start_time_ns: int | None = None,
        report_period_steps: int = 1,
    ) -> None:
        if report_period_steps < 1:
            raise ValueError(f'report_period_steps = {report_period_steps}: must be >= 1')
        self._node = node
        self._report_period = int(report_period_steps)
        self._dt_ns = int(step_period_ns)
        self._lockstep = lockstep
        self._step = step
        self._inputs: dict[str, StepInput] = {}
        self._resolved: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._reports: dict[str, dict[int, dict[str, int]]] = {}
        self._pending_steps: deque[tuple[int, int]] = deque()
        self._next_k = 0
        self._t0_ns: int | None = None
        self._start_ns = None if start_time_ns is None else int(start_time_ns)
        self._timer = None
        self.overruns = 0
        self.max_lateness_ns = 0
        self.name = node.get_fully_qualified_name()
        self._done_pub = node.create_publisher(StepDone, step_topic(self.name), qos.STEP)
        if lockstep:
            node.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, qos.STEP)

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    @property
    def step_period_ns(self) -> int:
        """Step period [ns]."""
        return self._dt_ns

    @property
    def start_time_ns(self) -> int | None:
        """Time of step 0 on the node clock [ns] (``None`` before it is known)."""
        return self._t0_ns

    @property
    def next_step(self) -> int:
        """Index of the next step to run."""
        return self._next_k

    def add_input(self, topic: str, upstream: str | tuple[str, ...], lag: int) -> StepInput:
        """Register an input published by node(s) ``upstream``.

        What the upstream nodes published in their step ``j`` is released to this
        node's step ``j + lag``.
        """
        upstreams = tuple(
            node_name(self._node, name)
            for name in ((upstream,) if isinstance(upstream, str) else upstream)
        )
        item = StepInput(topic, upstreams, lag)
        self._inputs[topic] = item
        # Reports name topics as published, i.e. after remapping on both sides.
        self._resolved[topic] = self._node.resolve_topic_name(topic)
        for name in upstreams:
            if name not in self._reports:
                self._reports[name] = {}
                if self._lockstep:
                    self._node.create_subscription(
                        StepDone, step_topic(name), self._on_report, qos.STEP
                    )
        return item

    def counted(self, publisher) -> Callable[[Any], None]:
        """Return ``publish(msg)`` for ``publisher`` that counts messages for the reports."""
        name = publisher.topic_name
        self._counts[name] = 0

        def publish(msg: Any) -> None:
            publisher.publish(msg)
            self._counts[name] += 1

        return publish

    def ready(self) -> None:
        """Tell the clock that this node is ready for step 0 (paced: start the timer).

        Raises
        ------
        ValueError
            Paced mode: the start time has passed already.
        """
        announce_ready(self._node, self._done_pub)
        if self._lockstep:
            return
        now = self._node.get_clock().now().nanoseconds
        if self._start_ns is None and not self._wall_clock():
            # Paced simulated time: step 0 is the clock's first tick, which comes once
            # every node is ready; stepping at construction would run it before the
            # others (and the recorder) are there.
            self._node.create_subscription(Clock, CLOCK_TOPIC, self._on_first_clock, qos.STEP)
        elif self._start_ns is None:
            self._start(now)
        elif self._start_ns < now:
            raise ValueError(
                f'parameter start_time_s = {self._start_ns * 1e-9:.3f}: the start '
                f'time has passed ({(now - self._start_ns) * 1e-9:.3f} s ago); '
                'give a time in the future on the node clock, or 0'
            )
        else:
            # One-shot wake-up just before t_0; the periodic timer created at t_0 is
            # anchored there (rcl timers keep their phase), so every step is due on time.
            lead = _ANCHOR_LEAD_NS if self._wall_clock() else 0
            self._timer = self._node.create_timer(
                max(self._start_ns - now - lead, 1000) * 1e-9, lambda: self._start(self._start_ns)
            )

    def receive(self, topic: str, msg: Any) -> None:
        """Feed a message of input ``topic``; steps that were waiting for it run."""
        self._inputs[topic].push(msg)
        self._run_ready_steps()

    # -- internals -----------------------------------------------------------
    def _report(self, k: int, t_ns: int) -> None:
        if not self._lockstep:
            return  # only the lock-step clock and subscribers read the reports
        if (k + 1) % self._report_period and self._pending_steps:
            return  # neither on the report period nor the last step due
        msg = StepDone(
            node=self.name, step=k, topics=list(self._counts), counts=list(self._counts.values())
        )
        msg.header.stamp = ns_to_time(t_ns)
        self._done_pub.publish(msg)

    def _on_report(self, msg: StepDone) -> None:
        steps = self._reports.get(msg.node)
        if steps is None or msg.step == StepDone.READY:
            return
        steps[msg.step] = dict(zip(msg.topics, msg.counts))
        self._run_ready_steps()

    def _on_clock(self, msg: Clock) -> None:
        t_ns = time_to_ns(msg.clock)
        if self._t0_ns is None:
            self._t0_ns = t_ns
        # /clock is a horizon (the clock's lookahead_steps): every step up to it is due
        horizon = round((t_ns - self._t0_ns) / self._dt_ns)
        while self._next_k <= horizon:
            k = self._next_k
            self._pending_steps.append((k, self._t0_ns + k * self._dt_ns))
            self._next_k = k + 1
        self._run_ready_steps()

    def _on_first_clock(self, msg: Clock) -> None:
        if self._t0_ns is None:
            self._start(time_to_ns(msg.clock))

    def _wall_clock(self) -> bool:
        return not self._node.get_parameter('use_sim_time').value

    def _start(self, t0_ns: int) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._node.destroy_timer(self._timer)
        if self._wall_clock():
            # the node clock is the system clock here: sleep the executor's wake-up
            # latency away so the timer's phase is t_0 to a fraction of a millisecond
            wait_ns = t0_ns - self._node.get_clock().now().nanoseconds
            if wait_ns > 0:
                time.sleep(wait_ns * 1e-9)
        self._t0_ns = t0_ns
        self._timer = self._node.create_timer(self._dt_ns * 1e-9, self._on_timer)
        self._on_timer()

    def _on_timer(self) -> None:
        now = self._node.get_clock().now().nanoseconds
        due = (now - self._t0_ns) // self._dt_ns
        while self._next_k <= due:
            k = self._next_k
            self._next_k += 1
            t_ns = self._t0_ns + k * self._dt_ns
            late = now - t_ns
            self.max_lateness_ns = max(self.max_lateness_ns, late)
            if late > self._dt_ns:
                self.overruns += 1
            self._pending_steps.append((k, t_ns))
        self._run_ready_steps()

    def _release_counts(self, k: int) -> dict[str, int | None] | None:
        """Per input, the message count that belongs to step k; None while waiting."""
        counts: dict[str, int | None] = {}
        for topic, item in self._inputs.items():
            if not self._lockstep:
                counts[topic] = None
                continue
            j = k - item.lag
            if j < 0:
                counts[topic] = item.released
                continue
            need = 0
            counted = False
            published = self._resolved[topic]
            for name in item.upstreams:
                report = self._reports[name].get(j)
                if report is None:
                    return None
                counted = counted or published in report
                need += report.get(published, 0)
            if not counted:
                # The upstream nodes do not count this topic: release what has arrived.
                counts[topic] = None
                continue
            if item.received < need:
                return None
            counts[topic] = need
        return counts

    def _run_ready_steps(self) -> None:
        while self._pending_steps:
            k, t_ns = self._pending_steps[0]
            counts = self._release_counts(k)
            if counts is None:
                return
            self._pending_steps.popleft()
            released = {topic: self._inputs[topic].release(n) for topic, n in counts.items()}
            self._step(k, t_ns, released)
            self._report(k, t_ns)
            self._forget(k)

    def _forget(self, k: int) -> None:
        for item in self._inputs.values():
            for name in item.upstreams:
                steps = self._reports[name]
                for old in [s for s in steps if s < k - item.lag - 1]:
                    del steps[old]

# SPDX-License-Identifier: Apache-2.0
"""Simulated time for the FCEV graph on one host: ``/clock`` in lock-step or paced mode.

Lock-step (``mode: lockstep``): simulated time advances by one step only when every
stepping node listed in ``stepping_nodes`` has reported the current step on
``/fcev/step_done/<node>`` (the non-real-time mode of the Distributed Co-Simulation Protocol),
so results do not depend on machine load. Paced (``mode: paced``): simulated time
advances by one step every ``step_period_s / real_time_factor`` of wall time. In both
modes ``/clock`` starts ``start_delay_s`` after every stepping node has reported ready, so
no node (and no recorder) misses the first steps.

Progress (simulated time, real-time factor) is logged every ``progress_period_s`` of
wall time and printed as ``progress sim_time_s=<t> rtf=<x>`` lines on stdout for
``fcev run``.
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from fcev_common import qos
from fcev_common.contract import CLOCK_TOPIC
from fcev_common.entry import run_nodes
from fcev_common.lockstep import node_name, ns_to_time, step_topic
from fcev_common.parameters import ConfigError, Param, declare
from fcev_msgs.msg import StepDone

__all__ = ['ClockNode', 'main']

PARAMETERS = (
    Param(
        'mode',
        'lockstep',
        'Time mode: lockstep (wait for every stepping node) or paced '
        '(real time x real_time_factor).',
        choices=('lockstep', 'paced'),
    ),
    Param('step_period_s', 0.01, 'Step period of the simulation [s].', low=1e-4, high=1.0),
    Param(
        'end_time_s',
        1800.0,
        'Simulated time at which the clock stops [s]; 0 runs until shut down.',
        low=0.0,
        high=1e7,
    ),
    Param(
        'real_time_factor',
        1.0,
        'Paced mode: simulated seconds per wall-clock second [-].',
        low=1e-3,
        high=1e3,
    ),
    Param(
        'stepping_nodes',
        ['site1', 'site2'],
        'Names of the nodes that must be ready '
        'before step 0 (both modes) and report every step (lock-step); relative to the '
        'node namespace unless they start with / [-].',
    ),
    Param(
        'lagging_nodes',
        [''],
        'Lock-step: stepping nodes the clock lets lag one step '
        'behind (the recorder: off the critical path) [-].',
    ),
    Param(
        'start_delay_s',
        0.5,
        'Wall time to wait after every stepping node is ready, '
        'so that late subscriptions match [s].',
        low=0.0,
        high=60.0,
    ),
    Param(
        'progress_period_s', 1.0, 'Wall time between progress reports [s].', low=0.05, high=3600.0
    ),
)


class ClockNode(Node):
    """Publishes ``/clock``; stops the process when ``end_time_s`` is reached."""

    def __init__(self) -> None:
        super().__init__('clock')
        p = declare(self, PARAMETERS)
        self._dt_ns = round(p['step_period_s'] * 1e9)
        self._end_ns = round(p['end_time_s'] * 1e9)
        if self._end_ns and self._end_ns % self._dt_ns:
            raise ConfigError(
                f'parameter end_time_s = {p["end_time_s"]}: must be a multiple '
                f'of step_period_s = {p["step_period_s"]}'
            )
        self._mode = p['mode']
        self._steppers = {node_name(self, n) for n in p['stepping_nodes']}
        self._lagging = {node_name(self, n) for n in p['lagging_nodes'] if n}
        if not self._lagging <= self._steppers:
            raise ConfigError(
                f'parameter lagging_nodes = {sorted(self._lagging)}: must be among stepping_nodes'
            )
        self._leading = self._steppers - self._lagging
        if self._mode == 'lockstep' and not self._steppers:
            raise ConfigError('parameter stepping_nodes = []: lockstep needs at least one node')
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, qos.STEP)
        self._k = -1
        self._ready: set[str] = set()
        self._done: dict[int, set[str]] = {}
        self._started_wall_ns: int | None = None
        self._last_progress = (0, 0)
        self.finished = False
        self.create_timer(p['progress_period_s'], self._progress, clock=self._wall)
        # Both modes start once every stepping node is ready (none listed: at once).
        for name in sorted(self._steppers):
            self.create_subscription(StepDone, step_topic(name), self._on_report, qos.STEP)
        self._start_timer = None
        self._start_delay_s = p['start_delay_s']
        self._period_s = p['step_period_s'] / p['real_time_factor']
        if not self._steppers:
            self._start()

    def _publish_next(self) -> None:
        if self.finished:
            return
        t_ns = (self._k + 1) * self._dt_ns
        if self._end_ns and t_ns > self._end_ns:
            self._finish()
            return
        self._k += 1
        if self._started_wall_ns is None:
            self._started_wall_ns = self._wall.now().nanoseconds
        self._pub.publish(ClockMsg(clock=ns_to_time(t_ns)))

    def _on_report(self, msg: StepDone) -> None:
        if msg.node not in self._steppers:
            return
        if msg.step == StepDone.READY:
            self._ready.add(msg.node)
            if self._ready == self._steppers and self._k < 0 and self._start_timer is None:
                self.get_logger().info(f'all {len(self._steppers)} stepping nodes ready')
                self._start_timer = self.create_timer(
                    self._start_delay_s, self._start, clock=self._wall
                )
            return
        if self._mode != 'lockstep':
            return
        self._done.setdefault(msg.step, set()).add(msg.node)
        while self._k >= 0 and self._step_complete(self._k):
            self._done.pop(self._k - 1, None)
            self._publish_next()
            if self.finished:
                return

    def _step_complete(self, k: int) -> bool:
        """Whether t_{k+1} may be published: the leading nodes have finished step k and
        the lagging ones step k - 1 (at the end: step k too)."""
        done = self._done.get(k, set())
        if not self._leading <= done:
            return False
        last = self._end_ns and (k + 1) * self._dt_ns > self._end_ns
        lagging_step = k if last else k - 1
        return lagging_step < 0 or self._lagging <= self._done.get(lagging_step, set())

    def _start(self) -> None:
        if self._start_timer is not None:
            self._start_timer.cancel()
        if self._k >= 0:
            return
        self._publish_next()
        if self._mode == 'paced':
            self.create_timer(self._period_s, self._publish_next, clock=self._wall)

    def _progress(self) -> None:
        if self._started_wall_ns is None:
            return
        wall_ns = self._wall.now().nanoseconds
        sim_ns = max(self._k, 0) * self._dt_ns
        last_wall, last_sim = self._last_progress
        rtf = (sim_ns - last_sim) / (wall_ns - last_wall) if last_wall else float('nan')
        self._last_progress = (wall_ns, sim_ns)
        print(f'progress sim_time_s={sim_ns * 1e-9:.3f} rtf={rtf:.2f}', flush=True)

    def _finish(self) -> None:
        self.finished = True
        wall_s = (self._wall.now().nanoseconds - (self._started_wall_ns or 0)) * 1e-9
        sim_s = self._k * self._dt_ns * 1e-9
        print(
            f'finished sim_time_s={sim_s:.3f} wall_time_s={wall_s:.3f} '
            f'rtf={sim_s / wall_s if wall_s > 0 else float("nan"):.2f}',
            flush=True,
        )
        self.get_logger().info(f'end time {sim_s:.3f} s reached')
        self.context.try_shutdown()


def main(argv=None) -> int:
    return run_nodes('clock', __doc__.split('\n\n')[0], PARAMETERS, lambda: [ClockNode()], argv)


if __name__ == '__main__':
    raise SystemExit(main())

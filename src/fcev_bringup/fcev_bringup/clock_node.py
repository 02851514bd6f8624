# SPDX-License-Identifier: Apache-2.0
"""Simulated time for the FCEV graph on one host: ``/clock`` in lock-step or paced mode.

Lock-step (``mode: lockstep``): simulated time advances only as the stepping nodes listed
in ``stepping_nodes`` report their steps on ``/fcev/step_done/<node>`` (the non-real-time
mode of the Distributed Co-Simulation Protocol), so results do not depend on machine
load. ``/clock`` is a horizon: the nodes may run up to ``lookahead_steps`` steps ahead of
the last step all of them have reported (1: one step at a time), each step still waiting
for its inputs (:mod:`fcev_common.lockstep`), so the horizon changes when steps run, never
what they compute. Paced (``mode: paced``): simulated time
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
        'lookahead_steps',
        1,
        'Lock-step: steps the stepping nodes may run ahead of the last step all of them '
        'have reported; a new horizon is published every lookahead_steps // 2 steps [-].',
        low=1,
        high=500,
    ),
    Param(
        'horizon_nodes',
        [''],
        'Lock-step: the stepping nodes whose reports move the horizon once all are ready '
        '(empty: all); a node whose every step waits for the reports of all the others, '
        "as the recorder's does, stands for them [-].",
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
        tracked = {node_name(self, n) for n in p['horizon_nodes'] if n} or self._steppers
        if not tracked <= self._steppers:
            raise ConfigError(
                f'parameter horizon_nodes = {sorted(tracked)}: must be among stepping_nodes'
            )
        self._leading = tracked - self._lagging
        self._lagging &= tracked
        if self._mode == 'lockstep' and not self._steppers:
            raise ConfigError('parameter stepping_nodes = []: lockstep needs at least one node')
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, qos.STEP)
        self._k = -1
        self._lookahead = p['lookahead_steps']
        self._last_step = self._end_ns // self._dt_ns if self._end_ns else None
        self._ready: set[str] = set()
        self._done: dict[str, int] = dict.fromkeys(self._steppers, -1)
        self._completed = -1
        self._started_wall_ns: int | None = None
        self._last_progress = (0, 0)
        self.finished = False
        self.create_timer(p['progress_period_s'], self._progress, clock=self._wall)
        # Both modes start once every stepping node is ready (none listed: at once).
        self._report_subs = {
            name: self.create_subscription(StepDone, step_topic(name), self._on_report, qos.STEP)
            for name in sorted(self._steppers)
        }
        self._start_timer = None
        self._start_delay_s = p['start_delay_s']
        self._period_s = p['step_period_s'] / p['real_time_factor']
        if not self._steppers:
            self._start()

    def _publish(self, k: int) -> None:
        """Publish ``t_k``: the horizon up to which the nodes may step."""
        self._k = k
        if self._started_wall_ns is None:
            self._started_wall_ns = self._wall.now().nanoseconds
        self._pub.publish(ClockMsg(clock=ns_to_time(k * self._dt_ns)))

    def _publish_next(self) -> None:
        """Paced mode and step 0: publish the next step."""
        if self.finished:
            return
        if self._last_step is not None and self._k + 1 > self._last_step:
            self._finish()
            return
        self._publish(self._k + 1)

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
        if self._mode != 'lockstep' or self.finished or self._k < 0:
            return
        self._done[msg.node] = max(self._done[msg.node], msg.step)
        leading = [self._done[n] for n in self._leading]
        lagging_steps = [self._done[n] for n in self._lagging]
        done = min(leading) if leading else min(lagging_steps) + 1
        lagging = min(lagging_steps) if lagging_steps else done
        self._completed = min(done, lagging)
        if self._last_step is not None and self._completed >= self._last_step:
            self._finish()
            return
        horizon = min(done + self._lookahead, lagging + self._lookahead + 1)
        if self._last_step is not None:
            horizon = min(horizon, self._last_step)
        if horizon >= self._k + max(1, self._lookahead // 2) or (
            horizon > self._k and horizon == self._last_step
        ):
            self._publish(horizon)

    def _start(self) -> None:
        if self._start_timer is not None:
            self._start_timer.cancel()
        if self._k >= 0:
            return
        if self._mode == 'lockstep':  # every node is ready: keep the reports that count
            for name, sub in self._report_subs.items():
                if name not in self._leading | self._lagging:
                    self.destroy_subscription(sub)
        self._publish_next()
        if self._mode == 'paced':
            self.create_timer(self._period_s, self._publish_next, clock=self._wall)

    def _progress(self) -> None:
        if self._started_wall_ns is None:
            return
        wall_ns = self._wall.now().nanoseconds
        done = self._completed if self._mode == 'lockstep' else self._k
        sim_ns = max(done, 0) * self._dt_ns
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

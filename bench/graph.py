# SPDX-License-Identifier: Apache-2.0
"""Real-time factor of the lock-step ROS graph, with recording, and CPU per process.

Runs one configuration (default: 400 ms one-way delay, sliding observer lambda 0.5, the
full WLTC class 3b at a 10 ms step) through the live graph on this host — site1, site2,
delay_relay, two observers, clock and recorder, each its own process, DDS on localhost —
and prints the wall time, the real-time factor (simulated / wall time) against the goal
of 10x, and the CPU seconds of each process. For comparison it runs the same
configuration with the offline engine in the same invocation.

    tools/run python bench/graph.py [--end-s 1800] [--delay-s 0.4] [--lambda 0.5]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--end-s', type=float, default=1800.0, help='cycle end [s] (default: full WLTC)'
    )
    parser.add_argument('--delay-s', type=float, default=0.4, help='one-way delay [s]')
    parser.add_argument('--lambda', dest='lam', type=float, default=0.5, help='observer gain [1/s]')
    args = parser.parse_args()

    from fcev_bringup.engine import simulate
    from fcev_bringup.experiment import parse_experiment
    from fcev_bringup.graph import run_graph

    cycle = (
        {'name': 'wltc_class3b'}
        if args.end_s >= 1800
        else {'name': 'wltc_class3b', 'end_s': args.end_s}
    )
    experiment = parse_experiment(
        {
            'name': 'bench_graph',
            'cycle': cycle,
            'step_s': 0.01,
            'link': {'delay_s': args.delay_s},
            'compensation': [{'compensator': 'sliding', 'lambda': args.lam}],
        }
    )
    run = experiment.runs[0]
    simulate(experiment)  # compile / load the kernels
    start = time.perf_counter()
    simulate(experiment)
    offline_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        result = run_graph(experiment, run, Path(tmp) / 'bag', mode='lockstep', timeout_s=24 * 3600)
        bag_mib = sum(p.stat().st_size for p in (Path(tmp) / 'bag').glob('*')) / 2**20
    sim_s = result.sim_time_s
    rtf = sim_s / result.stepping_wall_s
    print(
        f'configuration        {run.id}, {sim_s:.0f} s of WLTC at 10 ms, lock-step, '
        'recording 16 topics'
    )
    print(
        f'graph wall time      {result.wall_time_s:.1f} s in all, {result.stepping_wall_s:.1f} s '
        'stepping (start-up and shut-down excluded)'
    )
    print(f'graph real-time      {rtf:.2f} x real time (goal 10 x: {rtf / 10:.2f} of it)')
    print(
        f'graph step           {result.stepping_wall_s / (sim_s / 0.01) * 1e6:.0f} us '
        'per 10 ms step'
    )
    print(
        f'offline engine       {offline_s:.3f} s, {sim_s / offline_s:.0f} x real time '
        f'({result.wall_time_s / offline_s:.0f} x faster than the graph)'
    )
    print(f'bag                  {bag_mib:.1f} MiB')
    print(
        'CPU per process [s]  '
        + ', '.join(f'{node} {cpu:.1f}' for node, cpu in result.cpu_s.items())
    )
    total = sum(c for c in result.cpu_s.values() if c == c)
    print(
        f'CPU total            {total:.1f} s = {total / result.wall_time_s:.2f} cores '
        'busy on average'
    )
    print(f'machine load         {os.getloadavg()[0]:.2f} (1-min load average at the end; 2 cores)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

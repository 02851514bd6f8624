# SPDX-License-Identifier: Apache-2.0
"""Throughput of a Monte-Carlo sweep through Dask: 256 runs of 200 s segments.

Runs the first 256 runs of ``config/experiments/sweep.yaml`` (the ideal-link reference
and 255 rows of delay x jitter x loss x seed x compensator and model-copy mismatch
draws, 200 s of WLTC class 3b at a 10 ms step, metrics only) through
:func:`fcev_bringup.engine.run_experiment` on a ``distributed.LocalCluster`` of 1 and of
2 workers, and once through Dask's local process scheduler with 2 forked workers.
Prints, for each, the wall time, runs per second and run-steps per second, and the
scaling from 1 to 2 workers (the wall time with 1 worker over that with 2). The numba
compile (or cache load) of the time loop happens once in this process before the
timings; cluster workers load it from the cache, inside the timed wall time.

CPU heavy (both cores for about a minute): check the load first (``uptime``); the
figures of a loaded machine are not the engine's.

Run from the repository root::

    tools/run python bench/sweep.py [--runs 256]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

from fcev_bringup.engine import run_experiment, simulate
from fcev_bringup.experiment import load_experiment

SWEEP = Path(__file__).resolve().parents[1] / 'src/fcev_bringup/config/experiments/sweep.yaml'


def _timed(experiment, root: Path, name: str, jobs: int, cluster: bool) -> float:
    """Wall time of one sweep [s]: on a LocalCluster of ``jobs`` workers, or forked ones."""
    start = time.perf_counter()
    entries = run_experiment(experiment, root / name, jobs=jobs, cluster=cluster)
    wall = time.perf_counter() - start
    if len(entries) != len(experiment.runs):
        msg = f'{name}: {len(entries)} of {len(experiment.runs)} runs finished'
        raise RuntimeError(msg)
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=256, help='runs of the sweep (default 256)')
    args = parser.parse_args()

    sweep = load_experiment(SWEEP)
    if not 1 <= args.runs <= len(sweep.runs):
        parser.error(f'--runs must be in [1, {len(sweep.runs)}]')
    experiment = dataclasses.replace(sweep, runs=sweep.runs[: args.runs])
    first = simulate(experiment, experiment.runs[:1], segments=1)
    steps = first.n_steps
    print(
        f'sweep {SWEEP.name}: {len(experiment.runs)} runs of {steps * first.dt_s:g} s '
        f'({steps:,} steps each), bags off; load average '
        f'{", ".join(f"{x:.2f}" for x in os.getloadavg())} on {os.cpu_count()} CPUs'
    )
    print(f'  numba compile / cache load in this process: {first.compile_wall_s:.2f} s')
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name, jobs, cluster in (
            ('LocalCluster, 1 worker', 1, True),
            ('LocalCluster, 2 workers', 2, True),
            ('local process scheduler, 2 forked workers', 2, False),
        ):
            wall = _timed(experiment, root, f'{jobs}_{cluster}', jobs, cluster)
            walls[(jobs, cluster)] = wall
            n = len(experiment.runs)
            print(
                f'  {name:<43}: {wall:6.2f} s wall, {n / wall:6.1f} runs/s, '
                f'{n * steps / wall / 1e6:5.2f} M run-steps/s'
            )
    print(f'  scaling 1 -> 2 workers (LocalCluster): {walls[(1, True)] / walls[(2, True)]:.2f}x')


if __name__ == '__main__':
    main()

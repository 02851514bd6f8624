# SPDX-License-Identifier: Apache-2.0
"""Speed of the offline co-simulation engine and of its bag writing.

Prints, for WLTC class 3b (1800 s) at a 10 ms step:

* one run without compensation (d400_none, the baseline of this bench) and one with the
  sliding observer lambda = 1 (d400_sliding_l1), each the best of ``--repeat`` runs
  (default 3; other work on the machine only adds time): wall time of the time loop,
  microseconds per step, the real-time ratio (simulated / wall time), and the ratio of
  the observer run to the baseline run of the same invocation;
* the issue-16 targets against the figures: <= 0.8 us per step with the sliding
  observer, <= 0.15 s for one WLTC run with observers (figure / target, <= 1 is met);
* the default experiment (config/experiments/paper.yaml, 16 runs) with bags, through
  ``run_experiment`` with ``--jobs`` worker processes (default 2): wall time, steps per
  second and the real-time ratio;
* the numba compile (or cache load) time of the time loop, separately;
* bag writing for one run: this package's bulk MCAP writer against rosbags' ``Writer``
  (MCAP storage) fed the same serialized messages one by one, and against rosbags'
  serializer plus ``Writer`` (the message-by-message way).

Targets: one run <= 1.0 s, the matrix with bags <= 10 s on a 2-core machine; issue 16:
a sliding-observer run <= 0.8 us per step and <= 0.15 s.

Run from the repository root::

    PYTHONPATH=src/fcev_site1:src/fcev_site2:src/fcev_observer:src/fcev_analysis:src/fcev_bringup \\
        python bench/offline.py [--jobs 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def _bag_comparison(result, index: int, root: Path) -> dict[str, float]:
    """Seconds to write one run's bag: bulk writer vs rosbags' Writer."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fcev_bringup.engine import write_bag

    start = time.perf_counter()
    write_bag(result, index, root / 'bulk')
    bulk = time.perf_counter() - start

    # the same messages, read back from the bulk bag, through rosbags' Writer
    from rosbags.highlevel import AnyReader

    from fcev_bringup.bagwriter import fcev_typestore

    ts = fcev_typestore()
    with AnyReader([root / 'bulk'], default_typestore=ts) as reader:
        messages = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()]
        decoded = [
            (topic, msgtype, t, reader.deserialize(raw, msgtype))
            for topic, msgtype, t, raw in messages
        ]
    topics = {}
    start = time.perf_counter()
    with Writer(root / 'rosbags_raw', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, msgtype, t, raw in messages:
            if topic not in topics:
                topics[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(topics[topic], t, raw)
    raw_writer = time.perf_counter() - start
    topics = {}
    start = time.perf_counter()
    with Writer(root / 'rosbags_serialize', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, msgtype, t, msg in decoded:
            if topic not in topics:
                topics[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(topics[topic], t, ts.serialize_cdr(msg, msgtype))
    serialize_writer = time.perf_counter() - start
    return {
        'messages': len(messages),
        'bulk': bulk,
        'rosbags_writer': raw_writer,
        'rosbags_serialize_writer': serialize_writer,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--jobs', type=int, default=2, help='worker processes for the matrix (default 2)'
    )
    parser.add_argument(
        '--repeat',
        type=int,
        default=3,
        help='runs of each single-run figure, best kept (default 3)',
    )
    args = parser.parse_args()

    from fcev_bringup.engine import run_experiment, simulate
    from fcev_bringup.experiment import load_experiment

    paper = load_experiment()

    # compile (or load from the numba cache) on a tiny batch first
    single = [paper.run('d400_sliding_l1')]
    start = time.perf_counter()
    first = simulate(paper, single, segments=1)
    first_wall = time.perf_counter() - start
    compile_s = first.compile_wall_s

    print(
        'offline engine, WLTC class 3b (1800 s) at dt = 10 ms, 180,000 steps per run '
        f'(load average {os.getloadavg()[0]:.1f})'
    )
    print(
        f'  numba compile / cache load of the time loop: {compile_s:.2f} s '
        f'(first simulate call {first_wall:.2f} s in total)'
    )
    us_per_step = {}
    print(f'  one run, best of {args.repeat} (target <= 1.0 s):')
    for run_id in ('d400_none', 'd400_sliding_l1'):
        results = [simulate(paper, [paper.run(run_id)], segments=1) for _ in range(args.repeat)]
        wall = min(r.simulation_wall_s for r in results)
        steps = results[0].n_steps
        us_per_step[run_id] = 1e6 * wall / steps
        versus = (
            'baseline'
            if run_id == 'd400_none'
            else f'{us_per_step[run_id] / us_per_step["d400_none"]:.2f}x the baseline'
        )
        print(
            f'    {run_id:<16}: {wall:.3f} s time loop, {us_per_step[run_id]:.3f} us/step '
            f'({versus}), real-time ratio {steps * results[0].dt_s / wall:,.0f}x'
        )
    sliding = us_per_step['d400_sliding_l1']
    run_s = sliding * steps * 1e-6
    print(
        f'  issue 16 targets, sliding observer: {sliding:.3f} us/step against <= 0.8 '
        f'({sliding / 0.8:.2f} of it), {run_s:.3f} s per WLTC run against <= 0.15 '
        f'({run_s / 0.15:.2f} of it)'
    )

    batch = simulate(paper, segments=1)
    steps = batch.n_steps * len(batch.runs)
    per_run_step = 1e6 * batch.simulation_wall_s / steps
    print(
        f'  16 runs batched in one process, no bags: {batch.simulation_wall_s:.3f} s time loop, '
        f'{per_run_step:.3f} us per run-step ({per_run_step / us_per_step["d400_none"]:.2f}x '
        'the baseline run)'
    )

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        entries = run_experiment(paper, Path(tmp) / 'paper', jobs=args.jobs)
        wall = time.perf_counter() - start
        size = sum(p.stat().st_size for p in (Path(tmp) / 'paper').rglob('*') if p.is_file())
        simulated = len(entries) * batch.n_steps * batch.dt_s
        print(
            f'  default matrix ({len(entries)} runs) with bags, --jobs {args.jobs}: '
            f'{wall:.2f} s wall '
            f'(target <= 10 s), {1e6 * wall / steps:.3f} us per run-step, '
            f'real-time ratio {simulated / wall:,.0f}x, {size / 2**20:.0f} MiB of bags'
        )

        cmp = _bag_comparison(
            batch, batch.runs.index(paper.run('d400_sliding_l1')), Path(tmp) / 'cmp'
        )
        n = cmp['messages']
        print(f'  bag of one run ({n:,} messages, 14 topics):')
        print(
            f'    fcev_bringup.bagwriter (bulk CDR + MCAP chunks): {cmp["bulk"]:.3f} s '
            f'({1e6 * cmp["bulk"] / n:.2f} us/message)'
        )
        print(
            f'    rosbags Writer, pre-serialized messages:         {cmp["rosbags_writer"]:.3f} s '
            f'({1e6 * cmp["rosbags_writer"] / n:.2f} us/message)'
        )
        print(
            '    rosbags serialize_cdr + Writer:                  '
            f'{cmp["rosbags_serialize_writer"]:.3f} s '
            f'({1e6 * cmp["rosbags_serialize_writer"] / n:.2f} us/message)'
        )


if __name__ == '__main__':
    main()

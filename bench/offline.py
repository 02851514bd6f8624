# SPDX-License-Identifier: Apache-2.0
"""Speed of the offline co-simulation engine and of its bag writing.

Prints, for WLTC class 3b (1800 s) at a 10 ms step:

* one run (d400, sliding observer lambda = 1 and no compensation): wall time of the time
  loop, microseconds per step and the real-time ratio (simulated / wall time);
* the default experiment (config/experiments/paper.yaml, 16 runs) with bags, through
  ``run_experiment`` with ``--jobs`` worker processes (default 2): wall time, steps per
  second and the real-time ratio;
* the numba compile (or cache load) time of the time loop, separately;
* bag writing for one run: this package's bulk MCAP writer against rosbags' ``Writer``
  (MCAP storage) fed the same serialized messages one by one, and against rosbags'
  serializer plus ``Writer`` (the message-by-message way).

Targets: one run <= 1.0 s, the matrix with bags <= 10 s on a 2-core machine.

Run from the repository root::

    PYTHONPATH=src/fcev_site1:src/fcev_site2:src/fcev_observer:src/fcev_analysis:src/fcev_bringup \\
        python bench/offline.py [--jobs 2]
"""

from __future__ import annotations

import argparse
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

    print('offline engine, WLTC class 3b (1800 s) at dt = 10 ms, 180,000 steps per run')
    print(
        f'  numba compile / cache load of the time loop: {compile_s:.2f} s '
        f'(first simulate call {first_wall:.2f} s in total)'
    )
    for run_id in ('d400_sliding_l1', 'd400_none'):
        result = simulate(paper, [paper.run(run_id)], segments=1)
        wall = result.simulation_wall_s
        steps = result.n_steps
        print(
            f'  one run {run_id:<16}: {wall:.3f} s time loop (target <= 1.0 s), '
            f'{1e6 * wall / steps:.3f} us/step, real-time ratio {steps * result.dt_s / wall:,.0f}x'
        )

    batch = simulate(paper, segments=1)
    steps = batch.n_steps * len(batch.runs)
    print(
        f'  16 runs batched in one process, no bags: {batch.simulation_wall_s:.3f} s time loop, '
        f'{1e6 * batch.simulation_wall_s / steps:.3f} us per run-step'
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

# SPDX-License-Identifier: Apache-2.0
"""Soak of the live recorder's bag at 1000 messages per second: flush cost at start and end.

The recorder (:mod:`fcev_bringup.recorder_node`) keeps the messages its callbacks receive
in a :class:`~fcev_bringup.recorder_node.BagSink` and flushes once per second. This drives
the same sink without DDS: 10 topics of ``fcev_msgs/msg/Site1Coupling`` at 100 Hz of
simulated stamps (1000 msg/s), one flush per simulated second, MCAP files split every
``--split-s`` seconds of log time (the recorder's ``split_duration_s``). It prints the
wall time, the bytes written and the metadata rewrites of the flushes in the first and
the last minute of the run, and the ratio end / start of the median flush time: the
cost of a flush must not grow with the run length (before the split bags, the recorder
rewrote a ``metadata.yaml`` listing every one-second file at every flush: 0.8 s per
flush after an hour).

By default the soak runs as fast as the machine writes (the flush work is the same as in
real time); ``--paced`` waits for each simulated second in wall time, as a recorder does.

Run from the repository root::

    tools/run python bench/recorder.py [--minutes 10] [--paced] [--dir DIR]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from fcev_bringup.bagwriter import FixedLayout, fcev_typestore
from fcev_bringup.recorder_node import BagSink

NS = 1_000_000_000
RATE_HZ = 100
TOPICS = tuple(f'/bench/coupling{i}' for i in range(10))
MSGTYPE = 'fcev_msgs/msg/Site1Coupling'
WINDOW_S = 60


def _wchar() -> int:
    """Bytes this process has passed to write(2) so far (/proc/self/io)."""
    for line in Path('/proc/self/io').read_text().splitlines():
        if line.startswith('wchar:'):
            return int(line.split()[1])
    return 0


def soak(root: Path, minutes: float, split_s: float, paced: bool) -> dict[str, np.ndarray]:
    """Record ``minutes`` of simulated time; per flush: wall time [s], bytes written,
    whether metadata.yaml was rewritten."""
    layout = FixedLayout(fcev_typestore(), MSGTYPE)
    sink = BagSink(root / 'bag', split_duration_s=split_s)
    for topic in TOPICS:
        sink.add_topic(topic, MSGTYPE)
    metadata = root / 'bag' / 'metadata.yaml'
    seconds = max(2, round(minutes * 60))
    wall, written, rewritten = np.zeros(seconds), np.zeros(seconds, int), np.zeros(seconds, bool)
    inode = None
    start = time.monotonic()
    for second in range(seconds):
        stamps = second * NS + np.arange(RATE_HZ, dtype=np.int64) * (NS // RATE_HZ)
        payloads = layout.serialize(RATE_HZ, {'header.stamp': stamps, 'seq': stamps // 10**7})
        rows = [row.tobytes() for row in payloads]
        for topic in TOPICS:
            for stamp, data in zip(stamps.tolist(), rows, strict=True):
                sink.write(topic, stamp, data)
        if paced:
            time.sleep(max(0.0, start + second + 1 - time.monotonic()))
        before_bytes, before = _wchar(), time.perf_counter()
        sink.flush()
        wall[second] = time.perf_counter() - before
        written[second] = _wchar() - before_bytes
        now = metadata.stat().st_ino
        rewritten[second], inode = now != inode, now
    sink.close()
    return {'wall': wall, 'written': written, 'rewritten': rewritten}


def _line(name: str, part: dict[str, np.ndarray]) -> str:
    ms = part['wall'] * 1e3
    return (
        f'{name:<6} flush wall median {np.median(ms):7.2f} ms  p95 {np.percentile(ms, 95):7.2f} ms'
        f'  max {ms.max():7.2f} ms  bytes/flush median {int(np.median(part["written"])):8d}'
        f'  max {int(part["written"].max()):8d}  metadata rewrites {int(part["rewritten"].sum())}'
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0, help='simulated minutes (10)')
    parser.add_argument('--split-s', type=float, default=60.0, help='log time per file [s]')
    parser.add_argument('--paced', action='store_true', help='one flush per wall second')
    parser.add_argument('--dir', type=Path, default=None, help='where to write (a temp dir)')
    args = parser.parse_args()
    if not args.minutes * 60 >= 2 * WINDOW_S:
        parser.error(f'--minutes = {args.minutes}: must be >= {2 * WINDOW_S / 60:g}')
    root = Path(tempfile.mkdtemp(prefix='fcev-recorder-', dir=args.dir))
    try:
        t0 = time.perf_counter()
        result = soak(root, args.minutes, args.split_s, args.paced)
        elapsed = time.perf_counter() - t0
        files = len(list((root / 'bag').glob('*.mcap')))
        size = sum(p.stat().st_size for p in (root / 'bag').iterdir())
    finally:
        shutil.rmtree(root, ignore_errors=True)
    n = result['wall'].size
    head = {k: v[:WINDOW_S] for k, v in result.items()}
    tail = {k: v[-WINDOW_S:] for k, v in result.items()}
    print(
        f'recorder soak: {n} s simulated at {len(TOPICS) * RATE_HZ} msg/s, split every '
        f'{args.split_s:g} s, {"paced" if args.paced else "unpaced"}, {elapsed:.1f} s wall; '
        f'{files} MCAP files, {size / 1e6:.1f} MB'
    )
    print(_line('start', head))
    print(_line('end', tail))
    ratio = np.median(tail['wall']) / np.median(head['wall'])
    print(f'median flush time end / start: {ratio:.2f}')


if __name__ == '__main__':
    main()

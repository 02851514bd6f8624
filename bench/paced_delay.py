# SPDX-License-Identifier: Apache-2.0
"""Timing error of the wall-clock relay: p50/p90/p99/max of |delay - 250 ms| per direction.

Runs site1, site2, the delay relay (0.25 s constant both ways) and one observer per site
on the wall clock, as on real rigs (``test/relay_delay.py``), and a probe that logs every
relayed sample; prints, per direction, the distribution of the timing error
``|arrival - stamp - 0.25 s|`` in the probe's callback and at the middleware, the
start-up samples, and the CPU share of each node. ``node`` is the callback of a probe spun
by the events executor, as a receiving node is; ``callback`` that of the probe that reads
the message info (the single-threaded executor), ``middleware`` its reception time. The
target of the ROS graph issue is 2 ms at p99 at the receiving callback; the tail depends
on the machine's load, so this is a figure to read, not a test
(``test/test_paced_delay.py`` asserts order, completeness and generous bounds).

    tools/run python bench/paced_delay.py [--measure-s 30] [--node-probe-only]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _relay_module():
    spec = importlib.util.spec_from_file_location('relay_delay', ROOT / 'test' / 'relay_delay.py')
    module = sys.modules.setdefault('relay_delay', importlib.util.module_from_spec(spec))
    spec.loader.exec_module(module)  # registered first: its dataclass looks its module up
    return module


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--measure-s',
        type=float,
        default=30.0,
        help='measured time once samples flow both ways [s]',
    )
    parser.add_argument(
        '--node-probe-only',
        action='store_true',
        help='only the events-executor probe: no middleware figure, one reader fewer',
    )
    args = parser.parse_args()
    relay = _relay_module()
    env = dict(os.environ)  # tools/run gives the DDS domain
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        env['ROS_LOG_DIR'] = str(Path(tmp) / 'ros_log')
        directions, cpu = relay.run_relay(
            Path(tmp), env, args.measure_s, info_probe=not args.node_probe_only
        )
    print(f'wall-clock relay, delay {relay.DELAY_S * 1e3:g} ms, {args.measure_s:g} s measured')
    for d in directions.values():
        window = ~d.startup
        rows = [('node', d.node_delay_s[window])]
        if not args.node_probe_only:
            rows += [('callback', d.delay_s[window]), ('middleware', d.middleware_delay_s[window])]
        for label, delay in rows:
            delay = delay[~np.isnan(delay)]  # the node probe may have missed a sample
            error_ms = np.abs(delay - relay.DELAY_S) * 1e3
            p50, p90, p99 = np.percentile(error_ms, [50, 90, 99])
            print(
                f'{d.topic} {label:>10}: n={error_ms.size} |delay - {relay.DELAY_S * 1e3:g} ms| '
                f'p50 {p50:.3f}  p90 {p90:.3f}  p99 {p99:.3f}  max {error_ms.max():.3f} ms'
            )
        early_ms = (relay.DELAY_S - d.delay_s.min()) * 1e3
        print(
            f'{d.topic}: start-up samples {int(d.startup.sum())}, '
            f'max start-up delay {d.delay_s[d.startup].max(initial=0.0) * 1e3:.1f} ms, '
            f'earliest arrival {early_ms:+.3f} ms before 250 ms, '
            f'seq contiguous {bool(np.all(np.diff(d.seq) == 1))}, '
            f'stamps on the 10 ms grid {bool(np.all(np.diff(d.stamp) == 10_000_000))}, '
            f'in order {bool(np.all(np.diff(d.arrival) >= 0))}, '
            f'median {np.median(d.delay_s[window]) * 1e3:.3f} ms'
        )
    print(f'CPU of one core: {cpu}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

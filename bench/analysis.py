# SPDX-License-Identifier: Apache-2.0
"""Benchmark of the analysis: the study's 16-run matrix, 1800 s at 0.1 s, report included.

Usage::

    tools/run python bench/analysis.py                 # the study, run by the offline engine
    tools/run python bench/analysis.py --results DIR   # analyse a results directory

Without ``--results`` the study (``config/experiments/paper.yaml``: 0/250/400/500 ms x
none, sliding lambda 0.5/1/1.5 over WLTC class 3b) is first run by the offline engine
into a temporary directory (``--keep DIR`` keeps it); that time is printed, not part of
the figure. Then prints the analysis time (reading 16 bags, indicators, transparency,
energy, figures, report); target <= 10 s.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from fcev_analysis import report
from fcev_bringup.engine import run_experiment
from fcev_bringup.experiment import load_experiment


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--results', type=Path, default=None, help='results directory to analyse')
    parser.add_argument(
        '--keep', type=Path, default=None, help='run the study into this directory and keep it'
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = args.results
        if results is None:
            results = args.keep or Path(tmp) / 'results'
            if not (results / 'manifest.json').exists():
                start = time.perf_counter()
                jobs = min(2, os.cpu_count() or 1)
                entries = run_experiment(load_experiment(), results, jobs=jobs)
                print(
                    f'offline engine: {len(entries)} runs of the study with their bags in '
                    f'{time.perf_counter() - start:.1f} s'
                )
        start = time.perf_counter()
        out = report.analyze(results, out=Path(tmp) / 'out')
        elapsed = time.perf_counter() - start
        n_files = len(list(out.report_dir.iterdir()))
        print(
            f'analysis of {len(out.energy)} runs (report with {n_files} files): '
            f'{elapsed:.2f} s (target <= 10 s)'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())

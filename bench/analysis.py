"""Benchmark of the analysis: the default 16-run matrix, 1800 s at 0.1 s, report included.

Usage::

    python bench/analysis.py                 # synthetic results directory in a temp dir
    python bench/analysis.py --results DIR   # analyse a real results directory

Prints the generation time (synthetic only, not part of the figure) and the analysis
time (reading 16 bags, indicators, transparency, energy, figures, report); target <= 10 s.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'fcev_analysis'))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'fcev_observer'))

from fcev_analysis import report, synthetic  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--results', type=Path, default=None, help='results directory to analyse')
    parser.add_argument('--keep', type=Path, default=None, help='write the synthetic directory here and keep it')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = args.results
        if results is None:
            results = args.keep or Path(tmp) / 'results'
            if not (results / 'manifest.json').exists():
                start = time.perf_counter()
                synthetic.write_results(results)
                print(f'generated 16 synthetic bags in {time.perf_counter() - start:.1f} s')
        start = time.perf_counter()
        out = report.analyze(results, out=Path(tmp) / 'out')
        elapsed = time.perf_counter() - start
        n_files = len(list(out.report_dir.iterdir()))
        print(f'analysis of {len(out.energy)} runs (report with {n_files} files): {elapsed:.2f} s (target <= 10 s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())

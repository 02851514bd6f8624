# SPDX-License-Identifier: Apache-2.0
"""Command line: ``fcev-analyze analyze DIR [--out OUT] [--groups ...] [--window 600 800]
[--compare OTHER_DIR] [--study FILE | --no-study]``.

Exit codes: 0 success, 2 bad input (message on one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from .defaults import STUDY_LAMBDA_PER_S, STUDY_RELATIVE_PATH, default_study_path
from .errors import FcevAnalysisError

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ['build_parser', 'main']


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of the ``analyze`` command."""
    parser = argparse.ArgumentParser(
        prog='fcev-analyze', description='Analyse a results directory of FCEV runs.'
    )
    parser.add_argument(
        'directory', metavar='DIR', help='results directory (manifest.json + bags/)'
    )
    parser.add_argument(
        '--out',
        metavar='OUT',
        default=None,
        help='output directory, report in OUT/report (default DIR)',
    )
    parser.add_argument(
        '--groups',
        nargs='+',
        metavar='RUN',
        default=None,
        help='extra transparency group set: run ids or DELAY_MS/COMPENSATOR[/LAMBDA]',
    )
    parser.add_argument(
        '--window',
        nargs=2,
        type=float,
        metavar=('START', 'STOP'),
        default=None,
        help='time window of the time-series figures [s] (default 600 800, or the '
        'whole run where the runs are shorter)',
    )
    parser.add_argument(
        '--runs',
        metavar='FILE',
        default=None,
        help='run description (YAML/JSON) to use instead of manifest.json',
    )
    parser.add_argument(
        '--study-lambda',
        type=float,
        default=STUDY_LAMBDA_PER_S,
        help='observer gain of the study group set [1/s] (default '
        f"{STUDY_LAMBDA_PER_S:g}, the study's)",
    )
    parser.add_argument(
        '--compare',
        metavar='OTHER_DIR',
        default=None,
        help='results directory of the same experiment from the other engine (e.g. the live '
        'graph beside the offline engine): compare every run id present in both',
    )
    default = default_study_path()
    study = parser.add_mutually_exclusive_group()
    study.add_argument(
        '--study',
        metavar='FILE',
        default=None,
        help="the study's published Tables 5-15 (YAML), set beside ours in the "
        f'report (default {STUDY_RELATIVE_PATH} from the repository, here '
        f'{default}, when it exists)',
    )
    study.add_argument(
        '--no-study', action='store_true', help='no side-by-side comparison with the study'
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``analyze``; ``argv`` may start with the word ``analyze``.

    Returns
    -------
    int
        0 on success, 2 on bad input.
    """
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in and args_in[0] == 'analyze':
        args_in = args_in[1:]
    parser = build_parser()
    try:
        args = parser.parse_args(args_in)
    except SystemExit as exc:
        return 0 if exc.code == 0 else 2
    from .report import analyze  # noqa: PLC0415 -- cold start: numba and scipy load after parsing

    try:
        window = None if args.window is None else tuple(args.window)
        study = False if args.no_study else args.study
        result = analyze(
            args.directory,
            args.out,
            args.groups,
            window,
            args.runs,
            args.study_lambda,
            args.compare,
            study,
        )
    except FcevAnalysisError as err:
        print(f'fcev-analyze: error: {err}'.replace('\n', ' '), file=sys.stderr)
        return 2
    print(f'report: {result.html}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

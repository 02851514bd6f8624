# SPDX-License-Identifier: Apache-2.0
"""Defaults of the analysis that the command line, the node and the report share.

Importable without the analysis stack (numpy, scipy, matplotlib), so that the command
line states them in ``--help`` before it loads anything heavy.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ['STUDY_LAMBDA_PER_S', 'STUDY_RELATIVE_PATH', 'default_study_path']

#: Observer gain of the study group set unless one is given [1/s]: the study's
#: Tables 9-12 compare its observer runs at 0.5 1/s.
STUDY_LAMBDA_PER_S = 0.5

#: Location of the study's published tables relative to the repository root.
STUDY_RELATIVE_PATH = Path('..') / 'shared' / 'reference' / 'study_published.yaml'


def default_study_path() -> Path | None:
    """``<repository>/../shared/reference/study_published.yaml`` (:data:`STUDY_RELATIVE_PATH`).

    The repository is the first directory above this module's source file (symbolic links
    resolved, as in a ``--symlink-install`` workspace) that holds
    ``src/fcev_analysis/package.xml``; None when there is none (an installed copy).
    """
    for parent in Path(__file__).resolve().parents:
        if (parent / 'src' / 'fcev_analysis' / 'package.xml').is_file():
            return (parent / STUDY_RELATIVE_PATH).resolve()
    return None

# SPDX-License-Identifier: Apache-2.0
"""The study side by side: its published Tables 5-15 beside this platform's numbers.

The study this platform reproduces published ``p_n`` (Tables 5-8), pairwise comparisons
of the study group set (Tables 9-12) and energies (Tables 13-15). Its numbers are kept in
a YAML file outside the repository (:func:`fcev_analysis.defaults.default_study_path`,
layout in :func:`load_study`). They are the study's results, never targets: nothing is
tuned toward them. :func:`compare_study` puts every cell beside ours, with the difference, a verdict
by a stated rule and, where they disagree, the reason with the evidence from our runs.

The work is split by concern: :mod:`fcev_analysis.study_file` reads the file,
:mod:`fcev_analysis.study_hydrogen` reads its hydrogen unit,
:mod:`fcev_analysis.study_ours` indexes our runs and computes the statistics of the group
set, :mod:`fcev_analysis.study_explain` decides every cell's agreement and explains it, and
:mod:`fcev_analysis.study_cells` holds the cell, its verdict and the report section. This
module names them together.

Notes
-----
Cells and our values.

- Tables 5-8, ``p_n`` of a signal, row λ, column delay: ``p_n`` of our sliding-observer
  run with that gain and delay (:mod:`fcev_analysis.indicators`, whole common span).
- Tables 9-12, one pair of the study group set (``0ms``: the 0 ms reference; ``250ms``:
  250 ms without observer; ``Nms_obs``: N ms with the observer at the file's
  ``transparency_lambda_per_s``) and three columns: the mean difference
  ``mean(a) - mean(b)`` [unit], its standard error ``SE = sqrt(MSE (1/n_a + 1/n_b))``
  (``MSE`` the within-group mean square of all the set's groups) and the p value of
  Tukey's HSD, ``P(Q_{k, N-k} > sqrt(2) |mean difference| / SE)`` with ``k`` groups and
  ``N`` samples (Tukey-Kramer; ``scipy.stats.studentized_range``), all on our common grid.
  Why Tukey: the study's own mean differences and standard errors give its published p
  values to every printed digit with this test (``k = 5``), and a constant standard error
  per table is the layout of a parametric post-hoc test on equal groups, not of a rank
  test. Our Dunn p (Bonferroni) on ranks, all samples and one sample per decorrelation
  time (:mod:`fcev_analysis.transparency`), is quoted beside it.
- Tables 13-15, rows "no observer" and λ, column delay: hydrogen, fuel cell and battery
  output energy of our run (:mod:`fcev_analysis.energy`). The study prints hydrogen in
  ``gal``: read as US gallons of hydrogen at 35 MPa and 15 °C
  (:data:`H2_DENSITY_35MPA_KG_PER_M3`), the reading under which the study's own fuel
  cell energy gives a plausible stack efficiency; the explanation of every hydrogen cell
  states this and the efficiency both ways.

Verdicts (``agrees``, ``differs``; ``no run`` when the directory has no matching run;
``other span`` when our runs do not cover the study's whole cycle, :data:`STUDY_CYCLE_S`):

- ``p_n``: ``|ours - study| <=`` :data:`P_N_AGREE_ABS`;
- mean difference: ``|ours - study| <=`` :data:`MEAN_DIFF_AGREE_SE` ``sqrt(SE_ours^2 +
  SE_study^2)`` (the two estimates agree within their standard errors);
- standard error: relative difference within :data:`SE_AGREE_REL`;
- p value: both on the same side of ``ALPHA`` (the same verdict);
- energies: relative difference within :data:`ENERGY_AGREE_REL`.

Sampling step of the study. ``SE = s_p sqrt(2 / n)`` for equal groups of ``n``. The drive
cycle fixes the vehicle speed's spread, so our pooled speed deviation ``s_p`` and the
study's speed SE give its ``n = 2 (s_p / SE)^2`` samples per group, hence its sampling step
over the cycle; its SE of every other signal then gives that signal's spread in the
study, to compare with ours.

References
----------
Tukey, J. W. (1949). Comparing individual means in the analysis of variance.
Biometrics 5(2), 99-114. Kramer, C. Y. (1956). Extension of multiple range tests to
group means with unequal numbers of replications. Biometrics 12(3), 307-310.
Leachman, J. W., Jacobsen, R. T., Penoncello, S. G., Lemmon, E. W. (2009). Fundamental
equations of state for parahydrogen, normal hydrogen, and orthohydrogen. J. Phys. Chem.
Ref. Data 38(3), 721-748 (the density at 35 MPa and 288.15 K).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .study_cells import AGREES, DIFFERS, NO_RUN, OTHER_SPAN, StudyCell, StudyComparison
from .study_explain import (
    DRIVING_COUPLING,
    ENERGY_AGREE_REL,
    MEAN_DIFF_AGREE_SE,
    P_N_AGREE_ABS,
    SE_AGREE_REL,
    energy_cells,
    p_n_cells,
    transparency_cells,
)
from .study_file import ENERGY_QUANTITIES, STUDY_CYCLE_S, StudyTables, load_study
from .study_hydrogen import H2_DENSITY_35MPA_KG_PER_M3, H2_LHV_J_PER_KG, hydrogen_note
from .study_ours import OurResults, group_statistics, tukey_p
from .transparency import ALPHA

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .coupling_fidelity import FidelityRow
    from .energy import EnergyRow
    from .findings import Findings
    from .indicators import IndicatorRow
    from .runs import RunSet


__all__ = [
    'AGREES',
    'DIFFERS',
    'DRIVING_COUPLING',
    'ENERGY_AGREE_REL',
    'ENERGY_QUANTITIES',
    'H2_DENSITY_35MPA_KG_PER_M3',
    'H2_LHV_J_PER_KG',
    'MEAN_DIFF_AGREE_SE',
    'NO_RUN',
    'OTHER_SPAN',
    'P_N_AGREE_ABS',
    'SE_AGREE_REL',
    'STUDY_CYCLE_S',
    'StudyCell',
    'StudyComparison',
    'StudyTables',
    'compare_study',
    'group_statistics',
    'load_study',
    'tukey_p',
]


def compare_study(
    study: StudyTables,
    runset: RunSet,
    indicators: Sequence[IndicatorRow],
    energy: Sequence[EnergyRow],
    findings: Findings,
    fidelity: Sequence[FidelityRow],
    source: str | None = None,
) -> StudyComparison:
    """Every cell of the study's Tables 5-15 beside ours (module notes).

    Parameters
    ----------
    study : StudyTables
        The study's tables (:func:`load_study`).
    runset : RunSet
        Our runs.
    indicators, energy : Sequence
        Our ``p_n`` and energy rows.
    findings : Findings
        The summary of our runs (flags as evidence).
    fidelity : Sequence[FidelityRow]
        Reference-free coupling errors of our runs (evidence).
    source : str or None
        How to name the study file in the report (default its path).

    Returns
    -------
    StudyComparison
        One cell per cell of the study's tables, in table order.
    """
    ours = OurResults(
        runset,
        {(r.run_id, r.signal): r.p_n for r in indicators},
        {e.run_id: e for e in energy},
        {c.run_id: c for c in findings.checks},
        {f.run_id: f for f in fidelity},
    )
    span = runset.span_s[1] - runset.span_s[0]
    span_ok = abs(span - STUDY_CYCLE_S) <= max(1.0, 2 * runset.period_s)
    cells = [
        *p_n_cells(study, ours, span_ok),
        *transparency_cells(study, ours, span_ok),
        *energy_cells(study, ours, span_ok),
    ]
    notes = [
        f"The study's published Tables 5-15, {study.n_cells} cells, beside ours; the study's "
        f'numbers are read from {source or study.path}. They are its results, not targets: '
        'nothing here is tuned toward them.',
        f"Tables 9-12 use the study's group set {', '.join(study.groups)} with the observer at "
        f"λ = {study.transparency_lambda:g} 1/s (the file's transparency_lambda_per_s); "
        "mean difference, standard error and p are computed as the study's numbers show it did: "
        "Tukey's HSD on the means (its own mean differences and standard errors reproduce its "
        'p values); our Dunn p values on ranks are quoted beside them.',
        f'Verdicts: p_n within ±{P_N_AGREE_ABS:g}; mean differences within '
        f'{MEAN_DIFF_AGREE_SE:g} standard errors of their difference; standard errors within '
        f'{100 * SE_AGREE_REL:g} %; p on the same side of {ALPHA:g}; energies within '
        f'{100 * ENERGY_AGREE_REL:g} %. "no run": the directory has no run for the cell.',
    ]
    if study.hydrogen_unit == 'gal':
        notes.append(hydrogen_note(study))
    if not span_ok:
        notes.append(
            f"Our runs cover {span:g} s, the study's tables the whole {STUDY_CYCLE_S:g} s "
            'cycle: the numbers stand side by side but are not comparable (verdict '
            f'"{OTHER_SPAN}").'
        )
    return StudyComparison(source or str(study.path), tuple(cells), tuple(notes))

# SPDX-License-Identifier: Apache-2.0
"""The report's figures and tables, in the order of the page.

:func:`report_figures` draws the figures (overviews first, they carry the summary's
numbers, then the signals per delay and the live-vs-offline speed) and
:func:`report_tables` builds the tables (runs, checks, the ``p_n`` pivots, the ``p_n``
distribution, energy, the reference-free coupling fidelity, then the collapsed long-form
ones) of what :func:`fcev_analysis.report.analyze` computed. A set of runs without bags
(``runset`` None) has neither the figures nor the tables that need the traces.
"""

from __future__ import annotations

import dataclasses
import os
from typing import TYPE_CHECKING

from . import figures
from .coupling_fidelity import correlation_table, fidelity_table
from .distribution import BAND_PERCENT, distribution_table
from .energy import EnergyRow
from .indicators import IndicatorRow
from .report_page import ReportTable
from .runs import SIGNALS

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from .compare import Comparison
    from .coupling_fidelity import FidelityRow, RankCorrelation
    from .distribution import Spread
    from .findings import Findings
    from .metrics import DiskUse
    from .runs import Run, RunSet, RunSpec
    from .transparency import TransparencyResult

__all__ = [
    'COMPARISON_PANELS',
    'comparison_runs',
    'pivot',
    'report_figures',
    'report_tables',
    'transparency_tables',
]

#: Most panels of the comparison figure.
COMPARISON_PANELS = 6


def pivot(
    rows: Sequence[IndicatorRow], signal: str, key: str
) -> tuple[list[str], list[list[object]]]:
    """Field ``key`` of the rows of one signal: a row per configuration, a column per delay."""
    delays = list(dict.fromkeys(r.delay for r in rows))
    configs = list(dict.fromkeys(r.config for r in rows))
    table = {(r.config, r.delay): getattr(r, key) for r in rows if r.signal == signal}
    header = ['config', *delays]
    body = [[c, *[table.get((c, d), float('nan')) for d in delays]] for c in configs]
    return header, body


def comparison_runs(comparison: Comparison, study: Sequence[Run]) -> list[str]:
    """Runs of the comparison figure.

    The compensated runs of both (those of the study set first).
    """
    common = comparison.common
    runs = comparison.runset_a.by_id  # type: ignore[union-attr]
    comp = [rid for rid in common if runs[rid].spec.compensator != 'none']
    in_study = [r.spec.run_id for r in study if r.spec.run_id in comp]
    pick = in_study or comp or common
    return pick[:COMPARISON_PANELS]


def report_figures(
    report: Path,
    *,
    runset: RunSet | None,
    specs: Sequence[RunSpec],
    shown: Sequence[IndicatorRow],
    median: str,
    monte_carlo: bool,
    spreads: Sequence[Spread],
    energy: Sequence[EnergyRow],
    transparency: Sequence[TransparencyResult],
    correlations: Sequence[RankCorrelation],
    window_s: tuple[float, float] | None,
    comparison: Comparison | None,
    study_runs: Sequence[Run],
) -> list[tuple[str, str, bytes]]:
    """Draw the report's figures into ``report``: ``(title, stem, PNG)`` in page order.

    ``shown`` are the indicators of the heatmap (the medians of a Monte-Carlo sweep, whose
    heading suffix is ``median``; only such a sweep has the ``p_n`` distribution figure).
    ``window_s`` is the time window of the time series and the comparison [s] (None with
    ``runset`` None: runs without bags have neither).
    """
    traces = runset is not None
    band = f'{BAND_PERCENT[0]:g}–{BAND_PERCENT[1]:g} % band'
    # (drawn, title, stem, figure function, its data): each overview is figure(data, report)
    overviews = [
        (True, f'p_n heatmap{median}', 'pn_heatmap', figures.indicator_heatmap, shown),
        (
            monte_carlo,
            f'p_n distribution per compensator and delay (median, {band})',
            'pn_distribution',
            figures.pn_distribution,
            spreads,
        ),
        (True, 'Energy', 'energy', figures.energy_bars, energy),
        (
            traces,
            'Transparency overview',
            'transparency',
            figures.transparency_overview,
            transparency,
        ),
        (True, 'Observer stability map', 'stability', figures.stability_map, specs),
        (
            traces,
            "Reference-free coupling fidelity against p_n (Spearman's rho)",
            'fidelity_correlation',
            figures.fidelity_correlation,
            correlations,
        ),
    ]
    figs = [(title, stem, draw(data, report)) for on, title, stem, draw, data in overviews if on]
    if runset is not None:
        for delay in runset.delays:
            label = next(r.spec.delay_label for r in runset.runs if r.spec.delay_s == delay)
            stem = 'timeseries_' + label.replace(' ', '').replace('/', '_')
            figs.append(
                (
                    f'Signals at {label}, {window_s[0]:g}–{window_s[1]:g} s',
                    stem,
                    figures.time_series(runset, delay, window_s, report, stem),
                )
            )
    if comparison is not None and comparison.common:
        shown_runs = comparison_runs(comparison, study_runs)
        figs.append(
            (
                f'Vehicle speed, {comparison.label_a} vs {comparison.label_b}, '
                f'{window_s[0]:g}–{window_s[1]:g} s',
                'comparison_speed',
                figures.comparison_speed(comparison, shown_runs, window_s, report),
            )
        )
    return figs


def report_tables(
    root: Path,
    *,
    specs: Sequence[RunSpec],
    disk: Sequence[DiskUse],
    summary: Findings,
    shown: Sequence[IndicatorRow],
    median: str,
    monte_carlo: bool,
    spreads: Sequence[Spread],
    energy: Sequence[EnergyRow],
    fidelity: Sequence[FidelityRow],
    correlations: Sequence[RankCorrelation],
    indicators: Sequence[IndicatorRow],
    transparency: Sequence[TransparencyResult],
    traces: bool,
) -> list[ReportTable]:
    """The report's tables in page order; bag paths relative to the results directory ``root``.

    Without ``traces`` (runs without bags) there are no coupling fidelity tables.
    ``shown``, ``median`` and ``monte_carlo`` as for :func:`report_figures`.
    """
    band = f'{BAND_PERCENT[0]:g}–{BAND_PERCENT[1]:g} % band'
    tables: list[ReportTable] = []
    tables.append(
        ReportTable(
            'Runs',
            'runs',
            ['run_id', 'delay', 'config', 'bag', 'bag_mb', 'manifest_kb'],
            [
                [
                    s.run_id,
                    s.delay_label,
                    s.config_label,
                    '-' if s.bag is None else os.path.relpath(s.bag, root),
                    d.bag_bytes / 1e6,
                    d.manifest_bytes / 1e3,
                ]
                for s, d in zip(specs, disk, strict=True)
            ],
        )
    )
    tables.append(
        ReportTable('Run checks against the 0 ms reference', 'checks', *summary.checks_table())
    )
    tables += [
        ReportTable(f'p_n {signal} [-]{median}', f'p_n_{signal}', *pivot(shown, signal, 'p_n'))
        for signal in SIGNALS
    ]
    tables.append(
        ReportTable(
            f'p_n distribution over the runs of each compensator and delay (median and {band}) [-]',
            'pn_distribution',
            *distribution_table(spreads),
            collapsed=not monte_carlo,
        )
    )
    en_fields = [f.name for f in dataclasses.fields(EnergyRow)]
    tables.append(
        ReportTable('Energy', 'energy', en_fields, [list(dataclasses.astuple(r)) for r in energy])
    )
    if traces:
        tables.append(
            ReportTable(
                'Reference-free coupling fidelity (normalised RMS coupling error per '
                'coupling signal, DC bus energy mismatch)',
                'coupling_fidelity',
                *fidelity_table(fidelity),
            )
        )
        tables.append(
            ReportTable(
                "Rank correlation of the reference-free figures with p_n (Spearman's "
                'rho, compensated delayed runs)',
                'fidelity_correlation',
                *correlation_table(correlations),
            )
        )
    tables += [
        ReportTable(
            f'p {signal} [{unit}·√s]{median}',
            f'p_{signal}',
            *pivot(shown, signal, 'p'),
            collapsed=True,
        )
        for signal, (_, _, unit) in SIGNALS.items()
    ]
    ind_fields = [f.name for f in dataclasses.fields(IndicatorRow)]
    tables.append(
        ReportTable(
            'Indicators (long form)',
            'indicators',
            ind_fields,
            [list(dataclasses.astuple(r)) for r in indicators],
            collapsed=True,
        )
    )
    if transparency:
        tables += transparency_tables(transparency)
    return tables


def transparency_tables(transparency: Sequence[TransparencyResult]) -> list[ReportTable]:
    """The Kruskal-Wallis and Dunn tables (collapsed)."""
    dunn_fields = [f.name for f in dataclasses.fields(transparency[0].pairs[0])]
    return [
        ReportTable(
            'Kruskal-Wallis',
            'kruskal_wallis',
            [
                'signal',
                'group_set',
                'variant',
                'groups',
                'n',
                'thinning_step',
                'H',
                'p',
                'epsilon_squared',
            ],
            [
                [
                    t.signal,
                    t.group_set,
                    t.variant,
                    ' | '.join(t.groups),
                    ' | '.join(map(str, t.n)),
                    t.thinning_step,
                    t.h,
                    t.p,
                    t.epsilon_squared,
                ]
                for t in transparency
            ],
            collapsed=True,
        ),
        ReportTable(
            'Dunn pairwise comparisons (Bonferroni)',
            'dunn',
            ['signal', 'group_set', 'variant', *dunn_fields],
            [
                [t.signal, t.group_set, t.variant, *dataclasses.astuple(p)]
                for t in transparency
                for p in t.pairs
            ],
            collapsed=True,
        ),
    ]

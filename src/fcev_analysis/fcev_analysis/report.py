# SPDX-License-Identifier: Apache-2.0
"""The analysis of a results directory and its report.

:func:`analyze` reads the runs, computes indicators, transparency statistics and
energy figures, draws the figures and writes under ``<out>/report/``:

- ``report.html`` (self-contained, figures embedded as base64 PNG) and ``report.md``,
  read top-down: the summary of findings (:mod:`fcev_analysis.findings`), the figures,
  the tables (the long-form ones collapsed in the HTML), the method notes; paths are
  relative to the results directory;
- tables as CSV and JSON: ``runs``, ``indicators`` (long form), ``p_n_<signal>`` and
  ``p_<signal>`` (study layout: rows compensator/lambda, columns delay), ``energy``,
  ``kruskal_wallis``, ``dunn``, ``checks`` (every run against the 0 ms reference, with
  its flags) and ``best_compensator`` (lowest p_n per delay and signal);
- figures as PNG and SVG: ``timeseries_<delay>``, ``pn_heatmap``, ``transparency``,
  ``energy``, ``stability``;
- reference-free coupling fidelity of every run (:mod:`fcev_analysis.coupling_fidelity`):
  the tables ``coupling_fidelity`` and ``fidelity_correlation`` (Spearman's rho with p_n)
  and the figure ``fidelity_correlation``;
- the section "The study side by side" (:mod:`fcev_analysis.study`): every cell of the
  study's published Tables 5-15 beside ours, table ``study_comparison``; when the study
  file is absent the section says where it was looked for;
- the distribution of ``p_n`` over the runs of each compensator and delay (seeds, jitter,
  loss, mismatch draws; :mod:`fcev_analysis.distribution`): table and figure
  ``pn_distribution`` (median and 5-95 % band); the heatmap then shows the medians;
- the disk used per run (bag and manifest share, :func:`fcev_analysis.metrics.disk_per_run`),
  in the intro and the ``runs`` table.

A results directory recorded without bags (``bags: false``, every manifest entry with
``"bag": null``) is reported from the manifest's metrics alone
(:mod:`fcev_analysis.metrics`): ``p_n``, energies, checks, the distribution, the disk
used and the stability map; the sections that need the traces (time series,
transparency, oscillation flags, the reference-free coupling fidelity, the study side by
side) say so instead.
- with ``compare``: the table ``comparison`` (section "Live graph vs offline engine",
  see :mod:`fcev_analysis.compare`) and the figure ``comparison_speed``.

The figures are drawn and the tables built by :mod:`fcev_analysis.report_content`; the
page itself (HTML and Markdown) and the table files are laid out by
:mod:`fcev_analysis.report_page`.
"""

from __future__ import annotations

import dataclasses
import html
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .compare import Comparison, compare_directories
from .coupling_fidelity import (
    METHOD_NOTE,
    FidelityRow,
    RankCorrelation,
    correlation_lines,
    rank_correlations,
    read_fidelity,
    unavailable,
)
from .defaults import STUDY_LAMBDA_PER_S, STUDY_RELATIVE_PATH, default_study_path
from .distribution import (
    BAND_PERCENT,
    Spread,
    distribution_lines,
    is_monte_carlo,
    median_rows,
    pn_distribution,
)
from .energy import EnergyRow, compute_energy
from .errors import ParameterError, RunSetError, TopicError
from .findings import Findings, best_compensators, oscillations, summarize
from .indicators import IndicatorRow, compute_indicators
from .metrics import (
    DiskUse,
    disk_lines,
    disk_per_run,
    manifest_delays,
    manifest_energy,
    manifest_indicators,
    metrics_only,
)
from .report_content import report_figures, report_tables
from .report_page import BEST_STEM, render_page, write_table
from .runs import (
    SIGNALS,
    description_file,
    load_run_specs,
    load_runs,
    reference_spec,
    same_link,
)
from .study import StudyComparison, StudyTables, compare_study, load_study
from .transparency import TransparencyResult, transparency_test

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .runs import Run, RunSet, RunSpec

__all__ = ['AnalysisResult', 'analyze', 'resolve_groups', 'study_groups']

INDEPENDENCE_CAVEAT = (
    'Kruskal-Wallis and Dunn assume independent samples. The samples of a time series on the '
    'recording grid are strongly autocorrelated, so the nominal sample size overstates the '
    'information and the "all samples" p values are far too small. The "thinned" variant keeps '
    'one sample per decorrelation time (twice the integral time scale of the autocorrelation '
    'function) and is the more honest estimate; read both as descriptive.'
)


#: File name of the HTML report inside the report directory.
REPORT_HTML = 'report.html'

#: What the report says where a section needs the runs' traces and there are no bags.
NO_TRACES = (
    'The runs were recorded without bags (bags: false): this needs the traces, which only '
    'a bag holds; run the experiment with bags: true for it.'
)

#: How a report of runs without bags is computed.
METRICS_NOTE = (
    'Recorded without bags (bags: false): the report is built from the manifest alone. p of '
    'each run is the distance ||v − v_i||₂ from the reference that the engine computed on '
    "the recording grid and wrote into the run's summary; p_n = p / p of the uncompensated "
    'run at the same delay on the same link. Energies, final SOC and distance are the '
    "engine's totals (integrated every step)."
)


@dataclass(frozen=True)
class AnalysisResult:
    """Everything :func:`analyze` computed and where it wrote the report."""

    directory: Path
    report_dir: Path
    indicators: tuple[IndicatorRow, ...]
    energy: tuple[EnergyRow, ...]
    transparency: tuple[TransparencyResult, ...]
    comparison: Comparison | None = None
    findings: Findings | None = None
    fidelity: tuple[FidelityRow, ...] = ()
    correlations: tuple[RankCorrelation, ...] = ()
    study: StudyComparison | None = None
    distribution: tuple[Spread, ...] = ()
    disk: tuple[DiskUse, ...] = ()

    @property
    def html(self) -> Path:
        """The self-contained HTML report, ``report_dir / report.html``."""
        return self.report_dir / REPORT_HTML


def study_groups(runset: RunSet, lam: float = STUDY_LAMBDA_PER_S) -> list[Run]:
    """The study's group set: 0 ms, the smallest delay without observer, every delay with observer.

    The observer run of a delay is the sliding run with gain ``lam`` when present, else
    the first compensated run of that delay.
    """
    groups = [runset.reference]
    delays = runset.delays
    if not delays:
        return groups
    groups.append(runset.uncompensated(delays[0]))
    for delay in delays:
        comp = [r for r in runset.runs if r.spec.delay_s == delay and r.spec.compensator != 'none']
        pick = [
            r
            for r in comp
            if r.spec.compensator == 'sliding'
            and r.spec.lam is not None
            and math.isclose(r.spec.lam, lam)
        ]
        if pick or comp:
            groups.append((pick or comp)[0])
    return groups


def resolve_groups(runset: RunSet, tokens: Sequence[str]) -> list[Run]:
    """Runs named by tokens.

    A token is a run id or ``DELAY_MS/COMPENSATOR[/LAMBDA]`` (e.g. ``400/sliding/1``).
    """
    out = []
    for token in tokens:
        if token in runset.by_id:
            out.append(runset.by_id[token])
            continue
        parts = token.split('/')
        match = []
        try:
            if len(parts) in (2, 3):
                delay = float(parts[0].removesuffix('ms')) / 1000
                lam = float(parts[2]) if len(parts) == 3 else None
                match = [
                    r
                    for r in runset.runs
                    if math.isclose(max(r.spec.delay_s), delay, abs_tol=1e-9)
                    and math.isclose(min(r.spec.delay_s), delay, abs_tol=1e-9)
                    and r.spec.compensator == parts[1]
                    and (lam is None or (r.spec.lam is not None and math.isclose(r.spec.lam, lam)))
                ]
        except ValueError:
            match = []
        if len(match) != 1:
            raise ParameterError(
                'groups',
                token,
                '-',
                'a run id or DELAY_MS/COMPENSATOR[/LAMBDA] naming one run '
                f'(run ids: {", ".join(runset.by_id)})',
            )
        out.append(match[0])
    if len(out) < 2 or len({r.spec.run_id for r in out}) != len(out):
        raise ParameterError('groups', list(tokens), '-', 'at least two different runs')
    return out


def _transparency(runset: RunSet, sets: dict[str, list[Run]]) -> list[TransparencyResult]:
    grid = runset.grid()
    results = []
    for set_name, runs in sets.items():
        names = [r.spec.run_id for r in runs]
        for signal in SIGNALS:
            samples = [runset.resampled(r, signal, grid) for r in runs]
            for thin in (False, True):
                results.append(
                    transparency_test(samples, names, signal, set_name, runset.period_s, thin)
                )
    return results


def _fidelity(spec: RunSpec) -> FidelityRow:
    """The run's reference-free figures; NaN, with the reason, when its bag lacks a topic."""
    try:
        return read_fidelity(spec)
    except TopicError as err:
        return unavailable(spec, str(err))


def _study_file(study: str | os.PathLike[str] | bool | None) -> tuple[StudyTables | None, str]:
    """The study's tables to compare with, or None and the sentence the report says instead."""
    if study is False:
        return None, 'No study file requested (--no-study): no side-by-side comparison.'
    if study is not None and study is not True:
        return load_study(study), ''
    path = default_study_path()
    if path is None or not path.is_file():
        where = str(path) if path is not None else f'<repository>/{STUDY_RELATIVE_PATH}'
        return None, (
            f"The study's published tables were not found at {where} (the default "
            f'location, {STUDY_RELATIVE_PATH} from the repository), so there is no '
            'side-by-side comparison; give the file with --study FILE.'
        )
    return load_study(path), ''


#: Time window of the time-series figures [s] unless one is given: 200 s of the WLTC's
#: medium and high phases, where the delay effects on speed and power are easy to see.
DEFAULT_WINDOW_S = (600.0, 800.0)


def analyze(
    directory: str | Path,
    out: str | Path | None = None,
    groups: Sequence[str] | None = None,
    window_s: tuple[float, float] | None = None,
    runs_file: str | Path | None = None,
    study_lambda: float = STUDY_LAMBDA_PER_S,
    compare: str | Path | None = None,
    study: str | os.PathLike[str] | bool | None = None,
) -> AnalysisResult:
    """Analyse a results directory and write its report.

    Parameters
    ----------
    directory : str or pathlib.Path
        Results directory (``manifest.json`` + ``bags/``, or bags + run description).
    out : str or pathlib.Path or None
        Output directory; the report goes to ``<out>/report/`` (default ``directory``).
    groups : Sequence[str] or None
        Extra transparency group set (run ids or ``DELAY_MS/COMPENSATOR[/LAMBDA]``).
    window_s : tuple[float, float] or None
        Time window of the time-series figures [s] (default :data:`DEFAULT_WINDOW_S` where
        the runs reach it, else their whole common span).
    runs_file : str or pathlib.Path or None
        Run description to use instead of the manifest.
    study_lambda : float
        Gain of the observer runs in the study's group set [1/s] (default
        :data:`fcev_analysis.defaults.STUDY_LAMBDA_PER_S`, the study's).
    compare : str or pathlib.Path or None
        Another results directory of the same experiment (e.g. the live graph's beside
        the offline engine's): every run id present in both is compared (energy figures,
        maximum signal differences, verdict), see :mod:`fcev_analysis.compare`.
    study : str or os.PathLike or bool or None
        The study's published tables (:func:`fcev_analysis.study.load_study`) for the
        section "The study side by side": a file, which must exist; None (default) or True
        for :func:`fcev_analysis.defaults.default_study_path` when that file exists (the
        section says where it looked when it does not); False for no comparison.

    Returns
    -------
    AnalysisResult
        Tables and paths.

    Raises
    ------
    FcevAnalysisError
        Bad bags, missing topics, runs that do not belong together, bad parameters,
        a ``compare`` directory recorded differently (period, duration), a study file that
        is missing (when given) or malformed.
    """
    directory = Path(directory)
    study_tables, study_missing = _study_file(study)
    specs = load_run_specs(directory, runs_file)
    runset = None if metrics_only(specs) else load_runs(specs)
    if runset is not None:
        window_s = _window(runset, window_s)
    if runset is None and (compare is not None or groups):
        option = '--compare' if compare is not None else '--groups'
        msg = f'{directory}: recorded without bags (bags: false): {option} needs the bags'
        raise RunSetError(msg)
    comparison = (
        compare_directories(runset, directory, compare, specs) if compare is not None else None
    )
    if runset is not None:
        indicators = compute_indicators(runset)
        energy = compute_energy(runset)
    else:
        indicators = manifest_indicators(specs)
        energy = manifest_energy(specs)
    reference = reference_spec(specs)
    sets: dict[str, list[Run]] = {}
    transparency: list[TransparencyResult] = []
    if runset is not None:
        sets['study'] = study_groups(runset, study_lambda)
        if groups:
            sets['user'] = resolve_groups(runset, groups)
        if len(sets['study']) < 2:
            msg = 'the study group set needs at least one delayed run'
            raise RunSetError(msg)
        transparency = _transparency(runset, sets)
        fidelity = [_fidelity(s) for s in specs]
    else:
        fidelity = [unavailable(s, 'no bag (bags: false)') for s in specs]
    plain = {
        s.run_id: same_link(specs, s.delay_s, s.link).run_id for s in specs if not s.is_reference
    }
    correlations = rank_correlations(fidelity, indicators, plain)
    spreads = pn_distribution(indicators)
    monte_carlo = is_monte_carlo(spreads)
    # with several runs per compensator and delay, the heatmap and the p_n tables show medians
    shown = median_rows(indicators, spreads) if monte_carlo else indicators
    median = ' (median over the runs of each compensator and delay)' if monte_carlo else ''
    disk = disk_per_run(specs, description_file(directory, runs_file))
    simulated = (reference.summary or {}).get('simulated_s')
    if simulated is None and runset is not None:
        simulated = runset.span_s[1] - runset.span_s[0]

    report = Path(out if out is not None else directory) / 'report'
    report.mkdir(parents=True, exist_ok=True)
    figs = report_figures(
        report,
        runset=runset,
        specs=specs,
        shown=shown,
        median=median,
        monte_carlo=monte_carlo,
        spreads=spreads,
        energy=energy,
        transparency=transparency,
        correlations=correlations,
        window_s=window_s,
        comparison=comparison,
        study_runs=sets.get('study', []),
    )

    summary = summarize(
        indicators,
        energy,
        oscillations(runset) if runset is not None else [],
        transparency,
        reference.run_id,
    )
    if monte_carlo:  # the best compensator by its median p_n, not by its best run
        summary = dataclasses.replace(summary, best=tuple(best_compensators(shown)))
    if runset is None and study_tables is not None:
        study_tables, study_missing = None, f'The study side by side: {NO_TRACES}'
    side = (
        None
        if study_tables is None or runset is None
        else compare_study(
            study_tables,
            runset,
            indicators,
            energy,
            summary,
            fidelity,
            source=str(study_tables.path)
            if study not in (None, True)
            else f'{study_tables.path} (the default, {STUDY_RELATIVE_PATH} from the repository)',
        )
    )
    root = directory.resolve()
    tables = report_tables(
        root,
        specs=specs,
        disk=disk,
        summary=summary,
        shown=shown,
        median=median,
        monte_carlo=monte_carlo,
        spreads=spreads,
        energy=energy,
        fidelity=fidelity,
        correlations=correlations,
        indicators=indicators,
        transparency=transparency,
        traces=runset is not None,
    )
    for table in tables:
        write_table(report, table.stem, table.header, table.body)
    write_table(report, BEST_STEM, *summary.best_table())
    if comparison is not None:
        write_table(report, 'comparison', *comparison.table())
    if side is not None:
        write_table(report, 'study_comparison', *side.table())
        sections = [side.render()]
        study_lines = side.summary_lines()
    else:
        sections = [
            (
                f'<section id="study"><h2>The study side by side</h2><p>'
                f'{html.escape(study_missing)}</p></section>',
                ['## The study side by side', '', study_missing, ''],
            )
        ]
        study_lines = [study_missing]

    title = f'FCEV distributed test analysis: {root.name}'
    if runset is not None:
        groups_line = (
            f'Study group set ({", ".join(r.spec.run_id for r in sets["study"])}): 0 ms, '
            'the smallest delay without observer and every delay with the sliding '
            f'observer at λ = {study_lambda:g} 1/s (--study-lambda; default '
            f"{STUDY_LAMBDA_PER_S:g}, the gain of the study's Tables 9-12; the first "
            'compensated run of a delay without that gain).'
        )
    else:
        groups_line = f'Transparency (Kruskal-Wallis, Dunn on the time series): {NO_TRACES}'
    delays = [next(s.delay_label for s in specs if s.delay_s == d) for d in manifest_delays(specs)]
    disk_text = disk_lines(disk, float('nan') if simulated is None else float(simulated))
    if runset is not None:
        intro = (
            f'{len(specs)} runs, reference {reference.run_id}, delays '
            f'{", ".join(delays)}; common grid {runset.span_s[0]:g}–{runset.span_s[1]:g} s '
            f'every {runset.period_s:g} s. Paths are relative to the results directory; every '
            'table is also a CSV and a JSON file beside this report.'
        )
    else:
        intro = (
            f'{len(specs)} runs, reference {reference.run_id}, delays {", ".join(delays)}; '
            'recorded without bags (bags: false), so this report is built from the '
            "manifest's metrics alone. Every table is also a CSV and a JSON file beside "
            'this report.'
        )
    pn_note = (
        'p = ||v − v_i||₂, p_n = ||v − v_i||₂ / ||v_d − v_i||₂ with ||e||₂ = sqrt(∫ e² dt) '
        '(exact for the piecewise-linear interpolant on the common grid); p has the unit of the '
        'signal times √s. p_n < 1: the compensator helps. v_d is the uncompensated run at the '
        'same delay, on the same link (jitter, loss, seed) where there are several.'
    )
    spread_note = (
        f'p_n distribution: per compensator, delay and signal the median and the '
        f"{BAND_PERCENT[0]:g}–{BAND_PERCENT[1]:g} % band of the runs' p_n (numpy.percentile, "
        'linear interpolation); the band is the spread of the runs, not a confidence interval.'
    )
    if runset is not None:
        notes = [
            'Time base: header.stamp of the state topics (sample time), relative to the first '
            f'vehicle state sample; common grid {runset.span_s[0]:g}–{runset.span_s[1]:g} s '
            f'every {runset.period_s:g} s (linear interpolation).',
            pn_note,
            spread_note,
            'Energy: fuel cell and battery output energies are trapezoidal integrals of the '
            'recorded powers; hydrogen is the final cumulative consumption.',
            INDEPENDENCE_CAVEAT,
            groups_line,
            METHOD_NOTE,
        ]
        fidelity_lines = correlation_lines(correlations)
    else:
        notes = [METRICS_NOTE, pn_note, spread_note, f'Oscillation flags: {NO_TRACES}']
        fidelity_lines = [f'Reference-free coupling fidelity: {NO_TRACES}']
    extra = [
        (
            f'p_n distribution over the runs (median, {BAND_PERCENT[0]:g}–{BAND_PERCENT[1]:g} %)',
            distribution_lines(spreads),
        ),
        ("Fidelity without a reference (Spearman's rho with p_n)", fidelity_lines),
        ('The study side by side (Tables 5-15)', study_lines),
        ('Disk used per run', disk_text),
    ]
    page, md = render_page(
        title, intro, summary, figs, tables, comparison, notes, groups_line, extra, sections
    )
    result = AnalysisResult(
        directory,
        report,
        tuple(indicators),
        tuple(energy),
        tuple(transparency),
        comparison,
        summary,
        tuple(fidelity),
        tuple(correlations),
        side,
        tuple(spreads),
        tuple(disk),
    )
    result.html.write_text(page)
    (report / 'report.md').write_text(md)
    return result


def _window(runset: RunSet, window_s: tuple[float, float] | None) -> tuple[float, float]:
    """The time window of the time-series figures, checked against the runs' span."""
    if window_s is None:
        window_s = DEFAULT_WINDOW_S if DEFAULT_WINDOW_S[0] < runset.span_s[1] else runset.span_s
    if not (
        len(window_s) == 2
        and all(math.isfinite(x) for x in window_s)
        and 0 <= window_s[0] < window_s[1]
    ):
        raise ParameterError(
            'window_s', tuple(window_s), 's', 'a pair (start, stop) with 0 <= start < stop'
        )
    if window_s[0] >= runset.span_s[1]:
        raise ParameterError(
            'window_s',
            tuple(window_s),
            's',
            f'inside the common span of the runs [{runset.span_s[0]:g}, {runset.span_s[1]:g}]',
        )
    return window_s

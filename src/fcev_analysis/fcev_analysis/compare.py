# SPDX-License-Identifier: Apache-2.0
"""Comparison of two results directories of the same experiment, run by run.

Made to set a directory written by the live ROS graph (``fcev run``, manifest entries
with ``"engine": "graph"``) beside one written by the offline engine (entries without
``engine``, read as ``offline``), but any two directories of the same layout work.

Notes
-----
For every run id present in both directories (directory *a* is the analysed one and
the baseline, *b* the one given with ``compare``, typically the live graph's):

- energy figures of :func:`fcev_analysis.energy.run_energy` of both, and their relative
  difference ``(x_b - x_a) / |x_a|`` [-] (0 when both are equal, +-inf when only
  ``x_a`` is 0);
- the maximum absolute difference ``max_k |s_b(t_k) - s_a(t_k)|`` of each signal of
  :data:`fcev_analysis.runs.SIGNALS` on the common grid (overlap of both spans, the
  recording period as spacing, linear interpolation), in the signal's unit;
- a verdict: ``identical`` when every difference is exactly 0; ``within 0.1 % / 0.01 m/s``
  when every relative difference is at most :data:`REL_TOL` in magnitude, the vehicle
  speed differs by at most :data:`SPEED_TOL_M_S` and the power and torque signals by at
  most :data:`REL_TOL` times the peak magnitude of the signal in *a*; else ``differs``.

Runs present in one directory only are listed with the verdict ``only in <label>``
and NaN figures. Runs of both directories must be recorded alike: the same recording
period (within 1e-6 relative) and, per common run, the same duration (within 1.5
periods); the same run id must name the same delay, compensator and gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .energy import EnergyRow, run_energy
from .errors import RunSetError
from .runs import REQUEST, SIGNALS, RunSet, load_run_specs, load_runs

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .runs import Run, RunSpec

__all__ = [
    'DIFFERS',
    'ENERGY_QUANTITIES',
    'IDENTICAL',
    'REL_TOL',
    'SPEED_TOL_M_S',
    'WITHIN',
    'Comparison',
    'ComparisonRow',
    'compare_directories',
    'directory_label',
]

#: Relative tolerance of the ``within`` verdict [-] (0.1 %).
REL_TOL = 1e-3
#: Vehicle speed tolerance of the ``within`` verdict [m/s].
SPEED_TOL_M_S = 0.01
IDENTICAL = 'identical'
WITHIN = 'within 0.1 % / 0.01 m/s'
DIFFERS = 'differs'

#: Compared energy figures: EnergyRow field -> short name of its relative difference.
ENERGY_QUANTITIES: dict[str, str] = {
    'hydrogen_g': 'hydrogen',
    'fuel_cell_energy_kj': 'fuel_cell_energy',
    'battery_energy_kj': 'battery_energy',
    'final_soc': 'final_soc',
    'distance_m': 'distance',
}


def _unit_suffix(unit: str) -> str:
    return unit.lower().replace('*', '_').replace('/', '_')


@dataclass(frozen=True)
class ComparisonRow:
    """One run id compared across the two directories.

    Attributes
    ----------
    run_id : str
        Run identifier.
    delay : str
        Delay label, e.g. ``250 ms``.
    config : str
        Compensator label, e.g. ``sliding λ=1``.
    energy_a, energy_b : EnergyRow or None
        Energy figures in directory a and b (None when the run is missing there).
    rel_diff : Mapping[str, float]
        Relative difference ``(x_b - x_a) / |x_a|`` [-] per field of :data:`ENERGY_QUANTITIES`.
    max_abs_diff : Mapping[str, float]
        Maximum absolute difference on the common grid per signal of :data:`SIGNALS`
        [signal unit].
    verdict : str
        :data:`IDENTICAL`, :data:`WITHIN`, :data:`DIFFERS` or ``only in <label>``.
    """

    run_id: str
    delay: str
    config: str
    energy_a: EnergyRow | None
    energy_b: EnergyRow | None
    rel_diff: Mapping[str, float]
    max_abs_diff: Mapping[str, float]
    verdict: str


@dataclass(frozen=True)
class Comparison:
    """Run-by-run comparison of two results directories.

    Attributes
    ----------
    directory_a, directory_b : pathlib.Path
        The analysed directory and the compared one.
    engine_a, engine_b : str
        The ``engine`` of the manifest entries (``offline`` when absent; several values
        joined with ``+``).
    label_a, label_b : str
        Column labels: the engines, suffixed ``1``/``2`` when both are the same.
    mode_a, mode_b : str or None
        Time mode of graph runs (``lockstep``, ``paced``), None for the offline engine.
    rows : tuple[ComparisonRow, ...]
        Runs of a in order, then the runs only in b.
    runset_a, runset_b : RunSet or None
        The common runs as read (None without common runs).
    grid_s : numpy.ndarray
        Common time grid [s] (empty without common runs).
    """

    directory_a: Path
    directory_b: Path
    engine_a: str
    engine_b: str
    label_a: str
    label_b: str
    mode_a: str | None
    mode_b: str | None
    rows: tuple[ComparisonRow, ...]
    runset_a: RunSet | None
    runset_b: RunSet | None
    grid_s: np.ndarray

    @property
    def common(self) -> list[str]:
        """Run ids present in both directories, in the order of a."""
        return [r.run_id for r in self.rows if r.energy_a is not None and r.energy_b is not None]

    def table(self) -> tuple[list[str], list[list[object]]]:
        """Header and rows of ``comparison.csv`` (columns named with the labels)."""
        header = ['run_id', 'delay', 'config']
        for field, short in ENERGY_QUANTITIES.items():
            header += [f'{field}_{self.label_a}', f'{field}_{self.label_b}', f'{short}_rel_diff']
        header += [f'max_abs_diff_{s}_{_unit_suffix(u)}' for s, (_, _, u) in SIGNALS.items()]
        header.append('verdict')
        nan = float('nan')
        body: list[list[object]] = []
        for row in self.rows:
            line: list[object] = [row.run_id, row.delay, row.config]
            for field in ENERGY_QUANTITIES:
                line += [
                    nan if row.energy_a is None else getattr(row.energy_a, field),
                    nan if row.energy_b is None else getattr(row.energy_b, field),
                    row.rel_diff.get(field, nan),
                ]
            line += [row.max_abs_diff.get(s, nan) for s in SIGNALS]
            line.append(row.verdict)
            body.append(line)
        return header, body


def _rel_diff(a: float, b: float) -> float:
    if a == b:
        return 0.0
    if a == 0.0:
        return math.copysign(math.inf, b - a)
    return (b - a) / abs(a)


def directory_label(specs: Sequence[RunSpec]) -> tuple[str, str | None]:
    """``(engine, mode)`` of a directory's runs; several values are joined with ``+``."""
    engines = list(dict.fromkeys(s.engine for s in specs)) or ['offline']
    modes = list(dict.fromkeys(s.mode for s in specs if s.mode is not None))
    return '+'.join(engines), ('+'.join(modes) if modes else None)


def _span_end(run: Run) -> float:
    return float(min(run.time_s(t)[-1] for t in REQUEST))


def _check_compatible(dir_a: Path, dir_b: Path, a: RunSet, b: RunSet) -> None:
    where = f'{dir_a} and {dir_b} cannot be compared'
    if abs(a.period_s - b.period_s) > 1e-6 * a.period_s:
        msg = (
            f'{where}: recording period {a.period_s:g} s in {dir_a}, {b.period_s:g} s in {dir_b} '
            '(both must be recorded at the same period)'
        )
        raise RunSetError(msg)
    for run_a in a.runs:
        run_b = b.by_id[run_a.spec.run_id]
        end_a, end_b = _span_end(run_a), _span_end(run_b)
        if abs(end_a - end_b) > 1.5 * a.period_s:
            msg = (
                f'{where}: run {run_a.spec.run_id} lasts {end_a:g} s in {dir_a}, {end_b:g} s in '
                f'{dir_b} '
                '(runs must cover the same cycle)'
            )
            raise RunSetError(msg)


def _verdict(
    rel: Mapping[str, float], dmax: Mapping[str, float], peak_a: Mapping[str, float]
) -> str:
    if all(v == 0.0 for v in rel.values()) and all(v == 0.0 for v in dmax.values()):
        return IDENTICAL
    ok = all(abs(v) <= REL_TOL for v in rel.values())
    for signal, diff in dmax.items():
        tol = SPEED_TOL_M_S if signal == 'vehicle_speed' else REL_TOL * peak_a[signal]
        ok = ok and diff <= tol
    return WITHIN if ok else DIFFERS


def compare_directories(
    runset_a: RunSet,
    directory_a: str | Path,
    directory_b: str | Path,
    specs_a: Sequence[RunSpec] | None = None,
) -> Comparison:
    """Compare the runs of an analysed run set with those of the same ids in another directory.

    Parameters
    ----------
    runset_a : RunSet
        Runs of the analysed directory (as read by :func:`fcev_analysis.runs.load_runs`).
    directory_a : str or pathlib.Path
        The analysed directory (for labels and messages).
    directory_b : str or pathlib.Path
        Directory to compare with (``manifest.json`` or a run description, and bags).
    specs_a : Sequence[RunSpec] or None
        Run descriptions of a (default those of ``runset_a``).

    Returns
    -------
    Comparison
        One row per run id of either directory.

    Raises
    ------
    RunSetError
        If the directories are recorded differently (period, duration) or a run id names
        different configurations; the message names both directories.
    BagError, TopicError
        If a bag of ``directory_b`` cannot be read.
    """
    dir_a, dir_b = Path(directory_a), Path(directory_b)
    specs_a = list(specs_a) if specs_a is not None else [r.spec for r in runset_a.runs]
    specs_b = load_run_specs(dir_b)
    (engine_a, mode_a), (engine_b, mode_b) = directory_label(specs_a), directory_label(specs_b)
    label_a, label_b = (
        (engine_a, engine_b) if engine_a != engine_b else (f'{engine_a}1', f'{engine_b}2')
    )
    by_b = {s.run_id: s for s in specs_b}
    common = [s for s in specs_a if s.run_id in by_b]
    for spec in common:
        other = by_b[spec.run_id]
        if (spec.delay_s, spec.compensator, spec.lam) != (
            other.delay_s,
            other.compensator,
            other.lam,
        ):
            msg = (
                f'{dir_a} and {dir_b} cannot be compared: run {spec.run_id} is {spec.delay_label} '
                f'{spec.config_label} in {dir_a}, '
                f'{other.delay_label} {other.config_label} in {dir_b}'
            )
            raise RunSetError(msg)
    rows: list[ComparisonRow] = []
    runs_a = runs_b = None
    grid = np.zeros(0)
    if common:
        ids = {s.run_id for s in common}
        runs_a = RunSet(
            tuple(r for r in runset_a.runs if r.spec.run_id in ids),
            runset_a.period_s,
            runset_a.span_s,
        )
        runs_b = load_runs([by_b[s.run_id] for s in common], require_matrix=False)
        _check_compatible(dir_a, dir_b, runs_a, runs_b)
        start = max(runs_a.span_s[0], runs_b.span_s[0])
        stop = min(runs_a.span_s[1], runs_b.span_s[1])
        n = int(np.floor((stop - start) / runs_a.period_s + 1e-9)) + 1
        grid = start + runs_a.period_s * np.arange(n)
    common_ids = {s.run_id for s in common}
    nan_rel: dict[str, float] = {}
    for spec in specs_a:
        if spec.run_id not in common_ids:
            rows.append(
                ComparisonRow(
                    spec.run_id,
                    spec.delay_label,
                    spec.config_label,
                    None,
                    None,
                    nan_rel,
                    {},
                    f'only in {label_a}',
                )
            )
            continue
        run_a, run_b = runs_a.by_id[spec.run_id], runs_b.by_id[spec.run_id]  # type: ignore[union-attr]
        en_a, en_b = run_energy(run_a), run_energy(run_b)
        rel = {f: _rel_diff(getattr(en_a, f), getattr(en_b, f)) for f in ENERGY_QUANTITIES}
        dmax, peak_a = {}, {}
        for signal in SIGNALS:
            sig_a = runs_a.resampled(run_a, signal, grid)  # type: ignore[union-attr]
            sig_b = runs_b.resampled(run_b, signal, grid)  # type: ignore[union-attr]
            dmax[signal] = float(np.max(np.abs(sig_b - sig_a)))
            peak_a[signal] = float(np.max(np.abs(sig_a)))
        rows.append(
            ComparisonRow(
                spec.run_id,
                spec.delay_label,
                spec.config_label,
                en_a,
                en_b,
                rel,
                dmax,
                _verdict(rel, dmax, peak_a),
            )
        )
    ids_a = {s.run_id for s in specs_a}
    rows += [
        ComparisonRow(
            s.run_id, s.delay_label, s.config_label, None, None, nan_rel, {}, f'only in {label_b}'
        )
        for s in specs_b
        if s.run_id not in ids_a
    ]
    return Comparison(
        dir_a,
        dir_b,
        engine_a,
        engine_b,
        label_a,
        label_b,
        mode_a,
        mode_b,
        tuple(rows),
        runs_a,
        runs_b,
        grid,
    )

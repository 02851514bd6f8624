# SPDX-License-Identifier: Apache-2.0
"""The study side by side: its published Tables 5-15 beside this platform's numbers.

The study this platform reproduces published ``p_n`` (Tables 5-8), pairwise comparisons
of the study group set (Tables 9-12) and energies (Tables 13-15). Its numbers are kept in
a YAML file outside the repository (:func:`fcev_analysis.defaults.default_study_path`,
layout in :func:`load_study`). They are the study's results, never targets: nothing is
tuned toward them. :func:`compare_study` puts every cell beside ours, with the difference, a verdict
by a stated rule and, where they disagree, the reason with the evidence from our runs.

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

import html
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from scipy import stats

from .errors import StudyFileError
from .runs import SIGNALS
from .transparency import ALPHA, transparency_test

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .coupling_fidelity import FidelityRow
    from .energy import EnergyRow
    from .findings import Findings, RunCheck
    from .indicators import IndicatorRow
    from .runs import Run, RunSet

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

#: Length of the study's drive cycle (WLTP, the WLTC class 3b of 1800 s) [s].
STUDY_CYCLE_S = 1800.0

#: ``p_n`` cells agree when ours is within this of the study's [-] (the study prints two
#: decimals; 0.05 is five times its last digit).
P_N_AGREE_ABS = 0.05
#: Mean differences agree within this many standard errors of their difference [-].
MEAN_DIFF_AGREE_SE = 2.0
#: Standard errors agree within this relative difference [-].
SE_AGREE_REL = 0.10
#: Energy and hydrogen cells agree within this relative difference [-] (the findings'
#: ``ENERGY_REL_TOL`` for a run far off in energy).
ENERGY_AGREE_REL = 0.05

#: Density of normal hydrogen at 35 MPa and 15 °C [kg/m^3] (Leachman et al. 2009).
H2_DENSITY_35MPA_KG_PER_M3 = 23.99
#: One US gallon [m^3].
US_GALLON_M3 = 3.785411784e-3
#: Lower heating value of hydrogen [J/kg] (the value of the study and of our fuel cell
#: model, docs/models.md).
H2_LHV_J_PER_KG = 1.2e8
#: Hydrogen units the file may name, and grams per unit (``gal``: the reading above).
_HYDROGEN_G_PER_UNIT = {
    'g': 1.0,
    'kg': 1000.0,
    'gal': H2_DENSITY_35MPA_KG_PER_M3 * US_GALLON_M3 * 1000.0,
}

#: The coupling field that drives each compared signal at the receiving site: site 1's
#: driver follows the vehicle speed it receives, its energy management the power request;
#: site 2's motors follow the torque demand (docs/models.md).
DRIVING_COUPLING = {
    'vehicle_speed': 'vehicle_speed',
    'fuel_cell_power': 'power_request',
    'battery_power': 'power_request',
    'motor_torque': 'torque_demand',
}

#: Tables 13-15: file key -> (quantity, the EnergyRow field of our value).
ENERGY_QUANTITIES = {
    'hydrogen': ('hydrogen', 'hydrogen_g'),
    'fuel_cell_energy_kj': ('fuel cell energy', 'fuel_cell_energy_kj'),
    'battery_energy_kj': ('battery energy', 'battery_energy_kj'),
}

AGREES = 'agrees'
DIFFERS = 'differs'
NO_RUN = 'no run'
OTHER_SPAN = 'other span'

#: The report's groups of tables: title and table numbers.
_TABLE_GROUPS = (
    ('Tables 5-8: p_n', range(5, 9)),
    ('Tables 9-12: pairwise comparisons of the study group set', range(9, 13)),
    ('Tables 13-15: hydrogen and energies', range(13, 16)),
)
#: Columns of Tables 9-12, in the file's order.
_PAIR_COLUMNS = ('mean difference', 'standard error', 'p')
_TOP_KEYS = (
    'delays_ms',
    'lambdas_per_s',
    'p_n',
    'transparency_lambda_per_s',
    'transparency',
    'hydrogen_published_unit',
    *ENERGY_QUANTITIES,
)
_GROUP = re.compile(r'^(\d+(?:\.\d+)?)ms(_obs)?$')


def _parse_group(name: str) -> tuple[float, bool] | None:
    """``(delay [ms], with observer)`` of a group ``0ms``, ``Nms`` or ``Nms_obs``, else None."""
    match = _GROUP.match(name)
    return (float(match.group(1)), bool(match.group(2))) if match else None


@dataclass(frozen=True)
class StudyTables:
    """The study's Tables 5-15 as read from its file (layout in :func:`load_study`)."""

    path: Path
    delays_ms: tuple[float, ...]
    lambdas: tuple[float, ...]
    p_n: Mapping[str, np.ndarray]
    transparency_lambda: float
    transparency: Mapping[str, Mapping[str, tuple[float, float, float]]]
    hydrogen_unit: str
    energy: Mapping[str, np.ndarray]

    @property
    def groups(self) -> tuple[str, ...]:
        """The group names of Tables 9-12, in order of first appearance."""
        names = [
            g for pairs in self.transparency.values() for pair in pairs for g in pair.split('-')
        ]
        return tuple(dict.fromkeys(names))

    @property
    def n_cells(self) -> int:
        """Number of cells of Tables 5-15."""
        pn = sum(m.size for m in self.p_n.values())
        pairs = sum(len(p) for p in self.transparency.values()) * len(_PAIR_COLUMNS)
        return pn + pairs + sum(m.size for m in self.energy.values())


@dataclass(frozen=True)
class StudyCell:
    """One cell of the study's tables beside ours.

    ``difference = ours - study`` in ``unit``; ``relative = difference / |study|`` [-];
    ``verdict`` one of ``agrees``, ``differs``, ``no run``, ``other span``; ``reason`` a
    short category of the explanation, ``explanation`` the evidence in words and numbers;
    ``runs`` our run ids behind the value.
    """

    table: str
    quantity: str
    row: str
    column: str
    unit: str
    ours: float
    study: float
    difference: float
    relative: float
    verdict: str
    reason: str
    explanation: str
    runs: str


def _table_number(table: str) -> int:
    """``5`` of ``Table 5``."""
    return int(table.split()[1])


def _fmt(value: float, digits: int = 4) -> str:
    if not isinstance(value, float):
        return str(value)
    return 'NaN' if math.isnan(value) else f'{value:.{digits}g}'


@dataclass(frozen=True)
class StudyComparison:
    """Every cell of the study's tables beside ours, with the notes of the comparison."""

    source: str
    cells: tuple[StudyCell, ...]
    notes: tuple[str, ...]

    def table(self) -> tuple[list[str], list[list[object]]]:
        """Header and rows (every :class:`StudyCell` field)."""
        header = [
            'table',
            'quantity',
            'row',
            'column',
            'unit',
            'ours',
            'study',
            'difference',
            'relative',
            'verdict',
            'reason',
            'explanation',
            'runs',
        ]
        body = [
            [
                c.table,
                c.quantity,
                c.row,
                c.column,
                c.unit,
                c.ours,
                c.study,
                c.difference,
                c.relative,
                c.verdict,
                c.reason,
                c.explanation,
                c.runs,
            ]
            for c in self.cells
        ]
        return header, body

    def summary_lines(self) -> list[str]:
        """Counts per group of tables and the reasons of the disagreements."""
        lines = []
        for name, numbers in _TABLE_GROUPS:
            cells = [c for c in self.cells if _table_number(c.table) in numbers]
            counts = {
                v: sum(c.verdict == v for c in cells) for v in (AGREES, DIFFERS, NO_RUN, OTHER_SPAN)
            }
            words = {
                AGREES: 'agree',
                DIFFERS: 'differ',
                NO_RUN: 'without a run',
                OTHER_SPAN: 'over another span',
            }
            text = ', '.join(f'{n} {words[v]}' for v, n in counts.items() if n)
            reasons: dict[str, int] = {}
            for c in cells:
                if c.verdict == DIFFERS:
                    reasons[c.reason] = reasons.get(c.reason, 0) + 1
            why = '; '.join(f'{r} ({n})' for r, n in sorted(reasons.items(), key=lambda x: -x[1]))
            lines.append(
                f'{name}: {len(cells)} cells, {text}' + (f'. Disagreements: {why}.' if why else '.')
            )
        return lines

    def render(self) -> tuple[str, list[str]]:
        """The report section as HTML and as Markdown lines (tables per group of tables)."""
        header, body = self.table()
        show = [i for i, h in enumerate(header) if h not in ('reason', 'runs')]
        parts = [
            '<section id="study"><h2>The study side by side</h2>',
            '<ul>' + ''.join(f'<li>{html.escape(n)}</li>' for n in self.notes) + '</ul>',
            '<ul>' + ''.join(f'<li>{html.escape(n)}</li>' for n in self.summary_lines()) + '</ul>',
        ]
        md = [
            '## The study side by side',
            '',
            *[f'- {n}' for n in self.notes],
            '',
            *[f'- {n}' for n in self.summary_lines()],
            '',
        ]
        for title, numbers in _TABLE_GROUPS:
            rows = [r for r in body if _table_number(str(r[0])) in numbers]
            if not rows:
                continue
            head = ''.join(f'<th>{html.escape(header[i])}</th>' for i in show)
            cells = ''.join(
                '<tr>'
                + ''.join(
                    f'<td class="text">{html.escape(_fmt(r[i]))}</td>'
                    if header[i] == 'explanation'
                    else f'<td>{html.escape(_fmt(r[i]))}</td>'
                    for i in show
                )
                + '</tr>'
                for r in rows
            )
            parts.append(
                f'<h3>{html.escape(title)}</h3><table class="study"><tr>{head}</tr>{cells}</table>'
            )
            md += [
                f'### {title}',
                '',
                '| ' + ' | '.join(header[i] for i in show) + ' |',
                '|' + '---|' * len(show),
            ]
            md += [
                '| ' + ' | '.join(_fmt(r[i]).replace('|', '/') for i in show) + ' |' for r in rows
            ]
            md.append('')
        parts.append(
            '<p class="files">CSV: study_comparison.csv, JSON: study_comparison.json</p></section>'
        )
        md += ['CSV: `study_comparison.csv`, JSON: `study_comparison.json`', '']
        return '\n'.join(parts), md


# ------------------------------------------------------------------------- the file


def _number(path: Path, key: str, value: object, low: float = -math.inf) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < low
    ):
        bound = '' if low == -math.inf else f' >= {low:g}'
        raise StudyFileError(str(path), f'{key} = {value!r}: must be a finite number{bound}')
    return float(value)


def _matrix(path: Path, key: str, value: object, rows: int, cols: int, what: str) -> np.ndarray:
    shape = f'a list of {rows} rows ({what}) of {cols} numbers (one per delay)'
    if not isinstance(value, list) or len(value) != rows:
        raise StudyFileError(str(path), f'{key}: must be {shape}, got {value!r}')
    out = np.empty((rows, cols))
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != cols:
            raise StudyFileError(
                str(path),
                f'{key}[{i}]: must be a list of {cols} numbers (one per delay), got {row!r}',
            )
        for j, x in enumerate(row):
            out[i, j] = _number(path, f'{key}[{i}][{j}]', x, 0.0)
    return out


def _signals(path: Path, key: str, value: object) -> dict[str, object]:
    if not isinstance(value, dict) or set(value) != set(SIGNALS):
        got = sorted(value) if isinstance(value, dict) else value
        raise StudyFileError(
            str(path), f'{key}: must map each of {", ".join(SIGNALS)} to its table, got {got!r}'
        )
    return {s: value[s] for s in SIGNALS}


def load_study(path: str | Path) -> StudyTables:
    """Read and validate the study's file.

    Layout (YAML)::

        delays_ms: [250, 400, 500]            # columns of Tables 5-8 and 13-15 [ms]
        lambdas_per_s: [0.5, 1.0, 1.5]        # rows of Tables 5-8 [1/s]
        p_n: {vehicle_speed: [[...], ...], fuel_cell_power: ..., battery_power: ...,
              motor_torque: ...}              # one row per lambda, one value per delay
        transparency_lambda_per_s: 0.5        # observer gain of Tables 9-12 [1/s]
        transparency:                         # per signal, pair "A-B" -> [mean difference,
          vehicle_speed: {0ms-250ms: [0.00092, 0.03336, 1.0], ...}  # standard error, p]
        hydrogen_published_unit: gal          # g, kg or gal
        hydrogen: [[...], ...]                # rows: no observer, then one per lambda
        fuel_cell_energy_kj: [[...], ...]
        battery_energy_kj: [[...], ...]

    Group names of the pairs: ``0ms`` (no delay), ``Nms`` (N ms without observer),
    ``Nms_obs`` (N ms with the observer); N = 0 or one of ``delays_ms``.

    Raises
    ------
    StudyFileError
        The file is missing, cannot be parsed, or a key is missing, unknown or of the
        wrong shape (the message names the file and the key).
    """
    path = Path(path)
    if not path.is_file():
        raise StudyFileError(str(path), 'does not exist')
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise StudyFileError(str(path), f'cannot be parsed: {err}'.replace('\n', ' ')) from None
    if not isinstance(data, dict):
        raise StudyFileError(str(path), f'must be a mapping with the keys {", ".join(_TOP_KEYS)}')
    for key in _TOP_KEYS:
        if key not in data:
            raise StudyFileError(str(path), f'{key}: missing')
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise StudyFileError(str(path), f'{unknown[0]}: unknown key (keys: {", ".join(_TOP_KEYS)})')
    axes = {}
    for key in ('delays_ms', 'lambdas_per_s'):
        value = data[key]
        if not isinstance(value, list) or not value:
            raise StudyFileError(str(path), f'{key}: must be a non-empty list of numbers > 0')
        nums = [_number(path, f'{key}[{i}]', x, 0.0) for i, x in enumerate(value)]
        if 0.0 in nums or nums != sorted(set(nums)):
            raise StudyFileError(str(path), f'{key} = {value!r}: must be increasing numbers > 0')
        axes[key] = tuple(nums)
    delays, lambdas = axes['delays_ms'], axes['lambdas_per_s']
    p_n = {
        s: _matrix(path, f'p_n.{s}', m, len(lambdas), len(delays), 'one per lambda')
        for s, m in _signals(path, 'p_n', data['p_n']).items()
    }
    lam_t = _number(path, 'transparency_lambda_per_s', data['transparency_lambda_per_s'], 0.0)
    transparency: dict[str, dict[str, tuple[float, float, float]]] = {}
    for signal, pairs in _signals(path, 'transparency', data['transparency']).items():
        key = f'transparency.{signal}'
        if not isinstance(pairs, dict) or not pairs:
            raise StudyFileError(
                str(path), f'{key}: must map pairs "A-B" to [mean difference, standard error, p]'
            )
        transparency[signal] = {}
        for pair, cells in pairs.items():
            names = str(pair).split('-')
            parsed = [_parse_group(g) for g in names]
            bad = [
                g
                for g, x in zip(names, parsed, strict=True)
                if x is None or x[0] not in (0.0, *delays)
            ]
            if len(names) != 2 or bad or names[0] == names[1]:
                raise StudyFileError(
                    str(path),
                    f'{key}.{pair}: must name two different groups '
                    '"0ms", "Nms" or "Nms_obs" with N in delays_ms',
                )
            if not isinstance(cells, list) or len(cells) != len(_PAIR_COLUMNS):
                raise StudyFileError(
                    str(path),
                    f'{key}.{pair}: must be [mean difference, standard error, p], got {cells!r}',
                )
            diff = _number(path, f'{key}.{pair}[0]', cells[0])
            se = _number(path, f'{key}.{pair}[1]', cells[1], 0.0)
            p = _number(path, f'{key}.{pair}[2]', cells[2], 0.0)
            if p > 1:
                raise StudyFileError(
                    str(path), f'{key}.{pair}[2] = {p!r}: must be a p value in [0, 1]'
                )
            transparency[signal][str(pair)] = (diff, se, p)
    unit = data['hydrogen_published_unit']
    if unit not in _HYDROGEN_G_PER_UNIT:
        raise StudyFileError(
            str(path),
            f'hydrogen_published_unit = {unit!r}: must be one of {", ".join(_HYDROGEN_G_PER_UNIT)}',
        )
    energy = {
        key: _matrix(
            path, key, data[key], 1 + len(lambdas), len(delays), 'no observer, then one per lambda'
        )
        for key in ENERGY_QUANTITIES
    }
    return StudyTables(path, delays, lambdas, p_n, lam_t, transparency, unit, energy)


# ----------------------------------------------------------------- statistics


def group_statistics(samples: Sequence[np.ndarray]) -> tuple[np.ndarray, float, np.ndarray]:
    """Group means, within-group mean square and sizes of a one-way layout.

    Returns
    -------
    tuple
        ``means`` [unit], ``MSE = sum_g sum_i (x_gi - mean_g)^2 / (N - k)`` [unit^2] and
        ``sizes``.
    """
    arrays = [np.asarray(s, dtype=float) for s in samples]
    sizes = np.array([len(a) for a in arrays])
    means = np.array([a.mean() for a in arrays])
    ss = sum(float(np.sum((a - m) ** 2)) for a, m in zip(arrays, means, strict=True))
    return means, ss / (int(sizes.sum()) - len(arrays)), sizes


def tukey_p(diff: float, se: float, k: int, df: float) -> float:
    """Tukey-Kramer p of one pair: ``P(Q_{k, df} > sqrt(2) |diff| / se)``.

    Parameters
    ----------
    diff : float
        Mean difference [unit].
    se : float
        Its standard error ``sqrt(MSE (1/n_a + 1/n_b))`` [unit].
    k : int
        Number of groups of the layout (>= 2).
    df : float
        Degrees of freedom of ``MSE``, ``N - k``.

    Returns
    -------
    float
        p [-]; 1 for ``diff = 0``, 0 for ``se = 0`` and ``diff != 0``.
    """
    if diff == 0:
        return 1.0
    if se == 0:
        return 0.0
    return float(stats.studentized_range.sf(math.sqrt(2.0) * abs(diff) / se, k, df))


# ---------------------------------------------------------------- our values


@dataclass(frozen=True)
class _Ours:
    """Our results, indexed for the comparison."""

    runset: RunSet
    p_n: Mapping[tuple[str, str], float]
    energy: Mapping[str, EnergyRow]
    checks: Mapping[str, RunCheck]
    fidelity: Mapping[str, FidelityRow]

    def run(self, delay_ms: float, compensator: str, lam: float | None = None) -> Run | None:
        delay = delay_ms / 1000.0
        for run in self.runset.runs:
            spec = run.spec
            if (
                math.isclose(spec.delay_s[0], delay, abs_tol=1e-9)
                and math.isclose(spec.delay_s[1], delay, abs_tol=1e-9)
                and spec.compensator == compensator
                and (lam is None or (spec.lam is not None and math.isclose(spec.lam, lam)))
            ):
                return run
        return None

    def group(self, name: str, lam: float) -> Run | None:
        delay, observed = _parse_group(name) or (math.nan, False)
        if delay == 0:
            return self.runset.reference
        return self.run(delay, 'sliding', lam) if observed else self.run(delay, 'none')

    def flagged(self, run_id: str) -> str:
        """Why our run is flagged (findings), or ''."""
        check = self.checks.get(run_id)
        if check is None or not check.flags:
            return ''
        ref = self.energy[self.runset.reference.spec.run_id]
        parts = []
        if 'oscillating' in check.flags:
            parts.append(
                f'oscillates at {check.oscillation_hz:.2f} Hz (RMS '
                f'{check.oscillation_fraction:.2f} × the reference battery power RMS)'
            )
        if 'energy' in check.flags:
            parts.append(f'source energy {100 * check.source_energy_rel:+.0f} %')
        if 'SOC' in check.flags:
            parts.append(
                f'final SOC {self.energy[run_id].final_soc:.2f} against {ref.final_soc:.2f} at 0 ms'
            )
        if 'p_n large' in check.flags:
            parts.append(f'p_n {check.max_p_n:.2f} on {check.max_p_n_signal}')
        return f'our run {run_id} ' + ', '.join(parts)


def _rel(diff: float, study: float) -> float:
    return diff / abs(study) if study != 0 else float('nan')


def _cell(
    table: str,
    quantity: str,
    row: str,
    column: str,
    unit: str,
    ours: float,
    study: float,
    agree: bool | None,
    reason: str,
    why: str,
    runs: str,
    span_ok: bool,
) -> StudyCell:
    if math.isnan(ours):
        verdict = NO_RUN
    elif not span_ok:
        verdict = OTHER_SPAN
    else:
        verdict = AGREES if agree else DIFFERS
    if verdict == AGREES:
        reason = ''
    diff = ours - study
    return StudyCell(
        table,
        quantity,
        row,
        column,
        unit,
        ours,
        study,
        diff,
        _rel(diff, study),
        verdict,
        reason,
        why,
        runs,
    )


def _p_n_cells(study: StudyTables, ours: _Ours, span_ok: bool) -> list[StudyCell]:
    cells = []
    for t, signal in enumerate(SIGNALS):
        table = f'Table {5 + t}'
        for i, lam in enumerate(study.lambdas):
            for j, delay in enumerate(study.delays_ms):
                value = float(study.p_n[signal][i, j])
                run = ours.run(delay, 'sliding', lam)
                row, column = f'sliding λ={lam:g}', f'{delay:g} ms'
                if run is None:
                    why = f'no sliding run with λ = {lam:g} at {delay:g} ms in this directory'
                    cells.append(
                        _cell(
                            table,
                            f'p_n {signal}',
                            row,
                            column,
                            '-',
                            float('nan'),
                            value,
                            None,
                            '',
                            why,
                            '',
                            span_ok,
                        )
                    )
                    continue
                rid = run.spec.run_id
                mine = ours.p_n.get((rid, signal), float('nan'))
                agree = abs(mine - value) <= P_N_AGREE_ABS
                reason, why = _p_n_reason(study, ours, signal, rid, mine, value, lam, j)
                if agree and span_ok:
                    why = f'within ±{P_N_AGREE_ABS:g}; {why}'
                cells.append(
                    _cell(
                        table,
                        f'p_n {signal}',
                        row,
                        column,
                        '-',
                        mine,
                        value,
                        agree,
                        reason,
                        why,
                        rid,
                        span_ok,
                    )
                )
    return cells


def _p_n_reason(
    study: StudyTables,
    ours: _Ours,
    signal: str,
    rid: str,
    mine: float,
    value: float,
    lam: float,
    j: int,
) -> tuple[str, str]:
    """Category and evidence of one p_n cell (rules in the order they are tried)."""
    delay = study.delays_ms[j]
    parts = []
    flag = ours.flagged(rid)
    oscillates = 'oscillates' in flag
    if oscillates:
        parts.append(
            f'{flag}, although λ·t_d = {lam * delay / 1000:.2f} lies in the observer '
            "error system's stable range (below π/2): the loop around the observer is "
            'unstable, not the observer alone'
        )
    elif mine > 1 >= value:
        parts.append(
            'our observer makes this signal worse than no compensation (p_n > 1), the '
            "study's does not"
        )
    elif mine < value:
        parts.append("our observer brings the signal closer to the reference than the study's")
    else:
        parts.append("our observer helps this signal less than the study's")
    coupling = DRIVING_COUPLING[signal]
    plain = ours.run(delay, 'none')
    fid = ours.fidelity.get(rid)
    fid0 = ours.fidelity.get(plain.spec.run_id) if plain is not None else None
    if fid is not None and fid0 is not None:
        parts.append(
            f'reference-free coupling error of {coupling} (normalised RMS): '
            f'{fid.nrms[coupling]:.3f} with the observer, {fid0.nrms[coupling]:.3f} '
            'without'
        )
    column = study.p_n[signal][:, j]
    constant = len(column) > 1 and np.ptp(column) == 0
    if constant:
        mine_col = [
            ours.p_n.get((r.spec.run_id, signal), float('nan'))
            for r in (ours.run(delay, 'sliding', x) for x in study.lambdas)
            if r is not None
        ]
        parts.append(
            f"the study's p_n is {value:.2f} for every λ at {delay:g} ms, although the "
            f'gain shapes the estimate; ours spans {min(mine_col):.2f} to '
            f'{max(mine_col):.2f}'
        )
    elif abs(value - 1.0) <= 0.01:
        parts.append(
            f"the study's {value:.2f} says its observer left the signal as it was "
            'without compensation'
        )
    if oscillates:
        reason = 'our closed loop oscillates'
    elif constant:
        reason = 'study value independent of λ'
    elif mine > 1 >= value:
        reason = 'our observer worsens the signal'
    else:
        reason = 'our observer helps more' if mine < value else 'our observer helps less'
    return reason, '; '.join(parts) + '.'


@dataclass(frozen=True)
class _PairStats:
    """Our statistics of one signal over the study group set (available groups only)."""

    names: tuple[str, ...]
    runs: Mapping[str, str]
    means: Mapping[str, float]
    sizes: Mapping[str, int]
    mse: float
    df: float
    k: int
    dunn: Mapping[tuple[str, str], tuple[float, float]]

    def pair(self, a: str, b: str) -> tuple[float, float]:
        diff = self.means[a] - self.means[b]
        se = math.sqrt(self.mse * (1.0 / self.sizes[a] + 1.0 / self.sizes[b]))
        return diff, se


def _pair_stats(study: StudyTables, ours: _Ours) -> dict[str, _PairStats]:
    found = {g: ours.group(g, study.transparency_lambda) for g in study.groups}
    runs = {g: r for g, r in found.items() if r is not None}
    names = tuple(runs)
    ids = {g: r.spec.run_id for g, r in runs.items()}
    out: dict[str, _PairStats] = {}
    if len(names) < 2:
        return out
    grid = ours.runset.grid()
    for signal in SIGNALS:
        samples = [ours.runset.resampled(runs[g], signal, grid) for g in names]
        means, mse, sizes = group_statistics(samples)
        dunn: dict[tuple[str, str], tuple[float, float]] = {}
        for thin in (False, True):
            res = transparency_test(samples, names, signal, 'study', ours.runset.period_s, thin)
            for p in res.pairs:
                prev = dunn.get((p.group_a, p.group_b), (float('nan'), float('nan')))
                dunn[(p.group_a, p.group_b)] = (
                    (prev[0], p.p_adjusted) if thin else (p.p_adjusted, prev[1])
                )
        out[signal] = _PairStats(
            names,
            ids,
            dict(zip(names, means.tolist(), strict=True)),
            dict(zip(names, sizes.tolist(), strict=True)),
            mse,
            float(sizes.sum() - len(names)),
            len(names),
            dunn,
        )
    return out


def _change_percent(value: float, base: float) -> float:
    """``100 (value / base - 1)`` [%], NaN where the base is 0 (a run that did not move)."""
    return 100.0 * (value / base - 1.0) if base != 0 else float('nan')


def _implied_samples(study: StudyTables, stats_: Mapping[str, _PairStats]) -> float:
    """The study's samples per group from its speed SE and our speed spread (module notes)."""
    speed = stats_.get('vehicle_speed')
    ses = [c[1] for c in study.transparency['vehicle_speed'].values()]
    if speed is None or not ses or min(ses) <= 0 or not speed.mse > 0:
        return float('nan')  # no speed spread (a car at rest): nothing to infer
    return 2.0 * speed.mse / float(np.median(ses)) ** 2


def _transparency_cells(study: StudyTables, ours: _Ours, span_ok: bool) -> list[StudyCell]:
    pstats = _pair_stats(study, ours)
    n_study = _implied_samples(study, pstats)
    cells = []
    for t, signal in enumerate(SIGNALS):
        table = f'Table {9 + t}'
        st = pstats.get(signal)
        for pair, published in study.transparency[signal].items():
            label = f'{signal}: {{}} (observer λ = {study.transparency_lambda:g} 1/s)'
            missing = [g for g in pair.split('-') if st is None or g not in st.means]
            if missing:
                why = f'no run for group {missing[0]} in this directory'
                cells += [
                    _cell(
                        table,
                        label.format(col),
                        pair,
                        col,
                        '-' if col == 'p' else SIGNALS[signal][2],
                        float('nan'),
                        value,
                        None,
                        '',
                        why,
                        '',
                        span_ok,
                    )
                    for col, value in zip(_PAIR_COLUMNS, published, strict=True)
                ]
                continue
            cells += _pair_cells(study, ours, st, signal, pair, n_study, span_ok, table, label)
    return cells


def _pair_cells(
    study: StudyTables,
    ours: _Ours,
    st: _PairStats,
    signal: str,
    pair: str,
    n_study: float,
    span_ok: bool,
    table: str,
    label: str,
) -> list[StudyCell]:
    """The three cells of one pair: mean difference, standard error, p (module notes)."""
    s_diff, s_se, s_p = study.transparency[signal][pair]
    unit = SIGNALS[signal][2]
    span = ours.runset.span_s[1] - ours.runset.span_s[0]
    a, b = pair.split('-')
    diff, se = st.pair(a, b)
    s_p_ours = math.sqrt(st.mse)
    runs = f'{st.runs[a]} vs {st.runs[b]}'
    flags = [f for f in (ours.flagged(st.runs[g]) for g in (a, b)) if f]
    if not se > 0:
        why = f'our {signal} has no spread in {runs} (e.g. a car at rest): no test to compare'
        return [
            _cell(
                table,
                label.format(col),
                pair,
                col,
                '-' if col == 'p' else unit,
                float('nan'),
                value,
                None,
                '',
                why,
                runs,
                span_ok,
            )
            for col, value in zip(_PAIR_COLUMNS, (s_diff, s_se, s_p), strict=True)
        ]
    cells = []

    # mean difference
    agree = abs(diff - s_diff) <= MEAN_DIFF_AGREE_SE * math.hypot(se, s_se)
    parts = [f'our group means {st.means[a]:.4g} ({a}) and {st.means[b]:.4g} ({b}) {unit}']
    reason = 'model difference'
    if unit == 'W':
        parts.append(
            f'a mean power difference is an energy difference over the cycle: ours × '
            f"{span:.0f} s = {diff * span / 1000:.4g} kJ, the study's × "
            f'{STUDY_CYCLE_S:g} s = {s_diff * STUDY_CYCLE_S / 1000:.4g} kJ'
        )
        check = _study_energy_check(study, signal, a, b, s_diff)
        if check is not None:
            parts.append(check[1])
            if check[0]:
                reason = 'study inconsistent with its energy tables'
    repeat = _repeated_in_study(study, signal, pair, 0)
    if repeat:
        parts.append(repeat)
        reason = 'study repeats another table'
    parts += flags
    if any('oscillates' in f for f in flags):
        reason = 'our closed loop oscillates'
    why = (
        (
            f'within {MEAN_DIFF_AGREE_SE:g} standard errors of the difference '
            f'({MEAN_DIFF_AGREE_SE * math.hypot(se, s_se):.3g} {unit}); '
            if agree and span_ok
            else ''
        )
        + '; '.join(parts)
        + '.'
    )
    cells.append(
        _cell(
            table,
            label.format('mean difference'),
            pair,
            'mean difference',
            unit,
            diff,
            s_diff,
            agree,
            reason,
            why,
            runs,
            span_ok,
        )
    )

    # standard error
    agree = abs(se - s_se) <= SE_AGREE_REL * s_se
    parts = [
        f'SE = s_p·sqrt(1/n_a + 1/n_b): ours s_p = {s_p_ours:.4g} {unit}, n = '
        f'{st.sizes[a]} samples per group on our {ours.runset.period_s:g} s grid'
    ]
    reason = 'model difference'
    if math.isfinite(n_study):
        if signal == 'vehicle_speed':
            reason = 'sampling step'
            parts.append(
                f"the drive cycle fixes the speed's spread, so the study's SE means "
                f'n ≈ {n_study:.0f} samples per group, a step of '
                f'{STUDY_CYCLE_S / n_study:.3g} s over {STUDY_CYCLE_S:g} s'
            )
        else:
            s_study = s_se * math.sqrt(n_study / 2.0)
            reason = 'sampling step and signal spread'
            parts.append(
                f"at the study's n ≈ {n_study:.0f} (from its speed SE) its SE means "
                f's_p = {s_study:.4g} {unit}, ours is {s_p_ours:.4g} {unit} '
                f'({100 * (s_p_ours / s_study - 1):+.0f} %): the signal spreads '
                'differently in the two models'
            )
    why = (
        (f'within {100 * SE_AGREE_REL:g} %; ' if agree and span_ok else '') + '; '.join(parts) + '.'
    )
    cells.append(
        _cell(
            table,
            label.format('standard error'),
            pair,
            'standard error',
            unit,
            se,
            s_se,
            agree,
            reason,
            why,
            runs,
            span_ok,
        )
    )

    # p
    p = tukey_p(diff, se, st.k, st.df)
    agree = (p < ALPHA) == (s_p < ALPHA)
    k_study = len(study.groups)
    ratio = abs(s_diff) / s_se if s_se else math.inf
    parts = [
        f"Tukey's HSD on the study's own mean difference and SE (k = {k_study}) gives "
        f'p = {tukey_p(s_diff, s_se, k_study, math.inf):.4f}, the published {s_p:.3f}',
        f"|difference|/SE: ours {abs(diff) / se:.2f}, the study's {ratio:.2f}",
    ]
    reason = 'model difference'
    if math.isfinite(n_study):
        p_at_n = tukey_p(diff, se * math.sqrt(st.sizes[a] / n_study), st.k, math.inf)
        parts.append(
            f"our difference and spread at the study's n ≈ {n_study:.0f} would give "
            f'p = {p_at_n:.3g}'
        )
        if (p_at_n < ALPHA) == (s_p < ALPHA):
            reason = 'sample count'
    d_all, d_thin = st.dunn.get((a, b), (float('nan'), float('nan')))
    parts.append(
        f'Dunn (Bonferroni, ranks): p = {_fmt(d_all, 3)} on all samples, '
        f'{_fmt(d_thin, 3)} on one sample per decorrelation time'
    )
    side = 'below' if p < ALPHA else 'at or above'
    why = (f'both {side} {ALPHA:g}; ' if agree and span_ok else '') + '; '.join(parts) + '.'
    cells.append(
        _cell(table, label.format('p'), pair, 'p', '-', p, s_p, agree, reason, why, runs, span_ok)
    )
    return cells


def _repeated_in_study(study: StudyTables, signal: str, pair: str, column: int) -> str:
    """The study's cell repeats the same cell of another signal's table to every digit."""
    value = study.transparency[signal][pair][column]
    for t, other in enumerate(SIGNALS):
        if other == signal or pair not in study.transparency[other] or value == 0:
            continue
        if study.transparency[other][pair][column] == value:
            return f"the study's value repeats Table {9 + t}'s ({other}) to every printed digit"
    return ''


def _study_energy_check(
    study: StudyTables, signal: str, a: str, b: str, s_diff: float
) -> tuple[bool, str] | None:
    """Compare the study's mean power difference x cycle with its own energy tables."""
    key = {'fuel_cell_power': 'fuel_cell_energy_kj', 'battery_power': 'battery_energy_kj'}.get(
        signal
    )
    cells = []
    for g in (a, b):
        delay, observed = _parse_group(g) or (math.nan, False)
        if key is None or delay == 0 or delay not in study.delays_ms:
            return None
        lam = study.transparency_lambda
        if observed and lam not in study.lambdas:
            return None
        row = 1 + study.lambdas.index(lam) if observed else 0
        cells.append(float(study.energy[key][row, study.delays_ms.index(delay)]))
    table_diff = cells[0] - cells[1]
    from_means = s_diff * STUDY_CYCLE_S / 1000.0
    off = abs(from_means - table_diff) > max(0.05 * abs(table_diff), 5.0)
    name = 'Table 14' if key == 'fuel_cell_energy_kj' else 'Table 15'
    return off, (
        f"the study's own {name} gives {table_diff:.4g} kJ for this pair"
        + (' (inconsistent)' if off else ' (consistent)')
    )


def _energy_cells(study: StudyTables, ours: _Ours, span_ok: bool) -> list[StudyCell]:
    cells = []
    ref = ours.energy[ours.runset.reference.spec.run_id]
    g_per_unit = _HYDROGEN_G_PER_UNIT[study.hydrogen_unit]
    rows = [('no observer', 'none', None)] + [
        (f'sliding λ={lam:g}', 'sliding', lam) for lam in study.lambdas
    ]
    base_delay = study.delays_ms[0]
    for t, (key, (quantity, field)) in enumerate(ENERGY_QUANTITIES.items()):
        table = f'Table {13 + t}'
        unit = study.hydrogen_unit if key == 'hydrogen' else 'kJ'
        scale = 1.0 / g_per_unit if key == 'hydrogen' else 1.0
        base_run = ours.run(base_delay, 'none')
        base_ours = (
            getattr(ours.energy[base_run.spec.run_id], field) * scale if base_run else float('nan')
        )
        base_study = float(study.energy[key][0, 0])
        for i, (row, comp, lam) in enumerate(rows):
            for j, delay in enumerate(study.delays_ms):
                value = float(study.energy[key][i, j])
                run = ours.run(delay, comp, lam)
                column = f'{delay:g} ms'
                if run is None:
                    cells.append(
                        _cell(
                            table,
                            quantity,
                            row,
                            column,
                            unit,
                            float('nan'),
                            value,
                            None,
                            '',
                            f'no {row} run at {delay:g} ms in this directory',
                            '',
                            span_ok,
                        )
                    )
                    continue
                rid = run.spec.run_id
                row_e = ours.energy[rid]
                mine = getattr(row_e, field) * scale
                agree = abs(mine - value) <= ENERGY_AGREE_REL * abs(value)
                parts = []
                reason = 'model difference'
                flag = ours.flagged(rid)
                if flag and ('oscillates' in flag or 'SOC' in flag):
                    parts.append(flag)
                    reason = (
                        'our closed loop oscillates' if 'oscillates' in flag else 'our run far off'
                    )
                parts.append(
                    f'change from {base_delay:g} ms without observer: ours '
                    f"{_change_percent(mine, base_ours):+.2f} %, the study's "
                    f'{_change_percent(value, base_study):+.2f} %'
                )
                if key == 'hydrogen':
                    parts.append(_hydrogen_reading(study, row_e, i, j, g_per_unit))
                    if reason == 'model difference':
                        reason = 'unit of the study and model difference'
                else:
                    s_fc = float(study.energy['fuel_cell_energy_kj'][i, j])
                    s_bat = float(study.energy['battery_energy_kj'][i, j])
                    share = _change_percent(row_e.battery_energy_kj, row_e.source_energy_kj) + 100
                    parts.append(
                        f'our sources deliver {row_e.source_energy_kj:.0f} kJ (at 0 ms '
                        f'{ref.source_energy_kj:.0f} kJ), {share:.0f} % of it from the '
                        f"battery; the study's {s_fc + s_bat:.0f} kJ, "
                        f'{100 * s_bat / (s_fc + s_bat):.0f} %: the vehicles demand '
                        'different energies and the models split it differently'
                    )
                study_row = study.energy[key][i]
                if np.ptp(study_row) == 0 and len(study_row) > 1:
                    parts.append(f"the study's row is {value:g} at every delay")
                why = (
                    (f'within {100 * ENERGY_AGREE_REL:g} %; ' if agree and span_ok else '')
                    + '; '.join(parts)
                    + '.'
                )
                cells.append(
                    _cell(
                        table,
                        quantity,
                        row,
                        column,
                        unit,
                        mine,
                        value,
                        agree,
                        reason,
                        why,
                        rid,
                        span_ok,
                    )
                )
    return cells


def _efficiency(fuel_cell_kj: float, hydrogen_g: float) -> float:
    """Mean stack efficiency [-] of a fuel cell energy [kJ] from a hydrogen mass [g] (LHV)."""
    return (
        fuel_cell_kj * 1e3 / (hydrogen_g * 1e-3 * H2_LHV_J_PER_KG)
        if hydrogen_g > 0
        else float('nan')
    )


def _hydrogen_note(study: StudyTables) -> str:
    """How Table 13's unit is read, with the efficiency each candidate unit implies."""
    amount = float(study.energy['hydrogen'][0, 0])
    fc = float(study.energy['fuel_cell_energy_kj'][0, 0])
    eta = {u: _efficiency(fc, amount * g) for u, g in _HYDROGEN_G_PER_UNIT.items()}
    others = ' or '.join(f'{100 * e:.3g} % in {u}' for u, e in eta.items() if u != 'gal')
    return (
        f'Table 13 prints hydrogen in "{study.hydrogen_unit}". Read as US gallons of '
        f'hydrogen at 35 MPa and 15 °C ({H2_DENSITY_35MPA_KG_PER_M3:g} kg/m³, 1 gal = '
        f"{_HYDROGEN_G_PER_UNIT['gal']:.1f} g), the study's {amount:g} gal with its "
        f'{fc:g} kJ of fuel cell energy at {study.delays_ms[0]:g} ms mean a stack '
        f'efficiency of {100 * eta["gal"]:.0f} % (LHV), a usual figure for a PEM stack, '
        f'where the same numbers would mean {others}. Our hydrogen is converted to that '
        'unit.'
    )


def _hydrogen_reading(
    study: StudyTables, row_e: EnergyRow, i: int, j: int, g_per_unit: float
) -> str:
    grams = float(study.energy['hydrogen'][i, j]) * g_per_unit
    eta_s = _efficiency(float(study.energy['fuel_cell_energy_kj'][i, j]), grams)
    eta_o = _efficiency(row_e.fuel_cell_energy_kj, row_e.hydrogen_g)
    if study.hydrogen_unit == 'gal':
        head = (
            f'the study prints "gal"; read as US gallons of H2 at 35 MPa and 15 °C '
            f'({H2_DENSITY_35MPA_KG_PER_M3:g} kg/m³), {study.energy["hydrogen"][i, j]:g} gal '
            f'= {grams:.1f} g'
        )
    else:
        head = (
            f"the study's {study.energy['hydrogen'][i, j]:g} {study.hydrogen_unit} = {grams:.1f} g"
        )
    return (
        f'{head}, which with its own fuel cell energy means a mean stack efficiency of '
        f'{100 * eta_s:.0f} % (LHV); ours {row_e.hydrogen_g:.1f} g, {100 * eta_o:.0f} %'
    )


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
    ours = _Ours(
        runset,
        {(r.run_id, r.signal): r.p_n for r in indicators},
        {e.run_id: e for e in energy},
        {c.run_id: c for c in findings.checks},
        {f.run_id: f for f in fidelity},
    )
    span = runset.span_s[1] - runset.span_s[0]
    span_ok = abs(span - STUDY_CYCLE_S) <= max(1.0, 2 * runset.period_s)
    cells = [
        *_p_n_cells(study, ours, span_ok),
        *_transparency_cells(study, ours, span_ok),
        *_energy_cells(study, ours, span_ok),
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
        notes.append(_hydrogen_note(study))
    if not span_ok:
        notes.append(
            f"Our runs cover {span:g} s, the study's tables the whole {STUDY_CYCLE_S:g} s "
            'cycle: the numbers stand side by side but are not comparable (verdict '
            f'"{OTHER_SPAN}").'
        )
    return StudyComparison(source or str(study.path), tuple(cells), tuple(notes))

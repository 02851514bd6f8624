# SPDX-License-Identifier: Apache-2.0
"""One cell of the study's tables beside ours, its verdict, and the report section.

The verdict rules are stated in :mod:`fcev_analysis.study`; :func:`judged_cell` gives one
cell its verdict from the agreement decided in :mod:`fcev_analysis.study_explain`;
:class:`StudyComparison` holds every cell and renders the section "The study side by
side" as HTML and Markdown.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    'AGREES',
    'DIFFERS',
    'NO_RUN',
    'OTHER_SPAN',
    'CellPlace',
    'StudyCell',
    'StudyComparison',
    'format_value',
    'judged_cell',
    'missing_cell',
]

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


class CellPlace(NamedTuple):
    """Where a cell stands in the study's tables, and the unit of its values."""

    table: str
    quantity: str
    row: str
    column: str
    unit: str


def _table_number(table: str) -> int:
    """``5`` of ``Table 5``."""
    return int(table.split()[1])


def format_value(value: float, digits: int = 4) -> str:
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
                    f'<td class="text">{html.escape(format_value(r[i]))}</td>'
                    if header[i] == 'explanation'
                    else f'<td>{html.escape(format_value(r[i]))}</td>'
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
                '| ' + ' | '.join(format_value(r[i]).replace('|', '/') for i in show) + ' |'
                for r in rows
            ]
            md.append('')
        parts.append(
            '<p class="files">CSV: study_comparison.csv, JSON: study_comparison.json</p></section>'
        )
        md += ['CSV: `study_comparison.csv`, JSON: `study_comparison.json`', '']
        return '\n'.join(parts), md


def judged_cell(
    place: CellPlace,
    ours: float,
    study: float,
    agree: bool | None,
    reason: str,
    why: str,
    runs: str,
    span_ok: bool,
) -> StudyCell:
    """The cell at ``place`` with its verdict: ``no run`` where ``ours`` is NaN, ``other
    span`` where our runs do not cover the study's cycle, else ``agree`` decides; an
    agreeing cell has no reason."""
    if math.isnan(ours):
        verdict = NO_RUN
    elif not span_ok:
        verdict = OTHER_SPAN
    else:
        verdict = AGREES if agree else DIFFERS
    if verdict == AGREES:
        reason = ''
    diff = ours - study
    relative = diff / abs(study) if study != 0 else float('nan')
    return StudyCell(*place, ours, study, diff, relative, verdict, reason, why, runs)


def missing_cell(place: CellPlace, study: float, why: str, runs: str, span_ok: bool) -> StudyCell:
    """A cell without our value (verdict ``no run``), ``why`` saying what is missing."""
    return judged_cell(place, float('nan'), study, None, '', why, runs, span_ok)

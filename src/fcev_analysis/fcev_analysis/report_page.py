# SPDX-License-Identifier: Apache-2.0
"""The report page: tables as CSV and JSON files, and the page as HTML and Markdown.

:func:`render_page` lays out what :func:`fcev_analysis.report.analyze` computed, read
top-down: the summary of findings, the figures, the tables (the long-form ones collapsed
in the HTML), further sections, the live-vs-offline comparison and the method notes. The
HTML is self-contained (one style sheet, figures embedded as base64 PNG).
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .compare import DIFFERS, IDENTICAL, REL_TOL, SPEED_TOL_M_S, WITHIN

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from .compare import Comparison
    from .findings import Findings

__all__ = [
    'BEST_STEM',
    'COMPARISON_CAPTION',
    'ReportTable',
    'render_page',
    'write_table',
]


def write_table(out: Path, stem: str, header: list[str], body: list[list[object]]) -> None:
    with (out / f'{stem}.csv').open('w', newline='') as fobj:
        writer = csv.writer(fobj)
        writer.writerow(header)
        writer.writerows(body)
    (out / f'{stem}.json').write_text(
        json.dumps([dict(zip(header, row, strict=True)) for row in body], indent=1, allow_nan=True)
    )


def _fmt(val: object) -> str:
    if isinstance(val, float):
        return 'NaN' if math.isnan(val) else f'{val:.4g}'
    return str(val)


#: Heading of the live-vs-offline section.
COMPARISON_CAPTION = 'Live graph vs offline engine'


def _describe(label: str, directory: Path, engine: str, mode: str | None) -> str:
    return f'{label}: {directory} (engine {engine}' + (f', mode {mode})' if mode else ')')


def _comparison_notes(comparison: Comparison) -> list[str]:
    verdicts = [r.verdict for r in comparison.rows]
    counts = ', '.join(f'{verdicts.count(v)} {v}' for v in (IDENTICAL, WITHIN, DIFFERS))
    only = {
        lab: [r.run_id for r in comparison.rows if r.verdict == f'only in {lab}']
        for lab in (comparison.label_a, comparison.label_b)
    }
    notes = [
        _describe(
            comparison.label_a, comparison.directory_a, comparison.engine_a, comparison.mode_a
        ),
        _describe(
            comparison.label_b, comparison.directory_b, comparison.engine_b, comparison.mode_b
        ),
        f'{len(comparison.common)} run(s) in both directories: {counts}.',
    ]
    notes += [f'Only in {lab}: {", ".join(ids)}.' for lab, ids in only.items() if ids]
    if comparison.common:
        grid = comparison.grid_s
        notes.append(
            f'Signals compared on the common grid {grid[0]:g}–{grid[-1]:g} s every '
            f'{comparison.runset_a.period_s:g} s (linear interpolation); '  # type: ignore[union-attr]
            f'relative difference = ({comparison.label_b} − {comparison.label_a}) / '
            f'|{comparison.label_a}|; '
            f'max_abs_diff = max |{comparison.label_b} − {comparison.label_a}| '
            'in the signal unit.'
        )
    notes.append(
        f'Verdict: "{IDENTICAL}" when every difference is exactly 0; "{WITHIN}" when every '
        f'relative difference is at most {REL_TOL:g} in magnitude, the speed differs by at most '
        f'{SPEED_TOL_M_S:g} m/s and each power and torque by at most {REL_TOL:g} × its peak '
        f'magnitude in {comparison.label_a}; else "{DIFFERS}".'
    )
    return notes


@dataclass(frozen=True)
class ReportTable:
    """A report table: caption, file stem, header, rows; ``collapsed`` in the HTML."""

    caption: str
    stem: str
    header: list[str]
    body: list[list[object]]
    collapsed: bool = False


#: File stem of the best-compensator table (shown in the summary, not again among the tables).
BEST_STEM = 'best_compensator'

#: Style of the HTML report (one sheet, no external resources).
_STYLE = (
    'body{font-family:sans-serif;margin:2em;max-width:1200px;line-height:1.4}'
    'table{border-collapse:collapse;font-size:12px;margin-bottom:1em}'
    'td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}th{background:#eee}'
    'img{max-width:100%}details{margin:0.8em 0}summary{cursor:pointer;font-weight:bold}'
    '.flags li{color:#a00}p.files{font-size:11px;color:#555}'
    'table.study td.text{text-align:left;min-width:30em}'
)


def _html_table(header: Sequence[str], body: Sequence[Sequence[object]]) -> str:
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in header)
    rows = ''.join(
        '<tr>' + ''.join(f'<td>{html.escape(_fmt(v))}</td>' for v in row) + '</tr>' for row in body
    )
    return f'<table><tr>{head}</tr>{rows}</table>'


def _md_table(header: Sequence[str], body: Sequence[Sequence[object]]) -> list[str]:
    return ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)] + [
        '| ' + ' | '.join(_fmt(v) for v in row) + ' |' for row in body
    ]


def _html_list(items: Sequence[str], cls: str = '') -> str:
    attr = f' class="{cls}"' if cls else ''
    return f'<ul{attr}>' + ''.join(f'<li>{html.escape(n)}</li>' for n in items) + '</ul>'


def _summary_sections(
    summary: Findings, groups_line: str, extra: Sequence[tuple[str, list[str]]]
) -> list[tuple[str, list[str], str]]:
    """The summary's sub-sections as (heading, sentences, HTML list class); the best table aside."""
    flagged = summary.flag_lines() or [
        'No run is flagged: none oscillates, none has a large p_n, '
        'none is far off in energy or SOC.'
    ]
    return [
        (
            'Runs flagged unstable or far off in energy or SOC',
            flagged,
            'flags' if summary.flagged else '',
        ),
        ('Transparency (Kruskal-Wallis, Dunn)', [groups_line, *summary.verdict_lines()], ''),
        *((heading, lines, '') for heading, lines in extra),
        ('Rules and thresholds', summary.rule_lines(), ''),
    ]


def render_page(
    title: str,
    intro: str,
    summary: Findings,
    figs: Sequence[tuple[str, str, bytes]],
    tables: Sequence[ReportTable],
    comparison: Comparison | None,
    notes: Sequence[str],
    groups_line: str = '',
    extra_summary: Sequence[tuple[str, list[str]]] = (),
    sections: Sequence[tuple[str, list[str]]] = (),
) -> tuple[str, str]:
    """HTML page and Markdown text, read top-down: summary, figures, tables, further sections
    (HTML, Markdown lines), comparison, method."""
    best_header, best_body = summary.best_table()
    best_caption = 'Best compensator per delay: lowest p_n per signal ("none": p_n = 1)'
    parts = [
        '<!DOCTYPE html><html><head><meta charset="utf-8">',
        f'<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>',
        f'<h1>{html.escape(title)}</h1>',
        f'<p>{html.escape(intro)}</p>',
        '<section id="summary"><h2>Summary of findings</h2>',
        f'<h3>{html.escape(best_caption)}</h3>',
        _html_table(best_header, best_body),
        f'<p class="files">CSV: {BEST_STEM}.csv, JSON: {BEST_STEM}.json</p>',
    ]
    md = [
        f'# {title}',
        '',
        intro,
        '',
        '## Summary of findings',
        '',
        f'### {best_caption}',
        '',
        *_md_table(best_header, best_body),
        '',
        f'CSV: `{BEST_STEM}.csv`, JSON: `{BEST_STEM}.json`',
        '',
    ]
    for heading, lines, cls in _summary_sections(summary, groups_line, extra_summary):
        parts += [f'<h3>{html.escape(heading)}</h3>', _html_list(lines, cls)]
        md += [f'### {heading}', '', *[f'- {n}' for n in lines], '']
    parts.append('</section><section id="figures"><h2>Figures</h2>')
    md += ['## Figures', '']
    for caption, stem, png in figs:
        data = base64.b64encode(png).decode()
        parts.append(
            f'<figure><h3>{html.escape(caption)}</h3>'
            f'<img alt="{stem}" src="data:image/png;base64,{data}"></figure>'
        )
        md += [f'### {caption}', '', f'![{stem}]({stem}.png)', '']
    parts.append('</section><section id="tables"><h2>Tables</h2>')
    md += ['## Tables', '']
    for t in tables:
        files = f'<p class="files">CSV: {t.stem}.csv, JSON: {t.stem}.json</p>'
        if t.collapsed:
            parts.append(
                f'<details><summary>{html.escape(t.caption)} ({len(t.body)} rows)'
                f'</summary>{_html_table(t.header, t.body)}{files}</details>'
            )
        else:
            parts.append(f'<h3>{html.escape(t.caption)}</h3>{_html_table(t.header, t.body)}{files}')
        md += [
            f'### {t.caption}',
            '',
            *_md_table(t.header, t.body),
            '',
            f'CSV: `{t.stem}.csv`, JSON: `{t.stem}.json`',
            '',
        ]
    parts.append('</section>')
    for section_html, section_md in sections:
        parts.append(section_html)
        md += section_md
    if comparison is not None:
        header, body = comparison.table()
        lines = _comparison_notes(comparison)
        parts.append(
            f'<section id="comparison"><h2>{COMPARISON_CAPTION}</h2>'
            + _html_list(lines)
            + _html_table(header, body)
            + '<p class="files">CSV: comparison.csv, JSON: comparison.json</p></section>'
        )
        md += [
            f'## {COMPARISON_CAPTION}',
            '',
            *[f'- {n}' for n in lines],
            '',
            *_md_table(header, body),
            '',
            'CSV: `comparison.csv`, JSON: `comparison.json`',
            '',
        ]
    parts += [
        '<section id="method"><h2>Method and caveats</h2>',
        _html_list(notes),
        '</section>',
        '</body></html>',
    ]
    md += ['## Method and caveats', '', *[f'- {n}' for n in notes], '']
    return '\n'.join(parts), '\n'.join(md)

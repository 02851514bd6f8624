# SPDX-License-Identifier: Apache-2.0
"""Distribution of ``p_n`` over the runs of one compensator and delay (Monte-Carlo axes).

A sweep over seeds, jitter and loss variants or model-copy mismatch draws has several runs
per compensator (configuration label, :attr:`fcev_analysis.runs.RunSpec.config_label`) and
delay. For each of them and each signal the report gives the number of runs, the median of
their ``p_n`` and the 5-95 % band.

Notes
-----
Percentiles: ``numpy.percentile`` with its default linear interpolation between the
order statistics (Hyndman and Fan's definition 7), over the runs with a finite ``p_n``; a
group of one run has median and band equal to its value. The band is the spread of the
runs, not a confidence interval of the median: with ``n`` runs the 5 % and 95 % points
are interpolated between the two lowest and the two highest values for ``n < 21``.

References
----------
Hyndman, R. J., Fan, Y. (1996). Sample quantiles in statistical packages. The American
Statistician 50(4), 361-365.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .indicators import IndicatorRow

__all__ = [
    'BAND_PERCENT',
    'Spread',
    'distribution_lines',
    'distribution_table',
    'is_monte_carlo',
    'median_rows',
    'pn_distribution',
]

#: Lower and upper percentile of the band [%].
BAND_PERCENT = (5.0, 95.0)


@dataclass(frozen=True)
class Spread:
    """``p_n`` of the runs of one delay, configuration and signal: ``runs`` with a finite
    ``p_n``, their ``median``, and the band ``p5``-``p95`` [-] (NaN without such a run)."""

    delay: str
    config: str
    signal: str
    runs: int
    median: float
    p5: float
    p95: float


def pn_distribution(rows: Sequence[IndicatorRow]) -> list[Spread]:
    """Median and 5-95 % band of ``p_n`` per delay, configuration and signal.

    Parameters
    ----------
    rows : Sequence[IndicatorRow]
        Indicators of every delayed run and signal.

    Returns
    -------
    list[Spread]
        In the order of first appearance of (delay, configuration, signal).
    """
    groups: dict[tuple[str, str, str], list[float]] = {}
    for row in rows:
        values = groups.setdefault((row.delay, row.config, row.signal), [])
        if math.isfinite(row.p_n):
            values.append(row.p_n)
    out = []
    for (delay, config, signal), values in groups.items():
        if values:
            lo, mid, hi = np.percentile(values, [BAND_PERCENT[0], 50.0, BAND_PERCENT[1]])
        else:
            lo = mid = hi = math.nan
        out.append(Spread(delay, config, signal, len(values), float(mid), float(lo), float(hi)))
    return out


def is_monte_carlo(spreads: Sequence[Spread]) -> bool:
    """True when some delay and configuration has more than one run."""
    return any(s.runs > 1 for s in spreads)


def median_rows(rows: Sequence[IndicatorRow], spreads: Sequence[Spread]) -> list[IndicatorRow]:
    """One row per delay, configuration and signal with the median ``p_n`` (for the heatmap).

    The first run's row of each group stands for the group, its ``p_n`` replaced by the
    median (``p`` stays that run's).
    """
    median = {(s.delay, s.config, s.signal): s.median for s in spreads}
    seen: dict[tuple[str, str, str], IndicatorRow] = {}
    for row in rows:
        key = (row.delay, row.config, row.signal)
        if key not in seen:
            seen[key] = dataclasses.replace(row, p_n=median[key])
    return list(seen.values())


def distribution_table(spreads: Sequence[Spread]) -> tuple[list[str], list[list[object]]]:
    """Header (the :class:`Spread` fields, the band's bounds named by their percent) and rows."""
    lo, hi = (f'p{x:g}' for x in BAND_PERCENT)
    header = ['delay', 'config', 'signal', 'runs', 'median', lo, hi]
    return header, [list(dataclasses.astuple(s)) for s in spreads]


def _fmt(value: float) -> str:
    return 'NaN' if math.isnan(value) else f'{value:.3g}'


def distribution_lines(spreads: Sequence[Spread]) -> list[str]:
    """One sentence per delay and compensated configuration: median and band per signal."""
    if not is_monte_carlo(spreads):
        return [
            'One run per compensator and delay: no p_n distribution (a sweep over seeds, '
            'jitter, loss or mismatch draws gives one).'
        ]
    keys = list(dict.fromkeys((s.delay, s.config) for s in spreads if s.config != 'none'))
    lines = []
    for delay, config in keys:
        mine = [s for s in spreads if (s.delay, s.config) == (delay, config)]
        cells = '; '.join(f'{s.signal} {_fmt(s.median)} ({_fmt(s.p5)}–{_fmt(s.p95)})' for s in mine)
        runs = max(s.runs for s in mine)
        lines.append(f'{delay}, {config}, {runs} runs: median p_n (5–95 %) {cells}.')
    return lines

# SPDX-License-Identifier: Apache-2.0
"""Coupling fidelity without a reference: what one site sent against what the other used.

A test on real benches at two sites has no 0 ms run to compare against, so ``p_n``
(:mod:`fcev_analysis.indicators`) cannot be computed. What every bag does hold is both
sides of each coupling signal: the value the sender produced and the value the receiver
used for the same instant. Their disagreement is the coupling error, the quantity the
delay and the compensator act on (Ersal et al. 2011, 2014).

Notes
-----
Coupling error. For a coupling field ``x`` sent by site A on ``/A/coupling/out`` (stamps
``t_k``, the sample times) and received by site B, the value B used for ``x(t_k)`` is
``x_hat(t_k)``: B's estimate for ``t_k`` on ``/B/coupling/estimate`` (stamped with the time
it is for; held from stamp to stamp), or, in a bag without estimates, the newest sample
of ``/B/coupling/in`` that had arrived by ``t_k`` (its log time, the arrival), held. With
``e_k = x(t_k) - x_hat(t_k)`` over the ``t_k`` at which B had a value,

    eps_x = sqrt(mean_k e_k^2) / sqrt(mean_k x(t_k)^2)        [-]

is the normalised RMS coupling error: 0 for a perfect estimate, and for a pure delay
``d`` of a sine ``x = a sin(w t)`` over whole periods ``e = 2 a sin(w d / 2) cos(w (t -
d / 2))``, so ``eps = 2 |sin(w d / 2)|`` (1 at a sixth of a period, ``sqrt(2)`` at a
quarter).

DC bus energy mismatch. Site 1's sources served ``p_ist`` (``source_power`` of
``/site1/coupling/out``); site 2 balanced its motors against the source power it had
(``supply_power`` of ``/site2/motor/state``). Over the span both cover, with trapezoidal
integrals on site 1's sample times (site 2's power linearly interpolated there),

    eps_E = (E_2 - E_1) / E_1,    E_1 = integral p_ist dt,  E_2 = integral p_ist,2 dt  [-]

the relative energy the two sites disagree on at the DC bus. A pure delay shifts energy in
time without creating any, so ``eps_E`` of a stable delayed run is of the order of
``d max|p_ist| / E_1``; a compensator whose estimate is biased, or a loop that rings
asymmetrically, leaves a larger mismatch.

Prediction of ``p_n``. Over the compensated delayed runs of a results directory (those
with a ``p_n``), :func:`rank_correlations` gives Spearman's rank correlation between each
figure and ``p_n`` of each signal, for the figure itself (``absolute``) and for the
figure divided by that of the uncompensated run at the same delay (``relative``, the
reference-free analogue of ``p_n``'s normalisation: a two-site test can run without
compensation on the same link, but not without the link). The energy mismatch enters as
``|eps_E|``. The two-sided p value of rho is exact for up to :data:`EXACT_MAX_N` runs (the
share of all ``n!`` pairings of the ranks whose ``|rho|`` reaches the observed one; ties
keep their average ranks), beyond that the t approximation of ``scipy.stats.spearmanr``,
which for a handful of runs claims far too small p values (four runs in perfect order:
``p = 0`` against the exact ``2 / 4! = 0.083``).

References
----------
Ersal, T., Brudnak, M., Salvi, A., Stein, J. L., Filipi, Z., Fathy, H. K. (2011).
Development and model-based transparency analysis of an Internet-distributed
hardware-in-the-loop simulation platform. Mechatronics 21(1), 22-29.
Ersal, T., Gillespie, R. B., Brudnak, M., Stein, J. L., Fathy, H. K. (2014). Effect of
coupling point selection on distortion in internet-distributed hardware-in-the-loop
simulation. Int. J. Vehicle Design 61(1-4), 67-85.
Spearman, C. (1904). The proof and measurement of association between two things.
Am. J. Psychol. 15(1), 72-101.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy import stats

from fcev_common.contract import DIRECTIONS, STATES

from .bags import read_topics
from .errors import TopicError
from .runs import SIGNALS

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .bags import TopicData
    from .indicators import IndicatorRow
    from .runs import RunSpec

__all__ = [
    'ABSOLUTE',
    'COUPLING_SIGNALS',
    'ENERGY_MISMATCH',
    'EXACT_MAX_N',
    'METHOD_NOTE',
    'RELATIVE',
    'USED_ESTIMATE',
    'USED_INCOMING',
    'CouplingSignal',
    'FidelityRow',
    'RankCorrelation',
    'correlation_lines',
    'correlation_table',
    'energy_mismatch',
    'fidelity_figures',
    'figure_label',
    'fidelity_table',
    'held',
    'normalized_rms_error',
    'rank_correlations',
    'read_fidelity',
    'run_fidelity',
    'spearman',
    'unavailable',
]

#: Name of the energy-mismatch figure (beside the coupling fields' names).
ENERGY_MISMATCH = 'energy_mismatch'
#: The receiver's values came from its estimate topic.
USED_ESTIMATE = 'estimate'
#: The receiver's values are the received samples, held (no estimate in the bag).
USED_INCOMING = 'in (held)'
#: Variants of :func:`rank_correlations`: the figure, and the figure over that of the
#: uncompensated run at the same delay.
ABSOLUTE = 'absolute'
RELATIVE = 'relative to none'

#: Up to this many runs the p value of Spearman's rho is exact (all n! pairings, 362 880
#: for nine runs).
EXACT_MAX_N = 9

#: The method in one sentence, for the report's notes.
METHOD_NOTE = (
    'Reference-free coupling fidelity, from the bag alone: per coupling signal the value the '
    'sender produced (/siteN/coupling/out) against the value the receiver used for the same '
    'instant (its /siteM/coupling/estimate, else the newest /siteM/coupling/in that had '
    'arrived), eps = RMS(difference) / RMS(sent); the DC bus energy mismatch eps_E = (E_2 - '
    'E_1) / E_1 with E_1 the integral of the source power site 1 served and E_2 that of the '
    "supply power site 2 used (/site2/motor/state). Their prediction of p_n: Spearman's rho "
    'over the compensated delayed runs, of each figure and of each figure divided by that of '
    'the uncompensated run at the same delay (|eps_E| for the mismatch).'
)

#: Field of site 2's motor state holding the source power site 2 used [W].
_SUPPLY_FIELD = 'supply_power'
#: Field of site 1's coupling samples holding the source power it served [W].
_SOURCE_FIELD = 'source_power'


class CouplingSignal(NamedTuple):
    """One coupling field and the topics of its two sides (``fcev_common.contract``)."""

    name: str
    direction: str
    sender: str
    receiver: str
    topic_out: str
    topic_in: str
    topic_estimate: str

    @property
    def label(self) -> str:
        """``torque_demand (site1→site2)``."""
        return f'{self.name} ({self.sender}→{self.receiver})'


#: Every coupling field, in contract order (site 1's two, then site 2's two).
COUPLING_SIGNALS: tuple[CouplingSignal, ...] = tuple(
    CouplingSignal(f, d.name, d.sender, d.receiver, d.topic_out, d.topic_in, d.topic_estimate)
    for d in DIRECTIONS
    for f in d.fields
)


@dataclass(frozen=True)
class FidelityRow:
    """Reference-free figures of one run.

    ``nrms`` maps each coupling field to its normalised RMS coupling error [-] (NaN when
    the receiver had no value or the sent signal is zero), ``used`` to where the
    receiver's values came from (:data:`USED_ESTIMATE` or :data:`USED_INCOMING`);
    ``energy_mismatch`` is ``eps_E`` [-] (module notes).
    """

    run_id: str
    delay: str
    config: str
    nrms: Mapping[str, float]
    used: Mapping[str, str]
    energy_mismatch: float

    def figure(self, name: str) -> float:
        """A figure by name: a coupling field's ``eps``; ``|eps_E|`` for :data:`ENERGY_MISMATCH`."""
        return abs(self.energy_mismatch) if name == ENERGY_MISMATCH else self.nrms[name]


@dataclass(frozen=True)
class RankCorrelation:
    """Spearman's rho between a reference-free figure and ``p_n`` of one signal.

    ``n`` runs entered (both values finite); ``rho`` and its two-sided ``p`` are NaN when
    ``n < 3`` or either side is constant.
    """

    figure: str
    variant: str
    signal: str
    n: int
    rho: float
    p: float

    @property
    def label(self) -> str:
        """The figure as a label: ``eps torque_demand (site1→site2)``, ``|eps_E| (DC bus)``."""
        return figure_label(self.figure)


def held(at: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Zero-order hold: at each time of ``at``, the value of the newest ``times <= at``.

    Parameters
    ----------
    at : numpy.ndarray
        Query times, any unit as long as it is that of ``times``.
    times : numpy.ndarray
        Sample times, non-decreasing.
    values : numpy.ndarray
        Samples at ``times``.

    Returns
    -------
    numpy.ndarray
        float64, NaN before the first sample.
    """
    idx = np.searchsorted(np.asarray(times), np.asarray(at), side='right') - 1
    out = np.asarray(values, dtype=float)[np.maximum(idx, 0)]
    return np.where(idx >= 0, out, np.nan)


def normalized_rms_error(sent: np.ndarray, used: np.ndarray) -> float:
    """``eps = RMS(sent - used) / RMS(sent)`` over the samples where ``used`` is finite.

    Parameters
    ----------
    sent, used : numpy.ndarray
        The sender's values and the receiver's values for the same instants [unit].

    Returns
    -------
    float
        ``eps`` [-]; NaN without a finite ``used`` or with an all-zero ``sent``.
    """
    sent = np.asarray(sent, dtype=float)
    used = np.asarray(used, dtype=float)
    ok = np.isfinite(used)
    if not np.any(ok):
        return float('nan')
    scale = float(np.sqrt(np.mean(sent[ok] ** 2)))
    if scale == 0:
        return float('nan')
    return float(np.sqrt(np.mean((sent[ok] - used[ok]) ** 2))) / scale


def energy_mismatch(t1: np.ndarray, p1: np.ndarray, t2: np.ndarray, p2: np.ndarray) -> float:
    """``eps_E = (E_2 - E_1) / E_1`` over the span both series cover (module notes).

    Parameters
    ----------
    t1, p1 : numpy.ndarray
        Site 1's sample times [s] and served source power [W].
    t2, p2 : numpy.ndarray
        Site 2's sample times [s] and the source power it used [W].

    Returns
    -------
    float
        ``eps_E`` [-]; NaN when the spans do not overlap by two samples of ``t1`` or
        ``E_1 = 0``.
    """
    t1 = np.asarray(t1, dtype=float)
    inside = (t1 >= t2[0]) & (t1 <= t2[-1])
    if np.count_nonzero(inside) < 2:
        return float('nan')
    t = t1[inside]
    e1 = float(np.trapezoid(np.asarray(p1, dtype=float)[inside], t))
    e2 = float(np.trapezoid(np.interp(t, t2, p2), t))
    return (e2 - e1) / e1 if e1 != 0 else float('nan')


def _fidelity_request() -> tuple[dict[str, tuple[str, ...]], tuple[str, ...]]:
    """Topics and fields to read, and the optional ones (the estimates)."""
    request: dict[str, list[str]] = {}
    for sig in COUPLING_SIGNALS:
        for topic in (sig.topic_out, sig.topic_in, sig.topic_estimate):
            request.setdefault(topic, []).append(sig.name)
    request[STATES.motor] = [_SUPPLY_FIELD]
    optional = tuple(dict.fromkeys(sig.topic_estimate for sig in COUPLING_SIGNALS))
    return {k: tuple(v) for k, v in request.items()}, optional


def run_fidelity(
    run_id: str, delay: str, config: str, topics: Mapping[str, TopicData]
) -> FidelityRow:
    """Reference-free figures of one run from its decoded topics (module notes).

    Parameters
    ----------
    run_id, delay, config : str
        Run identifier and its delay and configuration labels (for the record).
    topics : Mapping[str, TopicData]
        Every coupling ``out`` and ``in`` topic with its fields, the estimate topics
        where the bag has them, and ``/site2/motor/state`` with ``supply_power``.

    Returns
    -------
    FidelityRow
        The figures.
    """
    nrms: dict[str, float] = {}
    used: dict[str, str] = {}
    for sig in COUPLING_SIGNALS:
        out = topics[sig.topic_out]
        sent = out.fields[sig.name]
        if sig.topic_estimate in topics:
            est = topics[sig.topic_estimate]
            value = held(out.stamp_ns, est.stamp_ns, est.fields[sig.name])
            used[sig.name] = USED_ESTIMATE
        else:
            inc = topics[sig.topic_in]
            order = np.argsort(inc.log_time_ns, kind='stable')
            value = held(out.stamp_ns, inc.log_time_ns[order], inc.fields[sig.name][order])
            used[sig.name] = USED_INCOMING
        nrms[sig.name] = normalized_rms_error(sent, value)
    source = next(s for s in COUPLING_SIGNALS if s.name == _SOURCE_FIELD)
    out = topics[source.topic_out]
    motor = topics[STATES.motor]
    t0 = min(int(out.stamp_ns[0]), int(motor.stamp_ns[0]))
    mismatch = energy_mismatch(
        (out.stamp_ns - t0) * 1e-9,
        out.fields[_SOURCE_FIELD],
        (motor.stamp_ns - t0) * 1e-9,
        motor.fields[_SUPPLY_FIELD],
    )
    return FidelityRow(run_id, delay, config, nrms, used, mismatch)


def read_fidelity(spec: RunSpec) -> FidelityRow:
    """:func:`run_fidelity` of a run read from its bag.

    Estimate topics the bag lacks (or that are empty) fall back to the held ``in``
    samples; every other topic is required.

    Raises
    ------
    BagError, TopicError
        If the bag cannot be read or lacks a required topic.
    """
    request, optional = _fidelity_request()
    while True:
        try:
            topics = read_topics(spec.bag, request)
            break
        except TopicError as err:
            if err.topic not in optional or err.topic not in request:
                raise
            request = {k: v for k, v in request.items() if k != err.topic}
    return run_fidelity(spec.run_id, spec.delay_label, spec.config_label, topics)


def figure_label(name: str) -> str:
    """Label of a figure of :func:`fidelity_figures`."""
    if name == ENERGY_MISMATCH:
        return '|eps_E| (DC bus)'
    return 'eps ' + next(s.label for s in COUPLING_SIGNALS if s.name == name)


def unavailable(spec: RunSpec, reason: str) -> FidelityRow:
    """The row of a run whose bag cannot give the figures: NaN, ``reason`` as the source."""
    names = [s.name for s in COUPLING_SIGNALS]
    return FidelityRow(
        spec.run_id,
        spec.delay_label,
        spec.config_label,
        dict.fromkeys(names, float('nan')),
        dict.fromkeys(names, reason),
        float('nan'),
    )


def fidelity_figures() -> tuple[str, ...]:
    """Names of the figures: the coupling fields, then :data:`ENERGY_MISMATCH`."""
    return (*(s.name for s in COUPLING_SIGNALS), ENERGY_MISMATCH)


@functools.lru_cache(maxsize=EXACT_MAX_N)
def _pairings(n: int) -> np.ndarray:
    """Every permutation of ``range(n)``, one per row."""
    return np.array(list(itertools.permutations(range(n))), dtype=np.intp)


@functools.lru_cache(maxsize=EXACT_MAX_N)
def _null_rho(n: int) -> np.ndarray:
    """``|rho|`` of every pairing of ``n`` untied ranks, sorted."""
    c = np.arange(n) - (n - 1) / 2.0
    return np.sort(np.abs(c[_pairings(n)] @ c / float(c @ c)))


def spearman(x: Sequence[float], y: Sequence[float]) -> tuple[int, float, float]:
    """Spearman's rho of the pairs where both are finite, with its two-sided p value.

    Returns
    -------
    tuple[int, float, float]
        ``n`` pairs, ``rho`` [-] and ``p`` [-] (exact up to :data:`EXACT_MAX_N` pairs, module
        notes); rho and p NaN for ``n < 3`` or a constant side.
    """
    pairs = [(a, b) for a, b in zip(x, y, strict=True) if math.isfinite(a) and math.isfinite(b)]
    n = len(pairs)
    if n < 3:
        return n, float('nan'), float('nan')
    xa, ya = np.array(pairs).T
    if np.ptp(xa) == 0 or np.ptp(ya) == 0:
        return n, float('nan'), float('nan')
    res = stats.spearmanr(xa, ya)
    rho = float(res.statistic)
    if n > EXACT_MAX_N:
        return n, rho, float(res.pvalue)
    rx = stats.rankdata(xa) - (n + 1) / 2.0
    ry = stats.rankdata(ya) - (n + 1) / 2.0
    if len(np.unique(rx)) == n and len(np.unique(ry)) == n:
        null = _null_rho(n)
    else:  # ties: the pairings of these average ranks
        null = np.abs(ry[_pairings(n)] @ rx) / math.sqrt(float(rx @ rx) * float(ry @ ry))
        null.sort()
    return n, rho, float(len(null) - np.searchsorted(null, abs(rho) - 1e-12)) / len(null)


def rank_correlations(
    rows: Sequence[FidelityRow],
    indicators: Sequence[IndicatorRow],
    uncompensated: Mapping[str, str],
) -> list[RankCorrelation]:
    """Spearman's rho of every figure against ``p_n`` of every signal (module notes).

    Parameters
    ----------
    rows : Sequence[FidelityRow]
        Figures of the runs (any order; runs without ``p_n`` are left out).
    indicators : Sequence[IndicatorRow]
        ``p_n`` of the delayed runs.
    uncompensated : Mapping[str, str]
        Run id of each delayed run -> run id of the uncompensated run at its delay; these
        runs themselves are left out (``p_n = 1`` by definition).

    Returns
    -------
    list[RankCorrelation]
        Figure-major, then variant (:data:`ABSOLUTE`, :data:`RELATIVE`), then signal.
    """
    by_id = {r.run_id: r for r in rows}
    p_n = {(r.run_id, r.signal): r.p_n for r in indicators}
    runs = [
        rid
        for rid, plain in uncompensated.items()
        if rid != plain and rid in by_id and plain in by_id
    ]
    out = []
    for name in fidelity_figures():
        for variant in (ABSOLUTE, RELATIVE):
            xs = []
            for rid in runs:
                value = by_id[rid].figure(name)
                if variant == RELATIVE:
                    base = by_id[uncompensated[rid]].figure(name)
                    value = value / base if base > 0 else float('nan')
                xs.append(value)
            for signal in SIGNALS:
                ys = [p_n.get((rid, signal), float('nan')) for rid in runs]
                out.append(RankCorrelation(name, variant, signal, *spearman(xs, ys)))
    return out


def fidelity_table(rows: Sequence[FidelityRow]) -> tuple[list[str], list[list[object]]]:
    """Header and rows of the per-run table: ``eps`` per coupling signal, ``eps_E``, sources."""
    header = [
        'run_id',
        'delay',
        'config',
        *(f'nrms_{s.name}' for s in COUPLING_SIGNALS),
        ENERGY_MISMATCH,
        'receiver_values',
    ]
    body = []
    for r in rows:
        used = sorted(set(r.used.values()))
        body.append(
            [
                r.run_id,
                r.delay,
                r.config,
                *(r.nrms[s.name] for s in COUPLING_SIGNALS),
                r.energy_mismatch,
                ', '.join(used),
            ]
        )
    return header, body


def correlation_table(rows: Sequence[RankCorrelation]) -> tuple[list[str], list[list[object]]]:
    """Header and rows: one row per figure and variant, rho and p per p_n signal, n."""
    keys = list(dict.fromkeys((r.figure, r.variant) for r in rows))
    by = {(r.figure, r.variant, r.signal): r for r in rows}
    header = ['figure', 'variant', 'n', *(f'{x}_{s}' for s in SIGNALS for x in ('rho', 'p'))]
    body = []
    for figure, variant in keys:
        cells = [by[(figure, variant, s)] for s in SIGNALS]
        body.append(
            [figure, variant, max(c.n for c in cells), *(v for c in cells for v in (c.rho, c.p))]
        )
    return header, body


def correlation_lines(rows: Sequence[RankCorrelation]) -> list[str]:
    """Per p_n signal: the figure with the highest rho, and that of the energy mismatch."""
    lines = []
    for signal in SIGNALS:
        mine = [r for r in rows if r.signal == signal and math.isfinite(r.rho)]
        if not mine:
            lines.append(
                f'p_n {signal}: no correlation (fewer than three compensated runs, or '
                'constant values).'
            )
            continue
        best = max(mine, key=lambda r: r.rho)
        energy = [r for r in mine if r.figure == ENERGY_MISMATCH and r.variant == ABSOLUTE]
        tail = (
            f'; energy mismatch: rho = {energy[0].rho:.2f} (p = {energy[0].p:.2g})'
            if energy
            else ''
        )
        lines.append(
            f'p_n {signal}: best predicted by {best.label} ({best.variant}), rho = '
            f'{best.rho:.2f} (p = {best.p:.2g}, {best.n} runs){tail}.'
        )
    return lines

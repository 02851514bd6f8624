# SPDX-License-Identifier: Apache-2.0
"""Summary of findings: what an engineer reads first in the report.

Computed from the analysis results (indicators, energy, transparency tests and the
recorded battery power), never written by hand. Four parts:

1. **Best compensator** per delay and signal: the configuration with the lowest ``p_n``
   (:mod:`fcev_analysis.indicators`). The uncompensated run has ``p_n = 1`` by
   definition, so ``none`` is best when every compensator has ``p_n >= 1``.
2. **Run checks** of every run against the 0 ms reference, each flag from one rule:

   - ``oscillating``: the battery-power deviation from the reference is mainly one
     oscillation, and a large one (:func:`dominant_oscillation`,
     :data:`OSCILLATION_POWER_SHARE`, :data:`OSCILLATION_RMS_FRACTION`);
   - ``p_n large``: some ``p_n > P_N_LARGE``;
   - ``energy``: ``|E_source - E_source,ref| / E_source,ref > ENERGY_REL_TOL``;
   - ``SOC``: ``|SOC_end - SOC_end,ref| > SOC_ABS_TOL``.

   ``oscillating`` or ``p_n large`` reads *unstable*, ``energy`` or ``SOC`` *far off*.
3. **Transparency verdict** per group set, signal and variant: Kruskal-Wallis rejects
   "all groups alike" when ``p < ALPHA``; then the Dunn pairs with adjusted
   ``p <= ALPHA`` are the groups that differ (:mod:`fcev_analysis.transparency`).
4. **Rules**: the thresholds above, stated in the report beside the findings.

Notes
-----
Dominant oscillation. With ``d = P_b - P_b,ref`` the battery-power deviation on the
common grid (step ``dt``), mean removed and Hann-windowed (``w``), ``X = rfft(w d)`` and
the one-sided power ``S_k = c_k |X_k|^2 / (N sum(w^2))`` (``c_k = 2`` except at 0 and
Nyquist, where ``c_k = 1``), so that ``sum_k S_k`` is the variance of ``d``. The
dominant frequency ``f_0`` is the peak of ``S`` at or above
:data:`OSCILLATION_MIN_HZ`; the oscillation's RMS is ``sqrt(sum S_k)`` over
``f_0 / r <= f_k <= f_0 r`` with ``r =`` :data:`OSCILLATION_BAND_RATIO`, its power share
``sum_band S_k / sum_k S_k``. A delayed loop that is merely late leaves a broadband
deviation that follows the drive cycle (a small share); a loop near its stability
limit adds a narrow-band oscillation of a few seconds' period, which then holds most
of the deviation's power. A run is ``oscillating`` when both hold: the share is at
least :data:`OSCILLATION_POWER_SHARE` (the deviation *is* that oscillation) and the
oscillation's RMS exceeds :data:`OSCILLATION_RMS_FRACTION` times the RMS of the
reference battery power (it is a good part of the signal, not a ripple on it).

References
----------
Oppenheim, A. V., Schafer, R. W. (2010). Discrete-Time Signal Processing, 3rd ed.,
Pearson, section 10.5 (periodogram, window normalisation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .transparency import ALPHA

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .energy import EnergyRow
    from .indicators import IndicatorRow
    from .runs import RunSet
    from .transparency import TransparencyResult

__all__ = [
    'ENERGY_REL_TOL',
    'OSCILLATION_BAND_RATIO',
    'OSCILLATION_MIN_HZ',
    'OSCILLATION_POWER_SHARE',
    'OSCILLATION_RMS_FRACTION',
    'OSCILLATION_SIGNAL',
    'P_N_LARGE',
    'SOC_ABS_TOL',
    'Best',
    'Findings',
    'Oscillation',
    'RunCheck',
    'Verdict',
    'best_compensators',
    'dominant_oscillation',
    'oscillation',
    'oscillations',
    'summarize',
]

#: Signal whose deviation from the reference shows an oscillating loop: the battery
#: supplies every transient of the power balance, so a coupling oscillation appears there
#: first and largest.
OSCILLATION_SIGNAL = 'battery_power'

#: Lowest frequency searched for the dominant oscillation [Hz]: periods shorter than
#: 20 s, faster than the speed changes of a drive cycle, which a late but stable loop
#: only follows with a lag.
OSCILLATION_MIN_HZ = 0.05

#: Width of the band around the dominant frequency ``f_0`` whose power is the
#: oscillation's: ``[f_0 / r, f_0 r]`` with this ``r`` [-] (about a third of an octave
#: either side).
OSCILLATION_BAND_RATIO = 1.25

#: A run is flagged ``oscillating`` only when its dominant oscillation holds at least this
#: share of the deviation's power [-]: the deviation is mainly that one oscillation.
OSCILLATION_POWER_SHARE = 0.5

#: ... and when the RMS of that oscillation exceeds this fraction of the RMS of the
#: reference battery power [-].
OSCILLATION_RMS_FRACTION = 0.5

#: A run is flagged ``p_n large`` when some signal has ``p_n`` above this [-]: the
#: compensator more than doubles the deviation that no compensation leaves.
P_N_LARGE = 2.0

#: A run is flagged ``energy`` when its source energy (fuel cell plus battery output)
#: differs from the reference's by more than this fraction [-].
ENERGY_REL_TOL = 0.05

#: A run is flagged ``SOC`` when its final state of charge differs from the reference's by
#: more than this [-] (absolute, SOC in 0..1).
SOC_ABS_TOL = 0.05

_UNSTABLE = ('oscillating', 'p_n large')
_FAR_OFF = ('energy', 'SOC')


@dataclass(frozen=True)
class Oscillation:
    """Dominant oscillation of one run's battery-power deviation from the reference.

    ``frequency_hz`` [Hz] (NaN when the run equals the reference), ``rms_w`` [W],
    ``rms_fraction`` = ``rms_w`` / RMS of the reference battery power [-], ``power_share``
    = the oscillation's share of the deviation's power [-] (0 without deviation).
    """

    run_id: str
    frequency_hz: float
    rms_w: float
    rms_fraction: float
    power_share: float

    @property
    def flagged(self) -> bool:
        """True when the oscillation dominates the deviation and is large (module notes)."""
        return (
            self.power_share >= OSCILLATION_POWER_SHARE
            and self.rms_fraction > OSCILLATION_RMS_FRACTION
        )


@dataclass(frozen=True)
class Best:
    """Lowest ``p_n`` of one delay and signal: configuration label and value [-]."""

    delay: str
    signal: str
    config: str
    p_n: float


@dataclass(frozen=True)
class RunCheck:
    """One run against the 0 ms reference, with the flags of the rules it breaks.

    Relative deviations are fractions [-] (``(x - x_ref) / x_ref``), ``soc_diff`` is
    absolute [-]; ``max_p_n`` is the largest ``p_n`` of the run's signals (NaN for a run
    without indicators, e.g. at 0 ms) and ``max_p_n_signal`` its signal.
    """

    run_id: str
    delay: str
    config: str
    oscillation_hz: float
    oscillation_fraction: float
    oscillation_share: float
    max_p_n: float
    max_p_n_signal: str
    source_energy_rel: float
    hydrogen_rel: float
    soc_diff: float
    flags: tuple[str, ...]

    @property
    def unstable(self) -> bool:
        """True when flagged ``oscillating`` or ``p_n large``."""
        return any(f in _UNSTABLE for f in self.flags)

    @property
    def far_off(self) -> bool:
        """True when flagged ``energy`` or ``SOC``."""
        return any(f in _FAR_OFF for f in self.flags)


@dataclass(frozen=True)
class Verdict:
    """Kruskal-Wallis verdict of one group set, signal and variant.

    ``differ``: Kruskal-Wallis ``p < ALPHA``; ``pairs``: the Dunn pairs with adjusted
    ``p <= ALPHA``, as ``(group_a, group_b)``.
    """

    group_set: str
    signal: str
    variant: str
    p: float
    differ: bool
    pairs: tuple[tuple[str, str], ...]


def _fmt(value: float) -> str:
    return 'NaN' if math.isnan(value) else f'{value:.3g}'


@dataclass(frozen=True)
class Findings:
    """The summary of findings (see the module notes for the rules)."""

    best: tuple[Best, ...]
    checks: tuple[RunCheck, ...]
    verdicts: tuple[Verdict, ...]
    reference: str

    @property
    def flagged(self) -> tuple[RunCheck, ...]:
        """Runs with at least one flag, in run order."""
        return tuple(c for c in self.checks if c.flags)

    def best_table(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: one row per delay, one ``config (p_n)`` cell per signal."""
        signals = list(dict.fromkeys(b.signal for b in self.best))
        delays = list(dict.fromkeys(b.delay for b in self.best))
        cell = {(b.delay, b.signal): f'{b.config} ({_fmt(b.p_n)})' for b in self.best}
        return ['delay', *signals], [[d, *[cell.get((d, s), '-') for s in signals]] for d in delays]

    def checks_table(self) -> tuple[list[str], list[list[object]]]:
        """Header (the :class:`RunCheck` fields) and rows, flags joined by ``;``."""
        header = [f.name for f in dataclasses.fields(RunCheck)]
        body = [[*dataclasses.astuple(c)[:-1], '; '.join(c.flags)] for c in self.checks]
        return header, body

    def flag_lines(self) -> list[str]:
        """One sentence per flagged run, naming each rule it breaks with the measured value."""
        lines = []
        for c in self.flagged:
            why = []
            if 'oscillating' in c.flags:
                why.append(
                    f'oscillating at {c.oscillation_hz:.2f} Hz, RMS '
                    f'{c.oscillation_fraction:.2f} × the reference {OSCILLATION_SIGNAL} RMS, '
                    f"{100 * c.oscillation_share:.0f} % of the deviation's power"
                )
            if 'p_n large' in c.flags:
                why.append(f'p_n {_fmt(c.max_p_n)} on {c.max_p_n_signal}')
            if 'energy' in c.flags:
                why.append(f'source energy {100 * c.source_energy_rel:+.1f} %')
            if 'SOC' in c.flags:
                why.append(f'final SOC {c.soc_diff:+.3f}')
            state = ' and '.join(
                s for s, on in (('unstable', c.unstable), ('far off', c.far_off)) if on
            )
            lines.append(f'{c.run_id} ({c.delay}, {c.config}): {state}: {"; ".join(why)}.')
        return lines

    def verdict_lines(self) -> list[str]:
        """One sentence per group set and signal: the thinned verdict, then all samples."""
        order = {'thinned': 0, 'all samples': 1}
        keys = list(dict.fromkeys((v.group_set, v.signal) for v in self.verdicts))
        lines = []
        for group_set, signal in keys:
            parts = []
            for v in sorted(
                (v for v in self.verdicts if (v.group_set, v.signal) == (group_set, signal)),
                key=lambda v: order.get(v.variant, 2),
            ):
                if not v.differ:
                    parts.append(f'{v.variant}: no difference (Kruskal-Wallis p = {v.p:.2g})')
                    continue
                pairs = ', '.join(f'{a} ≠ {b}' for a, b in v.pairs) or 'no Dunn pair'
                parts.append(f'{v.variant}: groups differ (Kruskal-Wallis p = {v.p:.2g}): {pairs}')
            lines.append(f'{group_set} set, {signal}: ' + '; '.join(parts) + '.')
        return lines

    def rule_lines(self) -> list[str]:
        """The rules and thresholds behind the flags, one sentence each."""
        return [
            'Best compensator: the lowest p_n per delay and signal; "none" has p_n = 1, so it is '
            'best when every compensator has p_n ≥ 1.',
            f'oscillating (unstable): the deviation of {OSCILLATION_SIGNAL} from the 0 ms '
            f'reference ({self.reference}) has a dominant oscillation (spectral peak at ≥ '
            f'{OSCILLATION_MIN_HZ:g} Hz, power within ×/÷ {OSCILLATION_BAND_RATIO:g} of it) '
            f"that holds at least {100 * OSCILLATION_POWER_SHARE:g} % of the deviation's power "
            f'and whose RMS exceeds {OSCILLATION_RMS_FRACTION:g} × the RMS of the reference '
            f'{OSCILLATION_SIGNAL}.',
            f'p_n large (unstable): p_n > {P_N_LARGE:g} on some signal (the compensator more than '
            'doubles the deviation of no compensation).',
            f"energy (far off): |ΔE_source| > {100 * ENERGY_REL_TOL:g} % of the reference's source "
            'energy (fuel cell plus battery output).',
            f'SOC (far off): |ΔSOC_end| > {SOC_ABS_TOL:g} against the reference.',
            f'Transparency: Kruskal-Wallis p < {ALPHA:g} means the groups differ; the differing '
            f'pairs are the Dunn pairs with Bonferroni-adjusted p ≤ {ALPHA:g}. The thinned variant '
            '(one sample per decorrelation time) is the honest one; the all-samples p values are '
            'far too small (autocorrelated samples).',
        ]


def dominant_oscillation(
    deviation: np.ndarray,
    step_s: float,
    min_hz: float = OSCILLATION_MIN_HZ,
    band_ratio: float = OSCILLATION_BAND_RATIO,
) -> tuple[float, float, float]:
    """Frequency and RMS of the dominant oscillation of an evenly sampled series.

    Parameters
    ----------
    deviation : numpy.ndarray
        Series [unit] on an even grid.
    step_s : float
        Grid spacing [s].
    min_hz : float
        Lowest frequency searched [Hz].
    band_ratio : float
        The band ``[f_0 / band_ratio, f_0 band_ratio]`` around the peak ``f_0`` [-], > 1.

    Returns
    -------
    tuple[float, float, float]
        ``f_0`` [Hz], the RMS of the band [unit] and its share of the series' power [-]
        (module notes); ``(nan, 0.0, 0.0)`` for a constant series or one too short to
        resolve ``min_hz``.

    Raises
    ------
    ValueError
        If ``step_s`` is not positive and finite or ``band_ratio <= 1``.
    """
    if not (step_s > 0 and math.isfinite(step_s)):
        msg = f'step_s = {step_s!r} must be a positive finite number [s]'
        raise ValueError(msg)
    if not band_ratio > 1:
        msg = f'band_ratio = {band_ratio!r} must be > 1 [-]'
        raise ValueError(msg)
    x = np.asarray(deviation, dtype=float)
    x = x - np.mean(x) if len(x) else x
    n = len(x)
    freq = np.fft.rfftfreq(n, step_s)
    search = freq >= min_hz
    if n < 4 or not np.any(x) or not np.any(search):
        return float('nan'), 0.0, 0.0
    window = np.hanning(n)
    power = np.abs(np.fft.rfft(window * x)) ** 2 / (n * np.sum(window**2))
    power[1 : (n + 1) // 2] *= 2.0
    peak = int(np.flatnonzero(search)[np.argmax(power[search])])
    f0 = float(freq[peak])
    band = (freq >= f0 / band_ratio) & (freq <= f0 * band_ratio)
    in_band = float(np.sum(power[band]))
    return f0, math.sqrt(in_band), in_band / float(np.sum(power))


def oscillation(
    run_id: str, values: np.ndarray, reference: np.ndarray, step_s: float
) -> Oscillation:
    """Dominant oscillation of one run's deviation from the reference (module notes).

    Parameters
    ----------
    run_id : str
        Run identifier (for the record).
    values, reference : numpy.ndarray
        The run's and the reference's :data:`OSCILLATION_SIGNAL` on one even grid [W].
    step_s : float
        Grid spacing [s].

    Returns
    -------
    Oscillation
        Frequency, RMS and RMS as a fraction of the reference's RMS.
    """
    ref = np.asarray(reference, dtype=float)
    f0, rms, share = dominant_oscillation(np.asarray(values, dtype=float) - ref, step_s)
    scale = float(np.sqrt(np.mean(ref**2))) if len(ref) else 0.0
    return Oscillation(run_id, f0, rms, rms / scale if scale > 0 else float('nan'), share)


def oscillations(runset: RunSet) -> list[Oscillation]:
    """:func:`oscillation` of every run against :attr:`RunSet.reference` on the common grid.

    Returns
    -------
    list[Oscillation]
        One per run in run order (the reference itself has ``rms_w = 0``).
    """
    grid = runset.grid()
    ref = runset.resampled(runset.reference, OSCILLATION_SIGNAL, grid)
    return [
        oscillation(
            run.spec.run_id, runset.resampled(run, OSCILLATION_SIGNAL, grid), ref, runset.period_s
        )
        for run in runset.runs
    ]


def best_compensators(indicators: Sequence[IndicatorRow]) -> list[Best]:
    """The lowest ``p_n`` per delay and signal (``n/a`` where every ``p_n`` is NaN)."""
    best: dict[tuple[str, str], IndicatorRow] = {}
    for row in indicators:
        key = (row.delay, row.signal)
        if math.isnan(row.p_n):
            continue
        if key not in best or row.p_n < best[key].p_n:
            best[key] = row
    keys = list(dict.fromkeys((r.delay, r.signal) for r in indicators))
    return [
        Best(d, s, best[(d, s)].config, best[(d, s)].p_n)
        if (d, s) in best
        else Best(d, s, 'n/a', float('nan'))
        for d, s in keys
    ]


def _rel(value: float, ref: float) -> float:
    return (value - ref) / ref if ref != 0 else float('nan')


def summarize(
    indicators: Sequence[IndicatorRow],
    energy: Sequence[EnergyRow],
    oscillation: Sequence[Oscillation],
    transparency: Sequence[TransparencyResult],
    reference: str,
) -> Findings:
    """The findings of an analysis.

    Parameters
    ----------
    indicators : Sequence[IndicatorRow]
        ``p`` and ``p_n`` of the delayed runs.
    energy : Sequence[EnergyRow]
        Energy figures of every run (the reference among them).
    oscillation : Sequence[Oscillation]
        Dominant oscillations of every run (:func:`oscillations`).
    transparency : Sequence[TransparencyResult]
        Kruskal-Wallis and Dunn results.
    reference : str
        Run id of the 0 ms reference.

    Returns
    -------
    Findings
        Best compensators, run checks in energy-row order, verdicts.

    Raises
    ------
    ValueError
        If ``reference`` has no energy row.
    """
    by_id = {e.run_id: e for e in energy}
    if reference not in by_id:
        msg = f'reference = {reference!r} must be one of the energy rows ({", ".join(by_id)})'
        raise ValueError(msg)
    ref = by_id[reference]
    osc = {o.run_id: o for o in oscillation}
    checks = []
    for row in energy:
        if row.run_id == reference:
            continue
        o = osc.get(row.run_id, Oscillation(row.run_id, float('nan'), 0.0, float('nan'), 0.0))
        mine = [r for r in indicators if r.run_id == row.run_id and not math.isnan(r.p_n)]
        top = max(mine, key=lambda r: r.p_n, default=None)
        d_e = _rel(row.source_energy_kj, ref.source_energy_kj)
        d_soc = row.final_soc - ref.final_soc
        flags = [
            name
            for name, hit in (
                ('oscillating', o.flagged),
                ('p_n large', top is not None and top.p_n > P_N_LARGE),
                ('energy', abs(d_e) > ENERGY_REL_TOL),
                ('SOC', abs(d_soc) > SOC_ABS_TOL),
            )
            if hit
        ]
        checks.append(
            RunCheck(
                row.run_id,
                row.delay,
                row.config,
                o.frequency_hz,
                o.rms_fraction,
                o.power_share,
                top.p_n if top else float('nan'),
                top.signal if top else '',
                d_e,
                _rel(row.hydrogen_g, ref.hydrogen_g),
                d_soc,
                tuple(flags),
            )
        )
    verdicts = [
        Verdict(
            t.group_set,
            t.signal,
            t.variant,
            t.p,
            bool(t.p < ALPHA),
            tuple((p.group_a, p.group_b) for p in t.pairs if p.p_adjusted <= ALPHA)
            if t.p < ALPHA
            else (),
        )
        for t in transparency
    ]
    return Findings(tuple(best_compensators(indicators)), tuple(checks), tuple(verdicts), reference)

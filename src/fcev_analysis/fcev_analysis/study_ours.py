# SPDX-License-Identifier: Apache-2.0
"""Our side of the study's tables: our runs indexed by the study's rows and columns, and
the statistics of the study group set (Tables 9-12) on our common grid.

The formulas (group means, within-group mean square, Tukey-Kramer p, the study's implied
samples per group) are stated in :mod:`fcev_analysis.study`.

References
----------
Tukey, J. W. (1949). Comparing individual means in the analysis of variance.
Biometrics 5(2), 99-114. Kramer, C. Y. (1956). Extension of multiple range tests to
group means with unequal numbers of replications. Biometrics 12(3), 307-310.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

from .runs import SIGNALS
from .study_file import parse_group
from .transparency import transparency_test

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .coupling_fidelity import FidelityRow
    from .energy import EnergyRow
    from .findings import RunCheck
    from .runs import Run, RunSet
    from .study_file import StudyTables

__all__ = [
    'OurResults',
    'PairStatistics',
    'group_statistics',
    'implied_samples',
    'pair_statistics',
    'tukey_p',
]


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
class OurResults:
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
        delay, observed = parse_group(name) or (math.nan, False)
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


@dataclass(frozen=True)
class PairStatistics:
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


def pair_statistics(study: StudyTables, ours: OurResults) -> dict[str, PairStatistics]:
    """Our statistics per signal over the study group set; empty with fewer than two groups."""
    found = {g: ours.group(g, study.transparency_lambda) for g in study.groups}
    runs = {g: r for g, r in found.items() if r is not None}
    names = tuple(runs)
    ids = {g: r.spec.run_id for g, r in runs.items()}
    out: dict[str, PairStatistics] = {}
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
        out[signal] = PairStatistics(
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


def implied_samples(study: StudyTables, stats_: Mapping[str, PairStatistics]) -> float:
    """The study's samples per group from its speed SE and our speed spread (module notes)."""
    speed = stats_.get('vehicle_speed')
    ses = [c[1] for c in study.transparency['vehicle_speed'].values()]
    if speed is None or not ses or min(ses) <= 0 or not speed.mse > 0:
        return float('nan')  # no speed spread (a car at rest): nothing to infer
    return 2.0 * speed.mse / float(np.median(ses)) ** 2

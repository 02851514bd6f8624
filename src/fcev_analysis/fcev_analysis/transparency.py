# SPDX-License-Identifier: Apache-2.0
"""Transparency statistics: Kruskal-Wallis, Dunn with Bonferroni, effect sizes.

Notes
-----
Kruskal-Wallis: ``scipy.stats.kruskal`` (H corrected for ties). Effect size
epsilon-squared ``E2 = H / (N - 1)`` (Tomczak & Tomczak 2014).

Dunn (1964), pair (a, b) of k groups, N samples in total, mean ranks R_a, R_b of the
pooled ranking (ties get the average rank):

    SE  = sqrt((N (N + 1) / 12 - sum(t^3 - t) / (12 (N - 1))) * (1/n_a + 1/n_b))
    z   = (R_a - R_b) / SE,    p = 2 (1 - Phi(|z|)),
    p_adj = min(1, p * k (k - 1) / 2)        (Bonferroni)

with ``t`` the sizes of the tie groups. ``p_adj > 0.05`` reads "same transparency".
The raw p is also taken from ``scikit_posthocs.posthoc_dunn`` and must agree. Effect
sizes per pair: ``r = |z| / sqrt(n_a + n_b)`` and Cliff's delta
``d = 2 U_a / (n_a n_b) - 1`` (U_a: Mann-Whitney U of a, from the ranks of the pair).

Independence caveat: both tests assume independent samples. Samples of a time series
on a 0.1 s grid are strongly autocorrelated, so the nominal N overstates the
information and the p values are far too small. The autocorrelation-aware variant
thins every series to one sample per decorrelation time ``2 T``, with the integral
time scale ``T = integral of the autocorrelation function up to its first zero
crossing`` (trapezoidal rule), the largest ``T`` of the groups setting the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = [
    'DunnPair',
    'TransparencyResult',
    'dunn',
    'integral_time_scale',
    'kruskal_wallis',
    'transparency_test',
]

ALPHA = 0.05


@dataclass(frozen=True)
class DunnPair:
    """Dunn comparison of two groups (see module notes for the formulas)."""

    group_a: str
    group_b: str
    mean_rank_a: float
    mean_rank_b: float
    mean_rank_diff: float
    std_error: float
    z: float
    p: float
    p_adjusted: float
    verdict: str
    r: float
    cliffs_delta: float


@dataclass(frozen=True)
class TransparencyResult:
    """Kruskal-Wallis and Dunn results of one signal and one group set."""

    signal: str
    group_set: str
    variant: str
    groups: tuple[str, ...]
    n: tuple[int, ...]
    thinning_step: int
    h: float
    p: float
    epsilon_squared: float
    pairs: tuple[DunnPair, ...]


def kruskal_wallis(samples: Sequence[np.ndarray]) -> tuple[float, float, float]:
    """Kruskal-Wallis H, p and epsilon-squared.

    Parameters
    ----------
    samples : Sequence[numpy.ndarray]
        One array per group (at least two groups).

    Returns
    -------
    tuple[float, float, float]
        ``H`` [-], ``p`` [-], ``E2 = H/(N-1)`` [-].
    """
    res = stats.kruskal(*samples)
    n = sum(len(s) for s in samples)
    return float(res.statistic), float(res.pvalue), float(res.statistic) / (n - 1)


def dunn(samples: Sequence[np.ndarray], names: Sequence[str]) -> list[DunnPair]:
    """Pairwise Dunn tests with Bonferroni adjustment, all pairs in order (i < j).

    Parameters
    ----------
    samples : Sequence[numpy.ndarray]
        One array per group.
    names : Sequence[str]
        Group names.

    Returns
    -------
    list[DunnPair]
        One entry per pair.
    """
    import pandas as pd  # noqa: PLC0415 -- cold start: pandas loads only for Dunn tests
    import scikit_posthocs as sp  # noqa: PLC0415 -- cold start: only for Dunn tests

    sizes = np.array([len(s) for s in samples])
    pooled = np.concatenate([np.asarray(s, dtype=float) for s in samples])
    labels = np.repeat(np.arange(len(samples)), sizes)
    n = len(pooled)
    ranks = stats.rankdata(pooled)
    mean_ranks = np.bincount(labels, weights=ranks) / sizes
    _, counts = np.unique(pooled, return_counts=True)
    ties = float(np.sum(counts.astype(float) ** 3 - counts))
    var = n * (n + 1) / 12.0 - ties / (12.0 * (n - 1))
    k = len(samples)
    m = k * (k - 1) // 2
    frame = pd.DataFrame({'v': pooled, 'g': labels})
    p_sp = sp.posthoc_dunn(frame, val_col='v', group_col='g', p_adjust=None).to_numpy()
    pairs = []
    for i in range(k):
        for j in range(i + 1, k):
            diff = mean_ranks[i] - mean_ranks[j]
            se = float(np.sqrt(var * (1.0 / sizes[i] + 1.0 / sizes[j])))
            z = diff / se if se > 0 else 0.0
            p = float(p_sp[i, j])
            p_adj = min(1.0, p * m)
            pair_ranks = stats.rankdata(np.concatenate([samples[i], samples[j]]))
            u_a = pair_ranks[: sizes[i]].sum() - sizes[i] * (sizes[i] + 1) / 2.0
            delta = 2.0 * u_a / (sizes[i] * sizes[j]) - 1.0
            pairs.append(
                DunnPair(
                    names[i],
                    names[j],
                    float(mean_ranks[i]),
                    float(mean_ranks[j]),
                    float(diff),
                    se,
                    float(z),
                    p,
                    p_adj,
                    'same transparency' if p_adj > ALPHA else 'different',
                    float(abs(z) / np.sqrt(sizes[i] + sizes[j])),
                    float(delta),
                )
            )
    return pairs


def integral_time_scale(x: np.ndarray, step_s: float) -> float:
    """Integral time scale of a series from its autocorrelation function.

    Parameters
    ----------
    x : numpy.ndarray
        Evenly sampled series [unit].
    step_s : float
        Sample spacing [s].

    Returns
    -------
    float
        ``T`` [s]: trapezoidal integral of the autocorrelation up to its first zero
        crossing; ``step_s / 2`` for a constant or white series.
    """
    x = np.asarray(x, dtype=float) - np.mean(x)
    n = len(x)
    if n < 2 or not np.any(x):
        return step_s / 2
    size = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, size)
    acf = np.fft.irfft(spec * np.conj(spec), size)[:n]
    acf /= acf[0]
    neg = np.flatnonzero(acf <= 0)
    stop = int(neg[0]) if len(neg) else n
    return float(step_s * (np.sum(acf[:stop]) - 0.5))


def transparency_test(
    samples: Sequence[np.ndarray],
    names: Sequence[str],
    signal: str,
    group_set: str,
    step_s: float,
    thin: bool = False,
) -> TransparencyResult:
    """Kruskal-Wallis plus Dunn for one signal, optionally thinned to independent samples.

    Parameters
    ----------
    samples : Sequence[numpy.ndarray]
        Series per group on a common grid.
    names : Sequence[str]
        Group names.
    signal : str
        Signal name (for the record).
    group_set : str
        Name of the group set.
    step_s : float
        Grid spacing [s].
    thin : bool
        Keep every ``ceil(2 T / step_s)``-th sample (``T`` the largest integral time
        scale of the groups) before testing.

    Returns
    -------
    TransparencyResult
        Test results.
    """
    step = 1
    if thin:
        t_int = max(integral_time_scale(s, step_s) for s in samples)
        step = max(1, int(np.ceil(2 * t_int / step_s)))
        samples = [np.asarray(s)[::step] for s in samples]
    h, p, eps2 = kruskal_wallis(samples)
    return TransparencyResult(
        signal,
        group_set,
        'thinned' if thin else 'all samples',
        tuple(names),
        tuple(len(s) for s in samples),
        step,
        h,
        p,
        eps2,
        tuple(dunn(samples, names)),
    )

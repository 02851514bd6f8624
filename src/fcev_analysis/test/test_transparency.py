# SPDX-License-Identifier: Apache-2.0
"""Kruskal-Wallis and Dunn against scipy and a worked example."""

from __future__ import annotations

import numpy as np
import scikit_posthocs as sp
from numpy.testing import assert_allclose
from scipy import stats

from fcev_analysis.transparency import dunn, integral_time_scale, kruskal_wallis, transparency_test

# Worked example. Pooled sorted: 1 2 3 3 4 5 6 7 8 9 (N = 10), ranks 1 2 3.5 3.5 5 6 7 8 9 10.
A, B, C = [1.0, 2.0, 3.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0, 9.0]
# Rank sums 6.5, 14.5, 34 -> mean ranks 13/6, 29/6, 8.5.
MEAN_RANKS = (6.5 / 3, 14.5 / 3, 8.5)
# One tie of size 2: sum(t^3 - t) = 6.
# H = (12/110 * (6.5^2/3 + 14.5^2/3 + 34^2/4) - 33) / (1 - 6/990).
H_HAND = (12 / 110 * (6.5**2 / 3 + 14.5**2 / 3 + 34**2 / 4) - 33) / (1 - 6 / 990)
# Dunn variance N(N+1)/12 - 6/(12*9) = 9.1111...; SE = sqrt(var*(1/na + 1/nb)).
EXPECTED = {
    # pair: (mean-rank diff, SE, z, p, p_bonferroni (x3), verdict)
    ('A', 'B'): (
        -8 / 3,
        2.4645636680909813,
        -1.082003561600919,
        0.27925094536873774,
        0.8377528361062132,
        'same transparency',
    ),
    ('A', 'C'): (
        -19 / 3,
        2.3053882134718253,
        -2.747187348457716,
        0.006010878791456466,
        0.018032636374369398,
        'different',
    ),
    ('B', 'C'): (
        -11 / 3,
        2.3053882134718253,
        -1.5904768859492038,
        0.1117273516812787,
        0.33518205504383614,
        'same transparency',
    ),
}


def test_kruskal_equals_scipy_and_hand_value():
    h, p, eps2 = kruskal_wallis([np.array(A), np.array(B), np.array(C)])
    ref = stats.kruskal(A, B, C)
    assert h == ref.statistic
    assert p == ref.pvalue
    assert_allclose(h, H_HAND, rtol=1e-12)
    assert_allclose(h, 7.756097560975604, rtol=1e-12)
    assert_allclose(p, np.exp(-H_HAND / 2), rtol=1e-12)  # chi2 with 2 dof
    assert_allclose(eps2, H_HAND / 9, rtol=1e-12)


def test_dunn_worked_example():
    pairs = dunn([np.array(A), np.array(B), np.array(C)], ['A', 'B', 'C'])
    assert [(x.group_a, x.group_b) for x in pairs] == list(EXPECTED)
    for pair in pairs:
        diff, se, z, p, p_adj, verdict = EXPECTED[(pair.group_a, pair.group_b)]
        assert_allclose(pair.mean_rank_diff, diff, rtol=1e-12)
        assert_allclose(pair.std_error, se, rtol=1e-12)
        assert_allclose(pair.z, z, rtol=1e-12)
        assert_allclose(pair.p, p, rtol=1e-9)
        assert_allclose(pair.p_adjusted, p_adj, rtol=1e-9)
        assert pair.verdict == verdict
        assert_allclose(
            pair.r, abs(z) / np.sqrt(len(A) + (len(C) if pair.group_b == 'C' else len(B)))
        )
    assert_allclose([pairs[0].mean_rank_a, pairs[0].mean_rank_b, pairs[1].mean_rank_b], MEAN_RANKS)
    # A lies entirely below C: Cliff's delta -1. A vs B: 8 of 9 pairs a < b, one tie (3, 3):
    # delta = (#(a > b) - #(a < b)) / 9 = -8/9.
    assert_allclose(pairs[1].cliffs_delta, -1.0)
    assert_allclose(pairs[0].cliffs_delta, -8 / 9)


def test_dunn_bonferroni_matches_scikit_posthocs():
    rng = np.random.default_rng(3)
    groups = [np.round(rng.normal(m, 1.0, 40), 1) for m in (0.0, 0.2, 1.0, 1.1)]
    pairs = dunn(groups, list('abcd'))
    frame = {'v': np.concatenate(groups), 'g': np.repeat(np.arange(4), 40)}
    import pandas as pd

    adj = sp.posthoc_dunn(
        pd.DataFrame(frame), val_col='v', group_col='g', p_adjust='bonferroni'
    ).to_numpy()
    got = {(p.group_a, p.group_b): p.p_adjusted for p in pairs}
    for i, j in [(0, 1), (0, 2), (1, 3), (2, 3)]:
        assert_allclose(got['abcd'[i], 'abcd'[j]], adj[i, j], rtol=1e-10)


def test_integral_time_scale_of_ar1():
    # AR(1) with coefficient a at step dt: rho_k = a^k, T = dt * (1/(1-a) - 1/2).
    rng = np.random.default_rng(1)
    a, dt, n = 0.9, 0.1, 200_000
    noise = rng.normal(size=n)
    x = np.empty(n)
    x[0] = 0.0
    for k in range(1, n):
        x[k] = a * x[k - 1] + noise[k]
    assert_allclose(integral_time_scale(x, dt), dt * (1 / (1 - a) - 0.5), rtol=0.1)
    assert_allclose(integral_time_scale(rng.normal(size=50_000), dt), dt / 2, atol=0.02)


def test_thinning_reduces_sample_size_and_raises_p():
    t = np.arange(0, 600, 0.1)
    x = np.sin(2 * np.pi * t / 60)
    samples = [x, x + 0.05, x + 0.1]
    full = transparency_test(samples, ['a', 'b', 'c'], 'x', 'set', 0.1, thin=False)
    thin = transparency_test(samples, ['a', 'b', 'c'], 'x', 'set', 0.1, thin=True)
    assert thin.thinning_step > 10
    assert thin.n[0] == len(x[:: thin.thinning_step])
    assert thin.p > full.p

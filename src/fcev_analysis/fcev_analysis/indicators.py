# SPDX-License-Identifier: Apache-2.0
"""Fidelity indicators p and p_n (docs/models.md, Analysis indicators).

For a signal ``v`` of a delayed, compensated run, the no-delay reference ``v_i`` and the
uncompensated run ``v_d`` at the same delay (on the same link where several uncompensated
runs share the delay, :func:`fcev_analysis.runs.same_link`):

    p   = ||v - v_i||_2
    p_n = ||v - v_i||_2 / ||v_d - v_i||_2

Notes
-----
Discretisation of the norm: the continuous L2 norm over the common time span,
``||e||_2 = sqrt(integral e(t)^2 dt)``, evaluated exactly for the piecewise-linear
interpolant of the samples on the common grid:
``||e||_2^2 = sum_k dt_k (e_k^2 + e_k e_{k+1} + e_{k+1}^2) / 3``. Refining the grid
therefore leaves the norm unchanged (the linear resampling reproduces the same
interpolant), and coarsening it changes it only by the error of the coarser
interpolation. ``p`` therefore has the unit of the signal times sqrt(s) (e.g.
m/s*sqrt(s)); ``p_n`` is dimensionless and, being a ratio of two norms on the same
grid, nearly independent of the grid spacing. ``p_n < 1``: the compensator brings the
run closer to the reference than no compensation; ``> 1``: it hurts.

An experiment without bags records ``p`` of every run in its manifest
(:func:`reference_distances`, computed by the engine on the recording grid), and
``p_n`` is the ratio of two of them (:mod:`fcev_analysis.metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .runs import SIGNALS

if TYPE_CHECKING:
    from collections.abc import Mapping

    from .runs import RunSet

__all__ = [
    'IndicatorRow',
    'compute_indicators',
    'l2_norm',
    'normalized_indicator',
    'reference_distances',
]


def l2_norm(error: np.ndarray, time_s: np.ndarray) -> float:
    """L2 norm of the piecewise-linear interpolant of a sampled signal.

    Parameters
    ----------
    error : numpy.ndarray
        Samples [unit].
    time_s : numpy.ndarray
        Sample times [s], increasing.

    Returns
    -------
    float
        Norm [unit*sqrt(s)].
    """
    e = np.asarray(error, dtype=float)
    dt = np.diff(np.asarray(time_s, dtype=float))
    a, b = e[:-1], e[1:]
    return float(np.sqrt(np.sum(dt * (a * a + a * b + b * b)) / 3.0))


def normalized_indicator(
    v: np.ndarray, v_i: np.ndarray, v_d: np.ndarray, time_s: np.ndarray
) -> tuple[float, float]:
    """``(p, p_n)`` of one signal on a common grid.

    Parameters
    ----------
    v, v_i, v_d : numpy.ndarray
        Compensated, reference and uncompensated run [unit].
    time_s : numpy.ndarray
        Common grid [s].

    Returns
    -------
    tuple[float, float]
        ``p`` [unit*sqrt(s)] and ``p_n`` [-]; ``p_n`` is NaN when ``v_d == v_i``.
    """
    p = l2_norm(v - v_i, time_s)
    den = l2_norm(v_d - v_i, time_s)
    return p, (p / den if den > 0 else float('nan'))


def reference_distances(
    values: Mapping[str, np.ndarray], reference: Mapping[str, np.ndarray], time_s: np.ndarray
) -> dict[str, float]:
    """``p`` of every signal of :data:`~fcev_analysis.runs.SIGNALS` from samples on one grid.

    Parameters
    ----------
    values, reference : Mapping[str, numpy.ndarray]
        Samples of the run and of the reference per signal name [unit].
    time_s : numpy.ndarray
        Their common sample times [s].

    Returns
    -------
    dict[str, float]
        ``||v - v_i||_2`` per signal [unit*sqrt(s)].
    """
    return {
        signal: l2_norm(np.asarray(values[signal]) - np.asarray(reference[signal]), time_s)
        for signal in SIGNALS
    }


@dataclass(frozen=True)
class IndicatorRow:
    """One indicator: run, signal, p [unit*sqrt(s)], p_n [-], unit of p."""

    run_id: str
    delay: str
    config: str
    signal: str
    p: float
    p_n: float
    unit: str


def compute_indicators(
    runset: RunSet, grid_period_s: float | None = None, window_s: tuple[float, float] | None = None
) -> list[IndicatorRow]:
    """Indicators of every delayed run and signal.

    Parameters
    ----------
    runset : RunSet
        Runs.
    grid_period_s : float or None
        Spacing of the common grid [s], default the recording period.
    window_s : tuple[float, float] or None
        Restrict the norms to this time window [s]; default the whole common span.

    Returns
    -------
    list[IndicatorRow]
        Rows ordered by delay, then run order; the uncompensated runs have ``p_n = 1``.
    """
    grid = runset.grid(grid_period_s)
    if window_s is not None:
        grid = grid[(grid >= window_s[0]) & (grid <= window_s[1])]
    ref = runset.reference
    rows = []
    for delay in runset.delays:
        for run in runset.runs:
            if run.spec.delay_s != delay:
                continue
            plain = runset.uncompensated(delay, run.spec.link)
            for signal, (_, _, unit) in SIGNALS.items():
                v_i = runset.resampled(ref, signal, grid)
                v_d = runset.resampled(plain, signal, grid)
                v = runset.resampled(run, signal, grid)
                p, p_n = normalized_indicator(v, v_i, v_d, grid)
                rows.append(
                    IndicatorRow(
                        run.spec.run_id,
                        run.spec.delay_label,
                        run.spec.config_label,
                        signal,
                        p,
                        p_n,
                        f'{unit}*sqrt(s)',
                    )
                )
    return rows

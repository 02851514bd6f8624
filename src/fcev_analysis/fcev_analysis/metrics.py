# SPDX-License-Identifier: Apache-2.0
"""Indicators and energies of runs recorded without bags, from the manifest's metrics alone.

An experiment with ``bags: false`` keeps, per run, the manifest entry's ``summary``
(``fcev_bringup.engine.manifest.run_summary``): the engine's energies, final SOC and
distance, and ``p``, the distance ``||v - v_i||_2`` of each signal from the experiment's
reference run on the recording grid
(:func:`fcev_analysis.indicators.reference_distances`). From these:

    p_n = p / p_d

with ``p_d`` the ``p`` of the uncompensated run at the same delay on the same link
(:func:`fcev_analysis.runs.same_link`), which is the indicator of
:mod:`fcev_analysis.indicators` (the same norm of the same samples; the reports of the
same experiment with and without bags agree to rounding).

Energies: the summary's are the engine's totals, integrated every step, not trapezoidal
integrals of the recorded 0.1 s samples as :mod:`fcev_analysis.energy` computes from a
bag; the two agree to about the step's share of the power changes (well under 1 %).

Disk: :func:`disk_per_run` measures what each run occupies in the results directory, its
bag (the sizes of the files under the bag directory) and its share of the manifest.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .energy import EnergyRow
from .errors import RunSetError
from .indicators import IndicatorRow
from .runs import SIGNALS, reference_spec, same_link

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .runs import RunSpec

__all__ = [
    'DiskUse',
    'disk_lines',
    'disk_per_run',
    'manifest_delays',
    'manifest_energy',
    'manifest_indicators',
    'metrics_only',
]


def metrics_only(specs: Sequence[RunSpec]) -> bool:
    """True when no run has a bag (an experiment with ``bags: false``)."""
    return all(s.bag is None for s in specs)


def manifest_delays(specs: Sequence[RunSpec]) -> list[tuple[float, float]]:
    """Non-zero delays, sorted (as :attr:`fcev_analysis.runs.RunSet.delays`)."""
    return sorted({s.delay_s for s in specs if not s.is_reference})


def _p(spec: RunSpec, signal: str) -> float:
    summary = spec.summary or {}
    p = summary.get('p')
    if not isinstance(p, dict) or signal not in p:
        msg = (
            f'run {spec.run_id}: its manifest summary has no p.{signal} (a run recorded '
            'without bags needs the distances from the reference that the engine writes '
            'into the manifest; the experiment needs its reference run)'
        )
        raise RunSetError(msg)
    return float(p[signal])


def manifest_indicators(specs: Sequence[RunSpec]) -> list[IndicatorRow]:
    """``p`` and ``p_n`` of every delayed run and signal from the manifest summaries.

    Returns
    -------
    list[IndicatorRow]
        Ordered as :func:`fcev_analysis.indicators.compute_indicators`: by delay, then run
        order.

    Raises
    ------
    RunSetError
        No reference, a delay without an uncompensated run, or a summary without ``p``.
    """
    reference_spec(specs)
    rows = []
    for delay in manifest_delays(specs):
        for spec in specs:
            if spec.delay_s != delay:
                continue
            plain = same_link(specs, delay, spec.link)
            for signal, (_, _, unit) in SIGNALS.items():
                p, den = _p(spec, signal), _p(plain, signal)
                rows.append(
                    IndicatorRow(
                        spec.run_id,
                        spec.delay_label,
                        spec.config_label,
                        signal,
                        p,
                        p / den if den > 0 else math.nan,
                        f'{unit}*sqrt(s)',
                    )
                )
    return rows


def manifest_energy(specs: Sequence[RunSpec]) -> list[EnergyRow]:
    """Energy figures of every run from the manifest summaries (module notes).

    Raises
    ------
    RunSetError
        A run without a summary or with a figure missing from it.
    """
    rows = []
    keys = ('h2_consumed_g', 'fc_energy_kj', 'battery_energy_kj', 'final_soc', 'distance_m')
    for spec in specs:
        summary = spec.summary or {}
        missing = [k for k in keys if k not in summary]
        if missing:
            msg = f'run {spec.run_id}: its manifest summary lacks {", ".join(missing)}'
            raise RunSetError(msg)
        h2, fc, bat, soc, dist = (float(summary[k]) for k in keys)
        per100 = h2 / 1000.0 / (dist / 100e3) if dist > 0 else math.nan
        rows.append(
            EnergyRow(
                spec.run_id,
                spec.delay_label,
                spec.config_label,
                h2,
                fc,
                bat,
                fc + bat,
                soc,
                dist,
                per100,
            )
        )
    return rows


@dataclass(frozen=True)
class DiskUse:
    """Disk one run occupies: its bag [B] (0 without one) and its share of the manifest [B]."""

    run_id: str
    bag_bytes: int
    manifest_bytes: int

    @property
    def total_bytes(self) -> int:
        """Bag and manifest share [B]."""
        return self.bag_bytes + self.manifest_bytes


def _tree_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(
        (Path(root) / name).stat().st_size for root, _, names in os.walk(path) for name in names
    )


def disk_per_run(specs: Sequence[RunSpec], description: Path | None) -> list[DiskUse]:
    """What each run occupies in the results directory.

    Parameters
    ----------
    specs : Sequence[RunSpec]
        The runs.
    description : pathlib.Path or None
        The manifest (or run description) the runs came from; each run's share is its
        size divided by the number of runs (0 without one).

    Returns
    -------
    list[DiskUse]
        One per run, in run order; a bag directory that does not exist counts 0 B.
    """
    share = 0
    if description is not None and description.is_file():
        share = round(description.stat().st_size / max(1, len(specs)))
    return [
        DiskUse(
            s.run_id,
            _tree_bytes(s.bag) if s.bag is not None and s.bag.exists() else 0,
            share,
        )
        for s in specs
    ]


def _size(n_bytes: float) -> str:
    for unit, scale in (('GB', 1e9), ('MB', 1e6), ('kB', 1e3)):
        if n_bytes >= scale:
            return f'{n_bytes / scale:.3g} {unit}'
    return f'{n_bytes:.0f} B'


def disk_lines(rows: Sequence[DiskUse], simulated_s: float) -> list[str]:
    """Sentences on the disk used per run, total and extrapolated to 1000 runs."""
    if not rows:
        return []
    n = len(rows)
    bags = sorted(r.bag_bytes for r in rows)
    total = sum(r.total_bytes for r in rows)
    per_run = total / n
    median_bag = bags[n // 2] if n % 2 else (bags[n // 2 - 1] + bags[n // 2]) / 2
    with_bags = sum(1 for b in bags if b > 0)
    what = (
        f'bag median {_size(median_bag)} ({with_bags} of {n} runs have a bag)'
        if with_bags
        else 'no bags (metrics only)'
    )
    return [
        f'Disk used per run ({simulated_s:g} s simulated): {_size(per_run)} on average, '
        f'{what}, manifest {_size(rows[0].manifest_bytes)} per run; '
        f'{_size(total)} for the {n} runs, about {_size(1000 * per_run)} per 1000 such runs.'
    ]

# SPDX-License-Identifier: Apache-2.0
"""The results directory's ``manifest.json``: run entries, headline numbers, summary table.

Both engines (offline and the live graph, :mod:`fcev_bringup.graph`) write one entry per
finished run (``docs/design.md``, "Bag layout"); :func:`write_manifest` replaces the file
atomically, so it always lists exactly the complete bags.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fcev_common.contract import DIRECTION_NAMES

from .simulate import EngineResult, balance_errors

if TYPE_CHECKING:
    from ..experiment import Experiment, RunConfig

__all__ = [
    'jsonable',
    'manifest_entry',
    'read_manifest',
    'run_summary',
    'summary_rows',
    'write_manifest',
]


def run_summary(result: EngineResult, index: int) -> dict[str, Any]:
    """Headline numbers of one run (the manifest entry's ``summary``).

    Returns
    -------
    dict
        ``distance_m`` [m], ``h2_consumed_g`` [g], ``fc_energy_kj``, ``battery_energy_kj``
        [kJ], ``final_soc`` [-], ``simulated_s`` [s] and the relative ``balance`` errors of
        :func:`~fcev_bringup.engine.simulate.balance_errors`.
    """
    errors = balance_errors(result)
    return {
        'distance_m': float(result.final('site2.distance')[index]),
        'h2_consumed_g': float(result.final('site1.h2_consumed')[index] * 1e3),
        'fc_energy_kj': float(result.total('fc_energy')[index] / 1e3),
        'battery_energy_kj': float(result.total('battery_energy')[index] / 1e3),
        'final_soc': float(result.final('site1.soc')[index]),
        'simulated_s': result.n_steps * result.dt_s,
        'balance': {key: float(value[index]) for key, value in errors.items()},
    }


def manifest_entry(
    experiment: Experiment,
    run: RunConfig,
    wall_time_s: float,
    summary: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Manifest entry of a finished run.

    Parameters
    ----------
    experiment : Experiment
        The experiment the run belongs to.
    run : RunConfig
        The run.
    wall_time_s : float
        Wall time the run took [s].
    summary : dict, optional
        Headline numbers (:func:`run_summary`).

    Returns
    -------
    dict
        ``id``, ``delay_s``, ``compensator``, ``lambda``, ``seed``, ``bag`` (relative
        path), ``wall_time_s``, ``config`` (the resolved configuration) and ``summary``.
    """
    entry = {
        'id': run.id,
        'delay_s': run.delay_s,
        'compensator': run.compensator.kind,
        'lambda': run.compensator.lambda_per_s,
        'seed': run.seed,
        'bag': f'bags/{run.id}',
        'wall_time_s': round(float(wall_time_s), 6),
        'config': experiment.resolved(run),
    }
    if summary is not None:
        entry['summary'] = summary
    return entry


def summary_rows(entries: Sequence[dict[str, Any]]) -> list[tuple[str, ...]]:
    """Rows of the command line's summary table, one per manifest entry.

    Columns: run id, the delays of both directions [s], compensator, lambda [1/s],
    distance [km], hydrogen [g], final SOC [-] and wall time [s] ("-" when unknown).
    """
    rows = []
    for e in entries:
        s = e.get('summary', {})

        def num(key: str, scale: float = 1.0, fmt: str = '{:.3f}', s: dict[str, Any] = s) -> str:
            return fmt.format(s[key] * scale) if key in s else '-'

        rows.append(
            (
                e['id'],
                *(f'{e["delay_s"][d]:g}' for d in DIRECTION_NAMES),
                e['compensator'],
                f'{e["lambda"]:g}',
                num('distance_m', 1e-3),
                num('h2_consumed_g', fmt='{:.2f}'),
                num('final_soc', fmt='{:.4f}'),
                f'{e["wall_time_s"]:.2f}',
            )
        )
    return rows


def write_manifest(out_dir: str | os.PathLike[str], entries: Sequence[dict[str, Any]]) -> Path:
    """Write ``<out>/manifest.json`` atomically (temporary file, then rename).

    Parameters
    ----------
    out_dir : path-like
        Results directory.
    entries : sequence of dict
        Run entries (see ``docs/design.md``, "Bag layout").

    Returns
    -------
    pathlib.Path
        Path of the manifest.
    """
    path = Path(out_dir) / 'manifest.json'
    tmp = path.with_suffix('.json.tmp')
    text = json.dumps({'runs': list(entries)}, indent=1, allow_nan=True) + '\n'
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)
    return path


def read_manifest(out_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Run entries of ``<out>/manifest.json`` (empty if there is none)."""
    path = Path(out_dir) / 'manifest.json'
    if not path.is_file():
        return []
    return list(json.loads(path.read_text(encoding='utf-8')).get('runs', []))


def jsonable(value: Any) -> Any:
    """``value`` as it reads back from the manifest (tuples become lists, keys strings)."""
    return json.loads(json.dumps(value, allow_nan=True))

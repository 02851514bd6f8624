# SPDX-License-Identifier: Apache-2.0
"""The results directory's ``manifest.json``: run entries, headline numbers, summary table.

Both engines (offline and the live graph, :mod:`fcev_bringup.graph`) write one entry per
finished run (``docs/design.md``, "Bag layout"); :func:`write_manifest` replaces the file
atomically and durably (fsync of the file and of the directory), so it always lists
exactly the complete bags, also after a power cut.

A run holds the results directory's lock (:func:`results_lock`, ``<out>/.lock``) while it
writes, so two runs never write into one directory, and existing bags are replaced only
when the caller says so (:func:`check_bags_replaceable`).
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from fcev_common.contract import DIRECTION_NAMES
from fcev_rig.model import RIG_OUTPUTS

from ..bagwriter import write_atomic
from ..errors import ExperimentError
from .simulate import EngineResult, balance_errors

if TYPE_CHECKING:
    from ..experiment import Experiment, RunConfig

__all__ = [
    'LOCK_NAME',
    'check_bags_replaceable',
    'holding_results_lock',
    'jsonable',
    'manifest_entry',
    'read_manifest',
    'recorded_signals',
    'results_lock',
    'run_summary',
    'summary_rows',
    'write_manifest',
]

#: Lock file of a results directory, held by the run that writes into it.
LOCK_NAME = '.lock'

_F = TypeVar('_F', bound=Callable[..., Any])


#: The recorded outputs the bag writes as the signals of ``fcev_analysis.runs.SIGNALS``
#: (``engine/bags.py``): signal -> output name of :meth:`EngineResult.signal`.
_SIGNAL_OUTPUTS = {
    'vehicle_speed': 'site2.vehicle_speed',
    'fuel_cell_power': 'site1.fc_power',
    'battery_power': 'site1.bat_power',
    'motor_torque': 'site2.motor_torque',
}


def recorded_signals(result: EngineResult, index: int) -> dict[str, np.ndarray]:
    """The analysis signals of one run as its bag records them, on the recording grid.

    The fuel cell power is the rig's measurement when the fuel cell is a rig.
    """
    out = {name: result.signal(column)[index] for name, column in _SIGNAL_OUTPUTS.items()}
    rig = result.fuel_cell_rig
    if rig is not None and rig.shape[1]:
        out['fuel_cell_power'] = rig[index][:, RIG_OUTPUTS.index('power')]
    return out


def run_summary(
    result: EngineResult, index: int, reference: dict[str, np.ndarray] | None = None
) -> dict[str, Any]:
    """Headline numbers of one run (the manifest entry's ``summary``).

    Parameters
    ----------
    result : EngineResult
        The batch the run belongs to.
    index : int
        The run's index in it.
    reference : dict, optional
        :func:`recorded_signals` of the experiment's reference run: adds ``p``.

    Returns
    -------
    dict
        ``distance_m`` [m], ``h2_consumed_g`` [g], ``fc_energy_kj``, ``battery_energy_kj``
        [kJ], ``final_soc`` [-], ``simulated_s`` [s], the relative ``balance`` errors of
        :func:`~fcev_bringup.engine.simulate.balance_errors` and, with ``reference``,
        ``p``: per signal of ``fcev_analysis.runs.SIGNALS`` the distance
        ``||v - v_i||_2`` from the reference on the recording grid
        (``fcev_analysis.indicators.reference_distances``) [signal unit*sqrt(s)].
    """
    errors = balance_errors(result)
    summary = {
        'distance_m': float(result.final('site2.distance')[index]),
        'h2_consumed_g': float(result.final('site1.h2_consumed')[index] * 1e3),
        'fc_energy_kj': float(result.total('fc_energy')[index] / 1e3),
        'battery_energy_kj': float(result.total('battery_energy')[index] / 1e3),
        'final_soc': float(result.final('site1.soc')[index]),
        'simulated_s': result.n_steps * result.dt_s,
        'balance': {key: float(value[index]) for key, value in errors.items()},
    }
    if reference is not None:
        # fcev works without the analysis package, except for the metrics of runs without bags
        from fcev_analysis.indicators import (  # noqa: PLC0415 -- optional dependency
            reference_distances,
        )

        time_s = result.record_times_ns * 1e-9
        summary['p'] = reference_distances(recorded_signals(result, index), reference, time_s)
    return summary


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
        ``id``, ``delay_s``, ``compensator``, ``lambda``, ``seed``, ``reference`` (the
        experiment's ideal-link reference run), ``bag`` (relative path, ``None`` for an
        experiment without bags), ``wall_time_s``, ``config`` (the resolved
        configuration) and ``summary``.
    """
    entry = {
        'id': run.id,
        'delay_s': run.delay_s,
        'compensator': run.compensator.kind,
        'lambda': run.compensator.lambda_per_s,
        'seed': run.seed,
        'reference': run.reference,
        'bag': f'bags/{run.id}' if experiment.bags else None,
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
    """Write ``<out>/manifest.json`` atomically and durably (:func:`write_atomic`).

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
    text = json.dumps({'runs': list(entries)}, indent=1, allow_nan=True) + '\n'
    write_atomic(path, text)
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


@contextmanager
def results_lock(out_dir: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the lock of a results directory (created if needed) for the ``with`` block.

    The lock is an ``flock`` on ``<out>/.lock``, which holds the holder's pid; the kernel
    releases it when the holder exits, however it exits.

    Raises
    ------
    ExperimentError
        Another process holds the lock (the message names the directory and its pid).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors='replace').strip() or 'unknown'
        os.close(fd)
        msg = (
            f'{out}: another run is writing into this directory (pid {holder} holds {path}); '
            'wait for it to finish or use another --out directory'
        )
        raise ExperimentError(msg) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f'{os.getpid()}\n'.encode(), 0)
        yield path
    finally:
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def holding_results_lock(function: _F) -> _F:
    """Decorator: ``function(experiment, out_dir, ...)`` runs holding ``out_dir``'s lock
    (:func:`results_lock`)."""

    @functools.wraps(function)
    def locked(experiment: Any, out_dir: str | os.PathLike[str], *args: Any, **kwargs: Any) -> Any:
        with results_lock(out_dir):
            return function(experiment, out_dir, *args, **kwargs)

    return locked  # type: ignore[return-value]


def check_bags_replaceable(
    out_dir: str | os.PathLike[str],
    run_ids: Sequence[str],
    previous: Sequence[dict[str, Any]],
    *,
    force: bool,
) -> None:
    """Refuse to replace the existing bag directories of runs about to run, unless ``force``.

    A bag directory that an existing manifest does not list is what a run cut short left
    (the manifest lists exactly the complete bags) and may be replaced. Every other one is
    data: a directory without a manifest (``--out`` on someone else's results), or a bag
    that the manifest lists (its run's configuration changed since).

    Parameters
    ----------
    out_dir : path-like
        Results directory.
    run_ids : sequence of str
        Runs about to run.
    previous : sequence of dict
        Entries of the existing manifest (empty without one).
    force : bool
        Replace them anyway.

    Raises
    ------
    ExperimentError
        Naming the bag directories and how to proceed.
    """
    out = Path(out_dir)
    has_manifest = (out / 'manifest.json').is_file()
    listed = {entry.get('id') for entry in previous}
    kept = [
        out / 'bags' / run_id
        for run_id in run_ids
        if (out / 'bags' / run_id).exists() and (not has_manifest or run_id in listed)
    ]
    if kept and not force:
        why = 'the manifest lists them' if has_manifest else f'{out} has no manifest.json'
        names = ', '.join(str(p) for p in kept)
        msg = (
            f'{names}: existing bag directories would be replaced ({why}); move them away, '
            'use another --out directory, or pass --force to replace them'
        )
        raise ExperimentError(msg)

# SPDX-License-Identifier: Apache-2.0
"""Running an experiment: batches, worker processes, progress events, the manifest.

:func:`run_experiment` splits the runs into batches (one per worker process), simulates
each batch (:func:`fcev_bringup.engine.simulate.simulate`) and writes its bags
(:func:`fcev_bringup.engine.bags.write_bag`); the workers report progress events through
a queue, and the manifest is rewritten after every finished run.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import shutil
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ExperimentError, ParameterError
from .bags import write_bag
from .manifest import (
    check_bags_replaceable,
    holding_results_lock,
    jsonable,
    manifest_entry,
    read_manifest,
    run_summary,
    write_manifest,
)
from .simulate import simulate

if TYPE_CHECKING:
    from ..experiment import Experiment, RunConfig

__all__ = ['EVENTS', 'Progress', 'run_experiment']

#: Events passed to the progress callback of :func:`run_experiment`.
EVENTS = ('simulate', 'bag', 'done')

Progress = Callable[[str, str, int, int], None]


def _batch_runs(
    experiment: Experiment,
    runs: Sequence[RunConfig],
    out_dir: Path,
    emit: Callable[[tuple[Any, ...]], None],
) -> None:
    """Simulate a batch and write its bags; ``emit`` receives the progress events."""
    ids = [run.id for run in runs]

    def sim_progress(done: int, total: int) -> None:
        for run_id in ids:
            emit(('simulate', run_id, done, total))

    result = simulate(experiment, runs, progress=sim_progress)
    share = result.simulation_wall_s / len(runs)
    for index, run in enumerate(result.runs):
        start = time.perf_counter()
        write_bag(
            result,
            index,
            out_dir / 'bags' / run.id,
            progress=lambda done, total, rid=run.id: emit(('bag', rid, done, total)),
        )
        wall = share + time.perf_counter() - start
        emit(
            (
                'done',
                run.id,
                manifest_entry(experiment, run, wall, run_summary(result, index)),
                result.compile_wall_s,
            )
        )


_QUEUE: Any = None
#: How long the parent waits for a finished worker's last progress events [s].
_LAST_EVENTS_S = 30.0


def _init_worker(queue: Any) -> None:
    global _QUEUE  # noqa: PLW0603
    _QUEUE = queue
    # Ctrl-C reaches the whole process group. Only the parent handles it: a worker
    # interrupted inside the pool's call queue would leave its lock held, and the
    # pool's shutdown would then wait forever. The parent stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker(experiment: Experiment, run_ids: Sequence[str], out_dir: str) -> None:
    _batch_runs(experiment, [experiment.run(r) for r in run_ids], Path(out_dir), _QUEUE.put)


def _split(runs: Sequence[RunConfig], jobs: int) -> list[list[RunConfig]]:
    """Spread the runs over ``jobs`` batches, mixing cheap (hold) and costly runs."""
    ranked = sorted(runs, key=lambda r: r.compensator.kind == 'none')
    batches: list[list[RunConfig]] = [[] for _ in range(min(jobs, len(runs)))]
    for i, run in enumerate(ranked):
        batches[i % len(batches)].append(run)
    return [b for b in batches if b]


def _drain(queue: Any, handle: Callable[[tuple[Any, ...]], None]) -> None:
    while True:
        try:
            event = queue.get_nowait()
        except queue_module.Empty:
            return
        except (EOFError, OSError):
            return
        handle(event)


@holding_results_lock
def run_experiment(
    experiment: Experiment,
    out_dir: str | os.PathLike[str],
    *,
    jobs: int = 1,
    resume: bool = False,
    force: bool = False,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Run every run of an experiment and write ``<out>/manifest.json`` and the bags.

    Parameters
    ----------
    experiment : Experiment
        Validated experiment.
    out_dir : path-like
        Results directory (``manifest.json``, ``bags/<id>/``, ``report/``).
    jobs : int
        Worker processes; the runs are split into ``jobs`` batches.
    resume : bool
        Keep the runs of an existing manifest whose resolved configuration is unchanged
        and run the others; without it an existing manifest is an error.
    force : bool
        Replace existing bag directories of the runs to run that are data (no manifest,
        or listed in it: :func:`~fcev_bringup.engine.manifest.check_bags_replaceable`);
        without it they are an error and nothing is deleted.
    progress : callable, optional
        ``progress(event, run_id, done, total)`` with ``event`` in :data:`EVENTS`; for
        ``done``, ``done`` is the manifest entry and ``total`` the compile time [s].

    Returns
    -------
    list of dict
        The manifest entries, in experiment order.

    Raises
    ------
    ExperimentError
        ``out_dir`` holds a manifest and ``resume`` is false; bags would be replaced
        without ``force``; another run holds the directory's lock
        (:func:`~fcev_bringup.engine.manifest.results_lock`, held for the whole call).
    KeyboardInterrupt
        Re-raised after the finished runs are kept, a consistent manifest is written
        and the bag directories of unfinished runs are removed.

    Notes
    -----
    The manifest is rewritten atomically after every finished run, so it always lists
    exactly the complete bags. ``wall_time_s`` of a run is its share of its batch's time
    loop plus the time to write its bag.
    """
    out = Path(out_dir)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError('jobs', jobs, '-', 'an integer >= 1')
    previous = read_manifest(out) if out.exists() else []
    if (out / 'manifest.json').exists() and not resume:
        msg = f'{out / "manifest.json"} exists: use another --out directory or --resume'
        raise ExperimentError(msg)
    order = {run.id: i for i, run in enumerate(experiment.runs)}
    entries: dict[str, dict[str, Any]] = {}
    for entry in previous:
        run_id = entry.get('id')
        if (
            run_id in order
            and (out / entry.get('bag', '')).is_dir()
            and entry.get('config') == jsonable(experiment.resolved(experiment.run(run_id)))
        ):
            entries[run_id] = entry
    todo = [run for run in experiment.runs if run.id not in entries]
    check_bags_replaceable(out, [run.id for run in todo], previous, force=force)
    (out / 'bags').mkdir(parents=True, exist_ok=True)
    (out / 'report').mkdir(exist_ok=True)
    for run in todo:
        shutil.rmtree(out / 'bags' / run.id, ignore_errors=True)
    write_manifest(out, sorted(entries.values(), key=lambda e: order[e['id']]))

    def handle(event: tuple[Any, ...]) -> None:
        kind, run_id, done, total = event
        if kind == 'done':
            entries[run_id] = done
            write_manifest(out, sorted(entries.values(), key=lambda e: order[e['id']]))
        if progress is not None:
            progress(kind, run_id, done, total)

    try:
        if not todo:
            return sorted(entries.values(), key=lambda e: order[e['id']])
        batches = _split(todo, jobs)
        if len(batches) == 1:
            _batch_runs(experiment, batches[0], out, handle)
        else:
            _run_pool(experiment, batches, out, handle)
    finally:
        for run in experiment.runs:
            if run.id not in entries:
                shutil.rmtree(out / 'bags' / run.id, ignore_errors=True)
        write_manifest(out, sorted(entries.values(), key=lambda e: order[e['id']]))
    return sorted(entries.values(), key=lambda e: order[e['id']])


def _run_pool(
    experiment: Experiment,
    batches: Sequence[Sequence[RunConfig]],
    out: Path,
    handle: Callable[[tuple[Any, ...]], None],
) -> None:
    """One worker process (forked) per batch; their progress events go to ``handle``."""
    ctx = multiprocessing.get_context('fork')
    queue = ctx.Queue()
    expected = sum(len(b) for b in batches)
    finished = []

    def counted(event: tuple[Any, ...]) -> None:
        if event[0] == 'done':
            finished.append(event[1])
        handle(event)

    others = {child.pid for child in multiprocessing.active_children()}
    with ProcessPoolExecutor(
        len(batches), mp_context=ctx, initializer=_init_worker, initargs=(queue,)
    ) as pool:
        futures = {pool.submit(_worker, experiment, [r.id for r in b], str(out)) for b in batches}
        try:
            pending = set(futures)
            while pending:
                _drain(queue, counted)
                _, pending = wait(pending, timeout=0.05, return_when=FIRST_COMPLETED)
            for future in futures:
                future.result()
            # A worker's last events can still be in its queue's feeder thread when its
            # future completes: wait for every run's 'done' before the bags are judged.
            while len(finished) < expected:
                try:
                    counted(queue.get(timeout=_LAST_EVENTS_S))
                except queue_module.Empty:
                    break
            _drain(queue, counted)
        except BaseException:
            # Keep what has finished, then stop the workers: a run cut short leaves an
            # unfinished bag, which the caller removes. Events still on their way are
            # not read, since a worker stopped while writing one leaves it incomplete.
            _drain(queue, counted)
            for child in multiprocessing.active_children():
                if child.pid not in others:
                    child.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise

# SPDX-License-Identifier: Apache-2.0
"""Running an experiment: batches on Dask, progress events, the manifest.

:func:`run_experiment` splits the runs into batches, simulates each batch
(:func:`fcev_bringup.engine.simulate.simulate`) and writes its bags
(:func:`fcev_bringup.engine.bags.write_bag`) in the process that simulated it; the
manifest is rewritten after every finished run. Where the batches run:

- one batch (``jobs = 1``): in this process;
- several, on this host: Dask's local process scheduler (``dask.multiprocessing.get``)
  over worker processes forked from a fork server that has imported the engine, which
  report their progress events through a queue;
- on a Dask cluster (``scheduler='tcp://HOST:PORT'``), or on a ``distributed.LocalCluster``
  of ``jobs`` workers for a sweep of more than :data:`CLUSTER_RUNS` runs: tasks of at most
  :data:`CLUSTER_BATCH` runs; progress events through a ``distributed.Queue``, finished
  runs as the tasks' results. The workers write the bags into ``out_dir``, so a cluster
  needs it on a shared filesystem at the same path (``docs/sweeps.md``).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import queue as queue_module
import shutil
import signal
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import dask.multiprocessing

from ..errors import ExperimentError, ParameterError
from .bags import write_bag
from .manifest import (
    check_bags_replaceable,
    holding_results_lock,
    jsonable,
    manifest_entry,
    read_manifest,
    recorded_signals,
    run_summary,
    write_manifest,
)
from .simulate import simulate

if TYPE_CHECKING:
    from ..experiment import Experiment, RunConfig

__all__ = ['CLUSTER_BATCH', 'CLUSTER_RUNS', 'EVENTS', 'Progress', 'run_experiment']

#: Events passed to the progress callback of :func:`run_experiment`.
EVENTS = ('simulate', 'bag', 'done')
#: Sweeps of more runs than this run on a ``distributed.LocalCluster`` (without a scheduler).
CLUSTER_RUNS = 64
#: Most runs per task on a cluster (tasks small enough to balance, large enough to batch).
CLUSTER_BATCH = 16

Progress = Callable[[str, str, int, int], None]
#: A worker's event: (event, run ids, done, total); ``simulate`` names a batch's runs.
_Event = tuple[Any, ...]


def _batch_runs(
    experiment: Experiment,
    runs: Sequence[RunConfig],
    out_dir: Path,
    emit: Callable[[_Event], None],
) -> None:
    """Simulate a batch and write its bags; ``emit`` receives the progress events.

    Without bags (metrics only) the batch also simulates the experiment's reference run,
    so that every summary holds its distance ``p`` from it (:func:`run_summary`).
    """
    ids = tuple(run.id for run in runs)

    def sim_progress(done: int, total: int) -> None:
        emit(('simulate', ids, done, total))

    ref = None if experiment.bags else experiment.reference
    extra = [] if ref is None or ref.id in ids else [ref]
    result = simulate(experiment, [*runs, *extra], progress=sim_progress)
    signals = None if ref is None else recorded_signals(result, result.index(ref.id))
    share = result.simulation_wall_s / len(result.runs)
    for index, run in enumerate(result.runs):
        if run.id not in ids:
            continue
        start = time.perf_counter()
        if experiment.bags:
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
                manifest_entry(experiment, run, wall, run_summary(result, index, signals)),
                result.compile_wall_s,
            )
        )


_QUEUE: Any = None
#: How long the parent waits for a finished worker's last progress events [s].
_LAST_EVENTS_S = 30.0
#: Polling period of the tasks on a cluster [s].
_POLL_S = 0.05
#: Least time between two progress events of a task on a cluster [s].
_PROGRESS_S = 0.5


def _init_worker(queue: Any) -> None:
    global _QUEUE  # noqa: PLW0603
    _QUEUE = queue
    # Ctrl-C reaches the whole process group. Only the parent handles it: a worker
    # interrupted inside the pool's call queue would leave its lock held, and the
    # pool's shutdown would then wait forever. The parent stops the workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker(experiment: Experiment, run_ids: Sequence[str], out_dir: str) -> int:
    _batch_runs(experiment, [experiment.run(r) for r in run_ids], Path(out_dir), _QUEUE.put)
    return len(run_ids)


def _cluster_worker(
    experiment: Experiment, run_ids: Sequence[str], out_dir: str, queue_name: str
) -> list[_Event]:
    """A task on a Dask cluster: progress through the named queue, finished runs returned."""
    from distributed import Queue  # noqa: PLC0415 -- optional dependency: only on a cluster

    progress = Queue(queue_name)
    done: list[_Event] = []
    last = [-math.inf]

    def emit(event: _Event) -> None:
        # each put is a round trip through the scheduler: at most one per PROGRESS_S,
        # besides the last event of a simulation or a bag
        now = time.monotonic()
        if event[0] == 'done':
            done.append(event)
        elif event[2] == event[3] or now - last[0] >= _PROGRESS_S:
            last[0] = now
            progress.put(event)

    _batch_runs(experiment, [experiment.run(r) for r in run_ids], Path(out_dir), emit)
    return done


def _split(runs: Sequence[RunConfig], jobs: int) -> list[list[RunConfig]]:
    """Spread the runs over ``jobs`` batches, mixing cheap (hold) and costly runs."""
    ranked = sorted(runs, key=lambda r: r.compensator.kind == 'none')
    batches: list[list[RunConfig]] = [[] for _ in range(min(jobs, len(runs)))]
    for i, run in enumerate(ranked):
        batches[i % len(batches)].append(run)
    return [b for b in batches if b]


def _drain(queue: Any, handle: Callable[[_Event], None]) -> None:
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
    scheduler: str | None = None,
    cluster: bool | None = None,
) -> list[dict[str, Any]]:
    """Run every run of an experiment and write ``<out>/manifest.json`` and the bags.

    Parameters
    ----------
    experiment : Experiment
        Validated experiment.
    out_dir : path-like
        Results directory (``manifest.json``, ``bags/<id>/``, ``report/``).
    jobs : int
        Worker processes on this host (the runs are split into ``jobs`` batches), or the
        workers of the ``LocalCluster`` of a large sweep.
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
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://HOST:PORT``): run the batches on its
        cluster, whose workers see ``out_dir`` at the same path.
    cluster : bool, optional
        Without ``scheduler``: run on a ``distributed.LocalCluster`` of ``jobs`` workers
        (``True``), on the local process scheduler (``False``), or on the cluster when
        more than :data:`CLUSTER_RUNS` runs are to run (``None``).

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
    loop plus the time to write its bag. An experiment with ``bags: false`` writes the
    manifest only (``"bag": null``).
    """
    out = Path(out_dir)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError('jobs', jobs, '-', 'an integer >= 1')
    if scheduler is not None and not (isinstance(scheduler, str) and '://' in scheduler):
        raise ParameterError('scheduler', scheduler, '-', 'a Dask address tcp://HOST:PORT')
    previous = read_manifest(out) if out.exists() else []
    if (out / 'manifest.json').exists() and not resume:
        msg = f'{out / "manifest.json"} exists: use another --out directory or --resume'
        raise ExperimentError(msg)
    order = {run.id: i for i, run in enumerate(experiment.runs)}
    entries: dict[str, dict[str, Any]] = {}
    for entry in previous:
        run_id = entry.get('id')
        bag = entry.get('bag')
        if (
            run_id in order
            and ((out / bag).is_dir() if bag else not experiment.bags)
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

    def flush() -> None:
        write_manifest(out, sorted(entries.values(), key=lambda e: order[e['id']]))

    def handle(event: _Event, write: bool = True) -> None:
        kind, run_ids, done, total = event
        if kind == 'done':
            entries[run_ids] = done
            if write:
                flush()
        if progress is not None:
            for run_id in (run_ids,) if isinstance(run_ids, str) else run_ids:
                progress(kind, run_id, done, total)

    try:
        if not todo:
            return sorted(entries.values(), key=lambda e: order[e['id']])
        if cluster is None:
            cluster = len(todo) > CLUSTER_RUNS
        if scheduler is not None or cluster:
            _run_cluster(experiment, todo, out, handle, flush, scheduler, jobs)
        else:
            batches = _split(todo, jobs)
            if len(batches) == 1:
                _batch_runs(experiment, batches[0], out, handle)
            else:
                _run_local(experiment, batches, out, handle)
    finally:
        for run in experiment.runs:
            if run.id not in entries:
                shutil.rmtree(out / 'bags' / run.id, ignore_errors=True)
        write_manifest(out, sorted(entries.values(), key=lambda e: order[e['id']]))
    return sorted(entries.values(), key=lambda e: order[e['id']])


def _run_local(
    experiment: Experiment,
    batches: Sequence[Sequence[RunConfig]],
    out: Path,
    handle: Callable[[_Event], None],
) -> None:
    """Dask's local process scheduler, one worker process per batch; events to ``handle``.

    The workers are forked from a fork server (which imports this module once), not from
    this process: a child forked from a process that runs threads (DDS, Dask, a test
    process that used rclpy) inherits their locks and objects in whatever state they
    were; in the parallel test suite such workers died. A script that calls this needs
    the ``if __name__ == '__main__':`` guard, as for any non-fork start method.
    The Dask graph is computed in a thread; this thread reads the workers' progress
    events meanwhile, and it is the one Ctrl-C interrupts.
    """
    ctx = multiprocessing.get_context('forkserver')
    ctx.set_forkserver_preload([__name__])
    queue = ctx.Queue()
    expected = sum(len(b) for b in batches)
    finished = []

    def counted(event: _Event) -> None:
        if event[0] == 'done':
            finished.append(event[1])
        handle(event)

    graph = {
        ('batch', i): (_worker, experiment, [r.id for r in b], str(out))
        for i, b in enumerate(batches)
    }
    outcome: dict[str, Any] = {}
    others = {child.pid for child in multiprocessing.active_children()}
    with ProcessPoolExecutor(
        len(batches), mp_context=ctx, initializer=_init_worker, initargs=(queue,)
    ) as pool:

        def compute() -> None:
            try:
                outcome['ran'] = dask.multiprocessing.get(
                    graph, list(graph), pool=pool, chunksize=1, optimize_graph=False
                )
            except BaseException as exc:  # noqa: BLE001 -- re-raised in the caller's thread
                outcome['error'] = exc

        thread = threading.Thread(target=compute, name='fcev-dask-local', daemon=True)
        thread.start()
        try:
            while thread.is_alive():
                _drain(queue, counted)
                thread.join(timeout=0.05)
            if 'error' in outcome:
                raise outcome['error']
            # A worker's last events can still be in its queue's feeder thread when its
            # task completes: wait for every run's 'done' before the bags are judged.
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
            thread.join(timeout=_LAST_EVENTS_S)
            raise


def _run_cluster(
    experiment: Experiment,
    runs: Sequence[RunConfig],
    out: Path,
    handle: Callable[..., None],
    flush: Callable[[], None],
    scheduler: str | None,
    jobs: int,
) -> None:
    """Tasks of at most :data:`CLUSTER_BATCH` runs on a Dask cluster; events to ``handle``.

    The manifest is written once per finished task (``flush``), not once per run: a
    sweep's manifest grows to megabytes, and each write is synced to the disk.
    """
    # only sweeps on a cluster load distributed (about 1 s to import)
    from distributed import Client, LocalCluster, Queue  # noqa: PLC0415 -- optional dependency

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
        )
    client = Client(cluster if cluster is not None else scheduler)
    try:
        workers = max(1, len(client.nthreads()))
        size = max(1, min(CLUSTER_BATCH, math.ceil(len(runs) / (2 * workers))))
        batches = _split(runs, math.ceil(len(runs) / size))
        queue = Queue(f'fcev-progress-{uuid.uuid4().hex}', client=client)
        futures = [
            client.submit(
                _cluster_worker, experiment, [r.id for r in b], str(out), queue.name, pure=False
            )
            for b in batches
        ]
        pending = set(futures)
        try:
            while pending:
                done = {future for future in pending if future.done()}
                pending -= done
                for event in queue.get(batch=True):
                    handle(event)
                for future in done:
                    for event in future.result():
                        handle(event, write=False)
                    flush()
                if not done:
                    time.sleep(_POLL_S)
            for event in queue.get(batch=True):
                handle(event)
        except BaseException:
            client.cancel(list(pending))
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

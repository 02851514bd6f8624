# SPDX-License-Identifier: Apache-2.0
"""The ``fcev`` command line.

``fcev experiment [FILE] --out DIR [--jobs N] [--scheduler tcp://HOST:PORT] [--resume] [--force]
[--duration S]``
    Validate an experiment file (default: ``config/experiments/paper.yaml``), run it with
    the offline engine and write ``DIR/manifest.json``, ``DIR/bags/<id>/`` and
    ``DIR/report/``. Progress bars per run and overall, a summary table at the end.
    Ctrl-C keeps the finished runs (the manifest lists exactly the complete bags) and
    removes the unfinished bag directories. The batches run on Dask: its local process
    scheduler with ``--jobs N`` workers, a ``LocalCluster`` for a large sweep, or the
    cluster of ``--scheduler`` (``docs/sweeps.md``).
``fcev run [FILE] --out DIR [--mode lockstep|paced] [--real-time-factor X] [--duration S]
[--namespace NS] [--resume] [--force]``
    Run the same experiment file through the live ROS 2 graph on this host (a process
    per site, the delay relay, the observers, the clock and the recorder) and write the
    same layout. Progress shows simulated time and the real-time factor; Ctrl-C stops
    the graph cleanly and keeps what was recorded. ``--namespace NS`` runs every node in
    ``/NS`` with its own ``/NS/clock``, so two runs share a ROS domain without crosstalk;
    the bags have the same topics in every namespace. ``--resume`` continues a live
    experiment with the runs its manifest still lacks.

Existing bags are never deleted without ``--force`` (``--out`` on a directory without a
manifest, a run whose configuration changed, the bag of an interrupted live run), and a
run holds ``DIR/.lock`` while it writes: a second run into the same directory stops with
an error naming the holder's pid.
``fcev analyze DIR [...]``
    Analyse a results directory (delegates to ``fcev_analysis.cli:main``).
``fcev lifecycle ACTION [--site site1|site2|both] [--node NAME ...] [--namespace NS]
[--timeout S]``
    Drive the managed nodes of a running graph (``fcev_bringup.operate``): ACTION is a
    transition (``configure``, ``activate``, ``deactivate``, ``cleanup``, ``shutdown``) or
    ``state``. ``--site`` takes the site node (which must run) and its observer and
    recorder where they run, ``both`` also the relay and the one-host recorder;
    ``--node`` names the nodes instead. One line per node: its state before and after.
    Exit code 1 when a node refuses a transition (its reason is printed), 2 when a node
    is not there or does not answer within ``--timeout``.
``fcev estop {engage,reset} --site site1|site2 [--at UNIX_S] [--namespace NS] [--timeout S]``
    Latch or release the e-stop of a site (both sites enter their safe state while
    either is latched); ``reset`` is refused while the site's link is down (exit 1).
``fcev keys --site site1|site2 --out DIR [--force]``
    Create the WireGuard key pair of a site (``DIR/<site>.key`` and ``.pub``, files 0600
    in a 0700 directory; existing keys are refused without ``--force``) for the secured
    link of ``docs/two_sites.md`` (:mod:`fcev_bringup.wireguard`).

``--duration S`` runs only the first S seconds of the experiment's cycle segment (a smoke
test of a file before the full run).

Errors in the input (unknown key, value out of range, missing file) print one line naming
the key and the allowed values and exit with code 2, before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fcev_common.contract import ESTOP_SERVICES, LIFECYCLE_TRANSITIONS, SITES
from fcev_observer.errors import FcevObserverError

from .errors import ExperimentError, FcevBringupError, ParameterError
from .experiment import load_experiment
from .wireguard import write_site_keys

__all__ = ['main']

EXIT_USAGE = 2
_FORCE_HELP = 'replace existing bag directories of the runs to run (never deleted without it)'
EXIT_INTERRUPTED = 130
#: Options of both ``fcev experiment`` and ``fcev run``: (flags, keyword arguments).
EXPERIMENT_OPTIONS: tuple[tuple[tuple[str, ...], dict[str, Any]], ...] = (
    (
        ('file',),
        {
            'nargs': '?',
            'type': Path,
            'default': None,
            'help': 'experiment YAML (default: config/experiments/paper.yaml)',
        },
    ),
    (('--out',), {'required': True, 'type': Path, 'help': 'results directory'}),
    (
        ('--resume',),
        {
            'action': 'store_true',
            'help': 'keep the finished runs of an existing manifest and run the others',
        },
    ),
    (('--force',), {'action': 'store_true', 'help': _FORCE_HELP}),
    (
        ('--duration',),
        {
            'type': float,
            'default': None,
            'metavar': 'S',
            'help': 'run only the first S seconds of the cycle segment',
        },
    ),
)


def _error_types() -> tuple[type[BaseException], ...]:
    # the site packages (their __init__) load the sites' numba kernels
    from fcev_site1.errors import FcevSite1Error  # noqa: PLC0415 -- cold start: numba kernels
    from fcev_site2.errors import FcevSite2Error  # noqa: PLC0415 -- cold start: numba kernels

    return (FcevBringupError, FcevSite1Error, FcevSite2Error, FcevObserverError)


def _experiment_command(sub: Any, name: str, text: str) -> argparse.ArgumentParser:
    """Sub-command ``name`` with the :data:`EXPERIMENT_OPTIONS`."""
    command = sub.add_parser(name, help=text)
    for flags, options in EXPERIMENT_OPTIONS:
        command.add_argument(*flags, **options)
    return command


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fcev',
        description='FCEV distributed test platform: offline experiments and analysis.',
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    exp = _experiment_command(sub, 'experiment', 'run an experiment file with the offline engine')
    exp.add_argument(
        '--jobs',
        type=int,
        default=None,
        help='worker processes (default: number of CPUs, at most the number of runs)',
    )
    exp.add_argument(
        '--scheduler',
        default=None,
        metavar='tcp://HOST:PORT',
        help='run on this Dask cluster (its workers need --out on a shared filesystem)',
    )
    exp.add_argument('--no-progress', action='store_true', help='no progress bars')
    run = _experiment_command(sub, 'run', 'run an experiment file through the live ROS 2 graph')
    run.add_argument(
        '--mode',
        choices=('lockstep', 'paced'),
        default='lockstep',
        help='lockstep: simulated time waits for every node (default); '
        'paced: simulated time at --real-time-factor x real time',
    )
    run.add_argument(
        '--real-time-factor',
        type=float,
        default=1.0,
        help='paced mode: simulated seconds per wall second (default 1)',
    )
    run.add_argument(
        '--runs', nargs='+', default=None, metavar='ID', help='only these run ids of the experiment'
    )
    run.add_argument('--no-progress', action='store_true', help='no progress line')
    run.add_argument(
        '--namespace',
        default=None,
        metavar='NS',
        help='run every node in namespace NS (with its own clock), so that '
        'two platforms share a ROS domain; bags keep the same topics',
    )
    ana = sub.add_parser(
        'analyze', help='analyse a results directory (fcev_analysis)', add_help=False
    )
    ana.add_argument('args', nargs=argparse.REMAINDER)
    life = sub.add_parser(
        'lifecycle', help="drive the lifecycle transitions of a site's managed nodes"
    )
    life.add_argument(
        'action',
        choices=(*LIFECYCLE_TRANSITIONS, 'state'),
        help='transition to run, or state to report',
    )
    life.add_argument(
        '--site',
        choices=(*SITES, 'both'),
        default='both',
        help='the nodes of one site, or of both with the relay (default: both)',
    )
    life.add_argument(
        '--node',
        nargs='+',
        default=(),
        metavar='NAME',
        help='drive exactly these nodes instead (names as in ros2 node list)',
    )
    stop = sub.add_parser('estop', help='engage or reset the e-stop of a site')
    stop.add_argument(
        'action', choices=tuple(ESTOP_SERVICES), help='engage latches, reset releases'
    )
    stop.add_argument('--site', choices=SITES, required=True, help='the site whose e-stop it is')
    stop.add_argument(
        '--at',
        type=float,
        default=None,
        metavar='UNIX_S',
        help='call at this UNIX time (after the service is found)',
    )
    for command in (life, stop):
        command.add_argument(
            '--namespace',
            default='/',
            metavar='NS',
            help="namespace of the platform's nodes (default: /)",
        )
        command.add_argument(
            '--timeout',
            type=float,
            default=30.0,
            metavar='S',
            help='wait at most S seconds for each node and answer (default 30)',
        )
    keys = sub.add_parser('keys', help='create the WireGuard key pair of a site')
    keys.add_argument('--site', choices=SITES, required=True, help='the site the keys are for')
    keys.add_argument('--out', type=Path, required=True, help='key directory (0700)')
    keys.add_argument('--force', action='store_true', help='replace existing keys of the site')
    return parser


class _Bars:
    """tqdm bars: one per run and one overall."""

    def __init__(self, run_ids: Sequence[str], enabled: bool) -> None:
        from tqdm import tqdm  # noqa: PLC0415 -- cold start: only fcev experiment draws bars

        self.enabled = enabled
        self.units = 100
        self.width = max((len(r) for r in run_ids), default=8)
        self.overall = tqdm(
            total=len(run_ids),
            desc='overall'.ljust(self.width + 15),
            unit='run',
            position=0,
            disable=not enabled,
            leave=True,
            bar_format='{desc} {percentage:3.0f}%|{bar:40}| '
            '{n_fmt}/{total_fmt} runs [{elapsed}<{remaining}]',
        )
        self.bars = {
            run_id: tqdm(
                total=self.units,
                desc=self._desc(run_id, 'waiting'),
                position=i + 1,
                disable=not enabled,
                leave=True,
                bar_format='{desc} {percentage:3.0f}%|{bar:40}|',
            )
            for i, run_id in enumerate(run_ids)
        }

    def _desc(self, run_id: str, stage: str) -> str:
        return f'{run_id.ljust(self.width)}  {stage:<13}'

    def __call__(self, event: str, run_id: str, done: Any, total: Any) -> None:
        bar = self.bars.get(run_id)
        if bar is None:
            return
        if event == 'simulate':
            value = int(80 * done / max(total, 1))
            bar.set_description_str(self._desc(run_id, 'simulate'), refresh=False)
        elif event == 'bag':
            value = 80 + int(20 * done / max(total, 1))
            bar.set_description_str(self._desc(run_id, 'bag'), refresh=False)
        else:
            value = self.units
            bar.set_description_str(
                self._desc(run_id, f'done {done["wall_time_s"]:.2f} s'), refresh=False
            )
            self.overall.update(1)
        bar.update(max(0, value - bar.n))

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.overall.close()


def _summary(entries: Sequence[dict[str, Any]], out: Path) -> str:
    from .engine import summary_rows  # noqa: PLC0415 -- cold start: numba kernels

    rows = summary_rows(entries)
    header = (
        'run',
        'delay 1>2 [s]',
        'delay 2>1 [s]',
        'compensator',
        'lambda [1/s]',
        'distance [km]',
        'H2 [g]',
        'final SOC [-]',
        'wall [s]',
    )
    table = [header, *rows]
    widths = [max(len(str(r[i])) for r in table) for i in range(len(header))]
    lines = ['  '.join(str(v).ljust(w) for v, w in zip(r, widths)) for r in table]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def _shortened(experiment: Any, duration_s: float | None) -> Any:
    """The experiment cut to the first ``duration_s`` seconds of its cycle segment."""
    if duration_s is None:
        return experiment
    cycle = experiment.cycle
    start = cycle.start_s or 0.0
    if not (duration_s > 0.0 and duration_s >= experiment.step_s):
        raise ParameterError(
            '--duration', duration_s, 's', f'a number >= the step ({experiment.step_s:g} s)'
        )
    end = start + duration_s
    if cycle.end_s is not None and end >= cycle.end_s:
        return experiment
    return dataclasses.replace(experiment, cycle=dataclasses.replace(cycle, end_s=end))


def _experiment(args: argparse.Namespace) -> int:
    from .engine import run_experiment  # noqa: PLC0415 -- cold start: numba kernels

    errors = _error_types()
    try:
        experiment = _shortened(load_experiment(args.file), args.duration)
        jobs = (
            args.jobs
            if args.jobs is not None
            else max(1, min(os.cpu_count() or 1, len(experiment.runs)))
        )
        if jobs < 1:
            raise ParameterError('--jobs', jobs, '-', 'an integer >= 1')
        out: Path = args.out
        if (out / 'manifest.json').exists() and not args.resume:
            raise ExperimentError(
                f'{out / "manifest.json"} exists: use another --out directory or --resume'
            )
        if out.exists() and not out.is_dir():
            raise ExperimentError(f'--out {out}: exists and is not a directory')
    except errors as exc:
        print(f'fcev experiment: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    bars = _Bars(
        [r.id for r in experiment.runs], enabled=not args.no_progress and sys.stderr.isatty()
    )
    try:
        entries = run_experiment(
            experiment,
            out,
            jobs=jobs,
            resume=args.resume,
            force=args.force,
            progress=bars,
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt:
        bars.close()
        from .engine import read_manifest  # noqa: PLC0415 -- cold start: numba kernels

        kept = read_manifest(out)
        print(
            f'\nfcev experiment: interrupted; {len(kept)} of {len(experiment.runs)} runs kept in '
            f'{out / "manifest.json"}',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except errors as exc:
        bars.close()
        print(f'fcev experiment: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    bars.close()
    print(_summary(entries, out))
    print(f'\n{len(entries)} runs of {experiment.name!r} in {out} (manifest.json, bags/, report/)')
    return 0


def _run(args: argparse.Namespace) -> int:
    from .graph import GraphError, check_namespace, run_live  # noqa: PLC0415 -- cold start: numba

    errors = _error_types()
    try:
        experiment = _shortened(load_experiment(args.file), args.duration)
        if args.runs:
            experiment = dataclasses.replace(
                experiment, runs=tuple(experiment.run(r) for r in args.runs)
            )
        namespace = check_namespace(args.namespace)
        if not 1e-3 <= args.real_time_factor <= 1e3:
            raise ParameterError(
                '--real-time-factor', args.real_time_factor, '-', 'a number in [0.001, 1000]'
            )
        if (args.out / 'manifest.json').exists() and not args.resume:
            raise ExperimentError(
                f'{args.out / "manifest.json"} exists: use another --out directory or --resume'
            )
    except errors as exc:
        print(f'fcev run: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    show = not args.no_progress

    def progress(run_id: str, sim_s: float, end_s: float, rtf: float) -> None:
        if show:
            print(
                f'\r{run_id}: simulated {sim_s:8.2f} / {end_s:.2f} s  real-time factor {rtf:6.2f}',
                end='',
                file=sys.stderr,
                flush=True,
            )

    def terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        entries = run_live(
            experiment,
            args.out,
            mode=args.mode,
            real_time_factor=args.real_time_factor,
            progress=progress,
            namespace=namespace,
            resume=args.resume,
            force=args.force,
        )
    except KeyboardInterrupt:
        print(
            f'\nfcev run: interrupted; finished runs and the bag of the interrupted run are kept '
            f'in {args.out}',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except (GraphError, *errors) as exc:
        print(f'\nfcev run: error: {exc}', file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    if show:
        print(file=sys.stderr)
    print(_summary(entries, args.out))
    print(
        f'\n{len(entries)} runs of {experiment.name!r} through the ROS graph ({args.mode}) '
        f'in {args.out}'
    )
    return 0


def _operate(args: argparse.Namespace) -> int:
    # rclpy is imported only here: the other subcommands start without it (cold start)
    from .operate import OperateError, call_estop, lifecycle  # noqa: PLC0415 -- cold start: rclpy

    name = f'fcev {args.command}'
    if not 0.1 <= args.timeout <= 3600.0:
        print(
            f'{name}: error: --timeout = {args.timeout}: must be in [0.1, 3600] [s]',
            file=sys.stderr,
        )
        return EXIT_USAGE
    namespace = '/' + args.namespace.strip('/')
    try:
        if args.command == 'estop':
            ok, message, called, answered = call_estop(
                args.action, args.site, namespace, args.at, args.timeout
            )
            print(
                f'{args.site}: e-stop {args.action}: {message} (called at {called:.6f}, '
                f'answered in {(answered - called) * 1e3:.1f} ms)'
            )
            return 0 if ok else 1
        outcomes = lifecycle(args.action, args.site, args.node, namespace, args.timeout)
    except OperateError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    for outcome in outcomes:
        print(outcome.line())
    return 0 if all(o.ok for o in outcomes) else 1


def _analyze(argv: Sequence[str]) -> int:
    # fcev_analysis is a separate package of the workspace: fcev works without it
    try:
        from fcev_analysis.cli import main as analysis_main  # noqa: PLC0415 -- optional dependency
    except ImportError as exc:
        print(
            f'fcev analyze: error: the analysis package is not available ({exc})', file=sys.stderr
        )
        return EXIT_USAGE
    result = analysis_main(list(argv))
    return int(result or 0)


def _keys(args: argparse.Namespace) -> int:
    try:
        private, public = write_site_keys(args.site, args.out, force=args.force)
    except FcevBringupError as exc:
        print(f'fcev keys: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    print(f'{args.site}: private key {private} (keep it here), public key {public}: ', end='')
    print(public.read_text().strip())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fcev``.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: 0 success, 1 a command refused (a run failed, a transition or an
        e-stop reset refused), 2 bad input or a node not there, 130 interrupted.
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] == 'analyze':
        return _analyze(args_list[1:])
    parser = _parser()
    args = parser.parse_args(args_list)
    if args.command == 'experiment':
        return _experiment(args)
    if args.command == 'run':
        return _run(args)
    if args.command in ('lifecycle', 'estop'):
        return _operate(args)
    if args.command == 'keys':
        return _keys(args)
    parser.error(f'unknown command {args.command!r}')
    return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())

# SPDX-License-Identifier: Apache-2.0
"""Run an experiment through the live ROS 2 graph on this host (``fcev run``).

One run = the nodes ``site1``, ``site2``, ``delay_relay``, an ``observer`` per receiving
site, ``clock`` and ``recorder`` (and any rigs), each with a parameter file written from
the run's resolved configuration, so the graph computes what the offline engine
computes for the same experiment file. Paced runs start one process per node, as
``ros2 run`` would; lock-step runs (``compose``) start the stepping nodes of
:data:`COMPOSED` in one ``container`` process called ``cosim``
(:mod:`fcev_bringup.container_node`; docs/design.md, "Processes"), the others one each.

Time modes: ``lockstep`` (simulated time advances when every node has finished the
step: results independent of machine load, as fast as the graph can go) and ``paced``
(simulated time at ``real_time_factor`` x real time).

DDS stays on this host: every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and the run's ``ROS_DOMAIN_ID``.

Namespaces: with ``namespace`` (``fcev run --namespace NS``) every node runs in ``/NS``
(``-r __ns:=/NS``) and ``/clock`` is remapped to ``/NS/clock`` for every process (rclpy's
time source subscribes to ``/clock`` by that absolute name), so two platforms share a
domain without crosstalk. Every other name the nodes use is relative to the namespace
(:mod:`fcev_common.contract`), and the recorder writes the topics without it: the bag has
the same layout in every namespace.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import yaml
from ament_index_python.packages import get_package_prefix

from fcev_common.contract import (
    BAG_TOPICS,
    CLOCK_TOPIC,
    DIRECTION_NAMES,
    MODEL_COPY_KINDS,
    SITES,
    received_by,
    relative,
    site_topics,
)
from fcev_observer.observer_node import COMPENSATOR_OPTIONS, range_parameters

from .bagwriter import write_atomic
from .engine import manifest_entry, read_manifest, reference_speed, write_manifest
from .engine.manifest import check_bags_replaceable, holding_results_lock, jsonable
from .errors import FcevBringupError, ParameterError
from .experiment import load_site
from .rigs import add_rig_parameters, rig_nodes

__all__ = [
    'COMPOSED',
    'COMPOSED_PROCESS',
    'GRAPH_TOPICS',
    'NODES',
    'GraphRun',
    'GraphError',
    'LOOKAHEAD_STEPS',
    'RECORDER_REPORT_STEPS',
    'check_namespace',
    'executable',
    'node_parameters',
    'process_commands',
    'ros_arguments',
    'run_graph',
]

#: Topics the recorder records: the bag layout of the contract, relative to the namespace.
GRAPH_TOPICS = tuple(relative(topic) for topic, _ in BAG_TOPICS)
#: Topics recorded on the recording grid only: the sites' coupling samples, estimates and
#: states (not the observers' status, which has a period of its own).
DECIMATED_TOPICS = tuple(
    t
    for t in GRAPH_TOPICS
    if t.startswith(tuple(f'{s}/' for s in SITES))
    and t not in {relative(site_topics(s).observer_status) for s in SITES}
)
_NAMESPACE = re.compile(r'^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$')

#: node name -> (package, executable)
NODES = {
    'site1': ('fcev_site1', 'site1'),
    'site2': ('fcev_site2', 'site2'),
    'delay_relay': ('fcev_observer', 'delay_relay'),
    'observer_site1': ('fcev_observer', 'observer'),
    'observer_site2': ('fcev_observer', 'observer'),
    'recorder': ('fcev_bringup', 'recorder'),
    'clock': ('fcev_bringup', 'clock'),
}
#: Nodes that a composed (lock-step) run starts in one container process, ``cosim``.
COMPOSED = ('site1', 'site2', 'delay_relay', 'observer_site1', 'observer_site2')
#: Name of that process (in :func:`process_commands`, :attr:`GraphRun.cpu_s`).
COMPOSED_PROCESS = 'cosim'
#: Paced mode: wall time the nodes keep running after the clock's last tick [s] (a
#: 200 s run at a load average of 9 on 2 cores ended 1.5 s behind the clock).
PACED_DRAIN_S = 5.0
STEPPING = ('site1', 'site2', 'delay_relay', 'observer_site1', 'observer_site2', 'recorder')
#: Lock-step: steps the nodes may run ahead of the slowest one (the clock's
#: ``lookahead_steps``): one ``/clock`` per 10 steps instead of one per step, the same bag.
LOOKAHEAD_STEPS = 20
#: Lock-step: the recorder's ``report_period_steps``. Its reports only move the clock's
#: horizon, which moves by ``LOOKAHEAD_STEPS // 2`` at a time.
RECORDER_REPORT_STEPS = max(1, LOOKAHEAD_STEPS // 2)


class GraphError(FcevBringupError):
    """A node of the graph failed to start or stopped early."""


def check_namespace(namespace: str | None) -> str:
    """The fully qualified namespace of ``namespace`` (``a`` or ``/a/b``; ``None`` or ``''``:
    the root namespace ``''``).

    Raises
    ------
    ParameterError
        The name is not a ROS namespace (segments of letters, digits and ``_``, each
        starting with a letter, separated by ``/``).
    """
    if not namespace or namespace == '/':
        return ''
    if not _NAMESPACE.match(namespace.rstrip('/')):
        raise ParameterError(
            '--namespace',
            namespace,
            '-',
            'a ROS namespace: segments of '
            'letters, digits and _ (each starting with a letter) joined by /',
        )
    return '/' + namespace.strip('/')


def ros_arguments(node: str | None, namespace: str = '') -> list[str]:
    """ROS arguments that start ``node`` (``None``: the nodes of a container keep their
    names) in ``namespace`` (fully qualified, ``''`` for the root) with that namespace's
    ``/clock``."""
    args = [] if node is None else ['-r', f'__node:={node}']
    if namespace:
        args += ['-r', f'__ns:={namespace}', '-r', f'{CLOCK_TOPIC}:={namespace}{CLOCK_TOPIC}']
    return args


@dataclass
class GraphRun:
    """Outcome of one run through the graph."""

    run_id: str
    bag: Path
    wall_time_s: float
    sim_time_s: float
    interrupted: bool
    cpu_s: dict
    stepping_wall_s: float = float('nan')


def _link_parameters(link: Any) -> dict[str, Any]:
    d = asdict(link)
    out: dict[str, Any] = {
        'model': d['model'],
        'delay_s': float(d['delay_s']),
        'reorder': bool(d['reorder']),
        'seed': int(d['seed']),
    }
    if d.get('jitter'):
        for key, value in d['jitter'].items():
            out[f'jitter.{key}'] = value if key == 'distribution' else float(value)
    if d.get('trace'):
        for key, value in d['trace'].items():
            out[f'trace.{key}'] = value
    for key, value in d['loss'].items():
        out[f'loss.{key}'] = value if key == 'model' else float(value)
    if d['loss']['model'] == 'none':
        out = {k: v for k, v in out.items() if not k.startswith('loss.') or k == 'loss.model'}
    if d.get('jitter'):
        dist = d['jitter']['distribution']
        keep = {
            'uniform': ('low_s', 'high_s'),
            'normal': ('mean_s', 'std_s'),
            'shifted_gamma': ('shape', 'scale_s'),
        }[dist]
        out = {
            k: v
            for k, v in out.items()
            if not k.startswith('jitter.') or k.split('.')[1] in keep + ('distribution',)
        }
    return out


def node_parameters(
    experiment: Any, run: Any, *, mode: str, bag_path: Path, real_time_factor: float = 1.0
) -> dict[str, dict[str, Any]]:
    """Parameters of every node of ``run`` (node name -> parameters)."""
    dt = experiment.step_s
    lockstep = mode == 'lockstep'
    common = {'use_sim_time': True, 'step_period_s': dt, 'lockstep': lockstep}
    site1 = load_site('site1', experiment.site1, experiment.cycle)
    site2 = load_site('site2', experiment.site2, experiment.cycle)
    cycle = experiment.cycle
    segment = {
        'cycle_start_s': float(cycle.start_s or 0.0),
        'cycle_end_s': float(cycle.end_s or 0.0),
    }
    n_steps = reference_speed(experiment).size - 1
    delays = run.delay_s
    comp = run.compensator
    params: dict[str, dict[str, Any]] = {
        'site1': {
            **common,
            'input_upstream': 'observer_site1',
            **segment,
            'input_topic': relative(site_topics('site1').estimate),
            **{k: v for k, v in site1.to_flat().items()},
        },
        'site2': {
            **common,
            'input_upstream': 'observer_site2',
            'input_topic': relative(site_topics('site2').estimate),
            **{k: v for k, v in site2.to_flat().items()},
        },
        'delay_relay': {**common, 'statistics_period_s': experiment.diagnostics_period_s},
        'recorder': {
            'use_sim_time': True,
            'bag_path': str(bag_path),
            'topics': list(GRAPH_TOPICS),
            'lockstep': lockstep,
            'step_period_s': dt,
            'decimate_period_s': experiment.recording_period_s,
            'decimated_topics': list(DECIMATED_TOPICS),
            'stepping_nodes': [n for n in STEPPING if n != 'recorder'],
            'report_period_steps': RECORDER_REPORT_STEPS if lockstep else 1,
        },
        'clock': {
            'mode': mode,
            'step_period_s': dt,
            'end_time_s': (n_steps - 1) * dt,
            'real_time_factor': float(real_time_factor),
            'stepping_nodes': list(STEPPING),
            'lagging_nodes': ['recorder'],
            'lookahead_steps': LOOKAHEAD_STEPS if lockstep else 1,
            # each recorder step waits for every node's report of it
            'horizon_nodes': ['recorder'],
        },
    }
    params['site2'].pop('preset', None)
    if lockstep:  # the state topics on the recording grid only: what the bag keeps
        for site in SITES:
            params[site]['state_period_s'] = experiment.recording_period_s
    for direction in DIRECTION_NAMES:
        for key, value in _link_parameters(run.links[direction]).items():
            params['delay_relay'][f'{direction}.{key}'] = value
    for site in SITES:
        direction, other = received_by(site).name, received_by(site).sender
        config = comp.observer_config(f'{site}.compensator').as_dict()
        p = {
            **common,
            'site': site,
            'status_period_s': experiment.diagnostics_period_s,
            'compensator.delay_s': float(delays[direction]),
        }
        for key in COMPENSATOR_OPTIONS:
            value = config[key]
            p[f'compensator.{key}'] = float(value) if isinstance(value, float) else value
        p.update(range_parameters(site, site1 if site == 'site1' else site2))
        if comp.kind in MODEL_COPY_KINDS:
            p['model.params_file'] = str(bag_path.parent / f'.{run.id}_{other}.yaml')
            p['model.cycle_start_s'] = segment['cycle_start_s']
            p['model.cycle_end_s'] = segment['cycle_end_s']
        params[f'observer_{site}'] = p
    add_rig_parameters(params, experiment.rigs, common)
    return params


def _write_params(path: Path, node: str, values: Mapping[str, Any]) -> None:
    """Parameter file of the node whose fully qualified name is ``node`` (or ``/node``)."""
    path.write_text(
        yaml.safe_dump({f'/{node.lstrip("/")}': {'ros__parameters': dict(values)}}, sort_keys=True)
    )


def executable(package: str, name: str) -> str:
    """Path of executable ``name`` of ``package`` where ``ros2 run`` finds it.

    Raises
    ------
    GraphError
        It is not installed (the workspace is not built).
    """
    path = Path(get_package_prefix(package)) / 'lib' / package / name
    if not path.is_file():
        raise GraphError(f'{package}/{name} is not installed at {path} (run make build)')
    return str(path)


def run_graph(
    experiment: Any,
    run: Any,
    bag_path: Path,
    *,
    mode: str = 'lockstep',
    real_time_factor: float = 1.0,
    env: Mapping[str, str] | None = None,
    progress: Callable[[float, float], None] | None = None,
    stop: threading.Event | None = None,
    timeout_s: float | None = None,
    namespace: str | None = None,
    site_overrides: Mapping[str, Mapping[str, Any]] | None = None,
    compose: bool | None = None,
) -> GraphRun:
    """Run ``run`` through the graph and record it to ``bag_path``.

    Parameters
    ----------
    experiment, run
        The experiment and one of its runs (:mod:`fcev_bringup.experiment`).
    bag_path : Path
        Bag directory to create.
    mode : str
        ``lockstep`` or ``paced``.
    real_time_factor : float
        Paced mode: simulated seconds per wall second.
    env : mapping, optional
        Environment of the node processes (default: this process's, with DDS kept on
        localhost).
    progress : callable, optional
        ``progress(sim_time_s, real_time_factor)`` on every report of the clock.
    stop : threading.Event, optional
        Set it to stop the run early (the bag keeps what was recorded).
    timeout_s : float, optional
        Wall-time limit; the run is stopped and :class:`GraphError` raised past it.
    namespace : str, optional
        Namespace of every node (see the module documentation); default the root.
    site_overrides : mapping, optional
        ``{"site1": {...}, "site2": {...}}``: parameters set on the site nodes last (e.g.
        a QoS override ``qos_overrides.<topic>.subscription.depth``).
    compose : bool, optional
        Run the nodes of :data:`COMPOSED` in one process (default: in lock-step mode).
        :attr:`GraphRun.cpu_s` is then per process (``cosim`` for those).
    """
    ns = check_namespace(namespace)
    bag_path = Path(bag_path)
    bag_path.parent.mkdir(parents=True, exist_ok=True)
    params = node_parameters(
        experiment, run, mode=mode, bag_path=bag_path, real_time_factor=real_time_factor
    )
    for site, values in (site_overrides or {}).items():
        if site not in SITES:
            raise ParameterError('site_overrides', site, '-', 'site1 or site2')
        params[site].update(values)
    cfg_dir = bag_path.parent / f'.{run.id}_params'
    cfg_dir.mkdir(parents=True, exist_ok=True)
    if run.compensator.kind in MODEL_COPY_KINDS:
        for other in ('site1', 'site2'):
            site = experiment.copy_params(run, other)  # the model copy (mismatch) of it
            _write_params(bag_path.parent / f'.{run.id}_{other}.yaml', other, site.to_flat())
    environ = dict(os.environ if env is None else env)
    environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    environ.setdefault('PYTHONUNBUFFERED', '1')
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    start = time.monotonic()
    sim_time = 0.0
    stepping_wall = float('nan')
    interrupted = False
    nodes = {**NODES, **rig_nodes(experiment.rigs)}
    for node in nodes:
        _write_params(cfg_dir / f'{node}.yaml', f'{ns}/{node}', params[node])
    try:
        for node, cmd in process_commands(
            nodes, cfg_dir, ns, mode == 'lockstep' if compose is None else compose
        ).items():
            logs[node] = cfg_dir / f'{node}.log'
            if node == 'clock':
                procs[node] = subprocess.Popen(
                    cmd, env=environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
                )
            else:
                with logs[node].open('w') as log:
                    procs[node] = subprocess.Popen(
                        cmd, env=environ, stdout=log, stderr=subprocess.STDOUT
                    )
        clock = procs['clock']
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(clock.stdout), daemon=True)
        reader.start()
        seen = 0
        while clock.poll() is None or reader.is_alive():
            time.sleep(0.1)
            for line in lines[seen:]:
                if line.startswith(('progress', 'finished')):
                    fields = dict(item.split('=') for item in line.split()[1:])
                    sim_time = float(fields['sim_time_s'])
                    stepping_wall = float(fields.get('wall_time_s', 'nan'))
                    if progress is not None:
                        progress(sim_time, float(fields['rtf']))
            seen = len(lines)
            for node, proc in procs.items():
                if node != 'clock' and proc.poll() is not None:
                    what = (
                        f'node {node}'
                        if node in nodes
                        else f'process {node} ({", ".join(COMPOSED)})'
                    )
                    raise GraphError(
                        f'{what} stopped early (exit {proc.returncode}): {_tail(logs[node])}'
                    )
            if stop is not None and stop.is_set():
                interrupted = True
                break
            if timeout_s is not None and time.monotonic() - start > timeout_s:
                raise GraphError(
                    f'run {run.id} exceeded {timeout_s:g} s of wall time at '
                    f'simulated time {sim_time:.1f} s'
                )
        if not interrupted and clock.wait() != 0:
            raise GraphError(f'clock stopped with exit {clock.returncode}: {"".join(lines[-5:])}')
        if mode == 'paced' and not interrupted:
            # Paced nodes do not report their steps: give those that run behind the clock
            # (a loaded machine) time to step to the end and the recorder to take it.
            time.sleep(PACED_DRAIN_S)
    finally:
        wall = time.monotonic() - start
        cpu = {node: _cpu_time_s(proc.pid) for node, proc in procs.items()}
        _stop_all(procs)
    return GraphRun(run.id, bag_path, wall, sim_time, interrupted, cpu, stepping_wall)


def process_commands(
    nodes: Mapping[str, tuple[str, str]], cfg_dir: Path, ns: str, compose: bool
) -> dict[str, list[str]]:
    """Process name -> command line, in start order: the nodes of :data:`COMPOSED` in one
    container process ``cosim`` (``compose``) where the first of them stood, every other
    node in a process of its own named after it."""
    out: dict[str, list[str]] = {}
    specs: list[str] = []
    files: list[str] = []
    for node, (package, exe) in nodes.items():
        file = str(cfg_dir / f'{node}.yaml')
        if compose and node in COMPOSED:
            if not specs:
                out[COMPOSED_PROCESS] = []  # filled below, at the first composed node's place
            specs.append(f'{node}={package}/{exe}')
            files += ['--params-file', file]
        else:
            out[node] = [
                executable(package, exe),
                '--ros-args',
                *ros_arguments(node, ns),
                '--params-file',
                file,
            ]
    if specs:
        out[COMPOSED_PROCESS] = [
            executable('fcev_bringup', 'container'),
            *specs,
            '--ros-args',
            *ros_arguments(None, ns),
            *files,
        ]
    return out


def _cpu_time_s(pid: int) -> float:
    """User + system CPU time of a running process [s] (nan once it has exited)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _tail(path: Path, n: int = 5) -> str:
    try:
        return ' | '.join(path.read_text().strip().splitlines()[-n:])
    except OSError:
        return ''


def _stop_all(procs: Mapping[str, subprocess.Popen]) -> None:
    """SIGINT every node (the recorder closes its bag), then wait; kill stragglers."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 20.0
    for proc in procs.values():
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stdout is not None and proc.stdout is not sys.stdout:
            proc.stdout.close()


@holding_results_lock
def run_live(
    experiment: Any,
    out_dir: Path,
    *,
    mode: str = 'lockstep',
    real_time_factor: float = 1.0,
    progress: Callable[[str, float, float, float], None] | None = None,
    timeout_s: float | None = None,
    namespace: str | None = None,
    resume: bool = False,
    force: bool = False,
) -> list[dict[str, Any]]:
    """Run every run of ``experiment`` through the graph into ``out_dir``.

    Writes the layout of ``fcev experiment`` (``manifest.json``, ``bags/<id>/``), with
    ``"engine": "graph"`` and the time mode in each entry. The manifest is rewritten
    atomically after each finished run. On Ctrl-C the nodes are stopped, the bag of the
    run in progress is closed and kept, and listed under ``"interrupted"`` (not under
    ``"runs"``, which holds complete runs only); ``KeyboardInterrupt`` propagates.

    Parameters
    ----------
    progress : callable, optional
        ``progress(run_id, sim_time_s, end_time_s, real_time_factor)``.
    namespace : str, optional
        Namespace of the graph's nodes (:func:`run_graph`); recorded in each entry.
    resume : bool
        Continue the experiment of an existing manifest: keep its runs whose bag is there
        and whose configuration and time mode are unchanged, run the others. Without it an
        existing manifest is an error.
    force : bool
        Replace the bags of runs to run that are data (no manifest, listed in it, or the
        interrupted run's; :func:`~fcev_bringup.engine.manifest.check_bags_replaceable`).

    The call holds ``out_dir``'s lock (:func:`~fcev_bringup.engine.manifest.results_lock`).
    """
    ns = check_namespace(namespace)
    out_dir = Path(out_dir)
    if (out_dir / 'manifest.json').exists() and not resume:
        raise GraphError(
            f'{out_dir / "manifest.json"} exists: use another --out directory or --resume'
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'report').mkdir(exist_ok=True)
    previous = read_manifest(out_dir)
    order = {run.id: i for i, run in enumerate(experiment.runs)}
    entries = [
        e
        for e in previous
        if e.get('id') in order
        and e.get('mode') == mode
        and (out_dir / e.get('bag', '')).is_dir()
        and e.get('config') == jsonable(experiment.resolved(experiment.run(e['id'])))
    ]
    done = {e['id'] for e in entries}
    interrupted = _interrupted(out_dir)
    todo = [run.id for run in experiment.runs if run.id not in done]
    check_bags_replaceable(out_dir, todo, [*previous, *interrupted], force=force)
    end_s = (reference_speed(experiment).size - 2) * experiment.step_s
    for run in experiment.runs:
        if run.id in done:
            continue
        bag = out_dir / 'bags' / run.id
        if bag.exists():  # left by a run cut short, or replaced with force
            shutil.rmtree(bag)

        def report(sim_s: float, rtf: float, run_id: str = run.id) -> None:
            if progress is not None:
                progress(run_id, sim_s, end_s, rtf)

        try:
            result = run_graph(
                experiment,
                run,
                bag,
                mode=mode,
                real_time_factor=real_time_factor,
                progress=report,
                timeout_s=timeout_s,
                namespace=ns,
            )
        except KeyboardInterrupt:
            _write_interrupted(out_dir, entries, run.id, write_manifest)
            raise
        entry = manifest_entry(experiment, run, result.wall_time_s)
        entry.update(engine='graph', mode=mode)
        if ns:
            entry['namespace'] = ns
        if mode == 'paced':
            entry['real_time_factor'] = real_time_factor
        entries.append(entry)
        entries.sort(key=lambda e: order[e['id']])
        write_manifest(out_dir, entries)
    return entries


def _interrupted(out_dir: Path) -> list[dict[str, Any]]:
    """The manifest's ``interrupted`` entries (bags kept from a run stopped by Ctrl-C)."""
    path = out_dir / 'manifest.json'
    return list(json.loads(path.read_text()).get('interrupted', [])) if path.is_file() else []


def _write_interrupted(out_dir: Path, entries: list, run_id: str, write_manifest) -> None:
    write_manifest(out_dir, entries)
    path = out_dir / 'manifest.json'
    data = json.loads(path.read_text())
    data['interrupted'] = [{'id': run_id, 'bag': f'bags/{run_id}'}]
    write_atomic(path, json.dumps(data, indent=1) + '\n')

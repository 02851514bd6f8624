# SPDX-License-Identifier: Apache-2.0
"""CPU per step and real-time factor of the lock-step ROS graph, with recording.

Runs one configuration (default: 400 ms one-way delay, sliding observer lambda 0.5, WLTC
class 3b at a 10 ms step) through the live graph on this host as ``fcev run`` starts it
— site1, site2, delay_relay and two observers in one container process (``cosim``),
clock and recorder in their own, DDS on localhost — and prints, per process and for all
of them together, the CPU time (user + system, from
``/proc/<pid>/stat``) per 10 ms step, and the real-time factor (simulated / stepping wall
time). Other work on the machine stretches the wall time but hardly the CPU time, so CPU
per step is the figure to compare; the issue's target is <= 4.5 ms per step for all
processes together and >= 3x real time on 2 cores.

CPU is counted between two progress reports of the clock (the first after
``--skip-s`` of simulated time and the last one), so start-up, discovery and shut-down
are left out.

``--compare A,B`` runs the listed variants one after the other in the same invocation
(round robin, ``--repeat`` times) and prints each one's figures and their ratio to the
first, so that a change is measured against its baseline under the same machine load.
Variants (:data:`VARIANTS`): ``default`` (the graph as ``fcev run`` starts it),
``processes`` (the same with one process per node instead of the stepping nodes in one
container, ``cosim``), ``report1`` (``processes`` with a recorder that reports every
step), ``step1`` (one ``/clock`` per step: no lookahead, every recorder step
reported), ``events`` (also the state topics every step), ``executor`` (``step1``
with every node spun by rclpy's single-threaded executor instead of the events
executor) and ``baseline`` (both).

``--profile DIR`` attaches ``py-spy record`` (pinned in requirements.lock) to every node
process for the whole run (raw collapsed stacks in ``DIR/<node>.txt``) and prints each
process's top functions by own time, and the share of its samples under a few
functions of interest (inclusive).

    tools/run python bench/graph.py [--end-s 1800] [--delay-s 0.4] [--lambda 0.5]
        [--compare default,executor] [--repeat 1] [--profile DIR]
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple

from rosbags.highlevel import AnyReader

from fcev_bringup import graph
from fcev_bringup.engine import simulate
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import run_graph
from fcev_common.entry import EXECUTOR_ENV


class Variant(NamedTuple):
    """How one variant runs the graph."""

    env: dict  # extra environment of the node processes
    every_step: bool  # the sites' state topics every step
    lookahead: int  # the clock's lookahead [steps]
    report_period: int  # the recorder's report period [steps]
    compose: bool  # the stepping nodes in one process


_W, _R = graph.LOOKAHEAD_STEPS, graph.RECORDER_REPORT_STEPS
VARIANTS = {
    'default': Variant({}, False, _W, _R, True),
    'processes': Variant({}, False, _W, _R, False),
    'report1': Variant({}, False, _W, 1, False),
    'step1': Variant({}, False, 1, 1, False),
    'events': Variant({}, True, 1, 1, False),
    'executor': Variant({EXECUTOR_ENV: 'single'}, False, 1, 1, False),
    'baseline': Variant({EXECUTOR_ENV: 'single'}, True, 1, 1, False),
}
STEP_S = 0.01
#: Functions whose inclusive share of a process's samples the profile summary prints.
INCLUSIVE = (
    'spin_once',
    '_wait_for_ready_callbacks',
    'wait_for_ready_callbacks',
    'take_message',
    '_take_subscription',
    'handle_subscription',
    'receive',
    '_run_ready_steps',
    '_on_step',
    'publish',
    'flush',
)


_node_parameters = graph.node_parameters


def _variant_parameters(every_step: bool, lookahead: int, report_period: int):
    """The graph's node parameters with the sites' state topics published every step
    (``every_step``), the clock's lookahead and the recorder's report period."""

    def parameters(*args, **kwargs) -> dict:
        params = _node_parameters(*args, **kwargs)
        if every_step:
            for site in ('site1', 'site2'):
                params[site]['state_period_s'] = 0.0
        params['clock']['lookahead_steps'] = lookahead
        params['recorder']['report_period_steps'] = report_period
        return params

    return parameters


def bag_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> [(log time, serialized message)] of a bag."""
    out: dict[str, list[tuple[int, bytes]]] = collections.defaultdict(list)
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            out[conn.topic].append((t, bytes(raw)))
    return dict(out)


def bag_differences(a: Path, b: Path) -> list[str]:
    """Topics whose messages (log time and bytes) differ between bags ``a`` and ``b``."""
    ma, mb = bag_messages(a), bag_messages(b)
    out = []
    for topic in sorted(set(ma) | set(mb)):
        x, y = ma.get(topic, []), mb.get(topic, [])
        if x != y:
            same = sum(1 for i, j in zip(x, y) if i == j)
            data = sorted(d for _, d in x) == sorted(d for _, d in y)
            out.append(
                f'{topic} ({len(x)} vs {len(y)} messages, {same} equal in order, '
                f'data {"equal" if data else "differs"})'
            )
    return out


def _children() -> dict[str, int]:
    """process name -> pid of the node processes started by this process: the node's
    name, or ``cosim`` for the container of the composed nodes."""
    me = os.getpid()
    out: dict[str, int] = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmdline = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if int(stat.rsplit(')', 1)[1].split()[1]) != me:
            continue
        for arg in cmdline:
            if arg.startswith(b'__node:='):
                out[arg[8:].decode()] = int(entry.name)
            elif arg.endswith(b'/container'):
                out[graph.COMPOSED_PROCESS] = int(entry.name)
    return out


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_once(
    experiment,
    run,
    variant: str,
    bag: Path,
    skip_s: float,
    profile: Path | None,
    native: bool = False,
) -> dict:
    """One lock-step graph run of ``variant``: CPU per step per node [ms], real-time factor."""
    samples: list[tuple[float, float, dict[str, float]]] = []  # (sim s, wall s, cpu per node)
    pids: dict[str, int] = {}
    spies: list[subprocess.Popen] = []

    def progress(sim_s: float, rtf: float) -> None:
        if not pids:
            pids.update(_children())
            if profile is not None:
                profile.mkdir(parents=True, exist_ok=True)
                for node, pid in pids.items():
                    cmd = [
                        shutil.which('py-spy') or 'py-spy',
                        'record',
                        # native stacks need the process paused while sampled
                        *(['--native'] if native else ['--nonblocking']),
                        '--rate',
                        '50',
                        '--format',
                        'raw',
                        '-o',
                        str(profile / f'{variant}_{node}.txt'),
                        '-p',
                        str(pid),
                    ]
                    spies.append(
                        subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    )
        if sim_s >= skip_s:
            samples.append((sim_s, time.monotonic(), {n: _cpu_s(p) for n, p in pids.items()}))

    v = VARIANTS[variant]
    env = {**os.environ, **v.env}
    graph.node_parameters = _variant_parameters(v.every_step, v.lookahead, v.report_period)
    try:
        result = run_graph(
            experiment,
            run,
            bag,
            mode='lockstep',
            timeout_s=24 * 3600,
            env=env,
            progress=progress,
            compose=v.compose,
        )
    finally:
        graph.node_parameters = _node_parameters
    for spy in spies:
        spy.wait(timeout=60)
    if len(samples) < 2:
        raise SystemExit(f'run too short to measure: {len(samples)} progress reports after skip')
    (s0, w0, c0), (s1, w1, c1) = samples[0], samples[-1]
    steps = (s1 - s0) / STEP_S
    cpu = {node: (c1[node] - c0[node]) / steps * 1e3 for node in c0}
    return {
        'cpu_ms': cpu,
        'total_ms': sum(cpu.values()),
        'rtf': (s1 - s0) / (w1 - w0),
        'rtf_clock': result.sim_time_s / result.stepping_wall_s,
        'steps': steps,
    }


def summarize_profile(path: Path, top: int = 8) -> tuple[int, list[tuple[str, float]], dict]:
    """(samples, [(function, own share)], {function: inclusive share}) of a raw py-spy file."""
    own: collections.Counter = collections.Counter()
    incl: collections.Counter = collections.Counter()
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(' ')
        if not stack:
            continue
        n = int(count)
        total += n
        frames = stack.split(';')
        function, _, where = frames[-1].partition(' (')
        own[f'{function} ({where.split(":")[0].rsplit("/", 1)[-1].rstrip(")")})'] += n
        names = {f.split(' (')[0] for f in frames}
        for name in INCLUSIVE:
            if name in names:
                incl[name] += n
    if not total:
        return 0, [], {}
    return (
        total,
        [(f, n / total) for f, n in own.most_common(top)],
        {f: incl[f] / total for f in INCLUSIVE if incl[f]},
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--end-s', type=float, default=1800.0, help='cycle end [s] (1800: full)')
    parser.add_argument('--delay-s', type=float, default=0.4, help='one-way delay [s]')
    parser.add_argument('--lambda', dest='lam', type=float, default=0.5, help='observer gain')
    parser.add_argument(
        '--skip-s', type=float, default=5.0, help='simulated time left out at the start [s]'
    )
    parser.add_argument('--compare', default='default', help='variants, comma separated')
    parser.add_argument('--repeat', type=int, default=1, help='runs per variant')
    parser.add_argument('--profile', type=Path, help='py-spy output directory')
    parser.add_argument('--native', action='store_true', help='py-spy: native frames too')
    args = parser.parse_args()
    variants = args.compare.split(',')
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        parser.error(f'--compare: unknown variants {sorted(unknown)}; known: {sorted(VARIANTS)}')

    cycle = {'name': 'wltc_class3b'}
    if args.end_s < 1800:
        cycle['end_s'] = args.end_s
    experiment = parse_experiment(
        {
            'name': 'bench_graph',
            'cycle': cycle,
            'step_s': STEP_S,
            'link': {'delay_s': args.delay_s},
            'compensation': [{'compensator': 'sliding', 'lambda': args.lam}],
        }
    )
    (run,) = (r for r in experiment.runs if r.compensator.kind == 'sliding')
    simulate(experiment)  # compile / load the kernels
    start = time.perf_counter()
    simulate(experiment)
    offline_s = time.perf_counter() - start
    print(
        f'configuration  {run.id}, WLTC to {args.end_s:g} s at 10 ms, lock-step, recording; '
        f'CPU counted from {args.skip_s:g} s of simulated time'
    )
    print(f'offline engine {offline_s:.3f} s for the same run')
    results: dict[str, list[dict]] = collections.defaultdict(list)
    tmp = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    for i in range(args.repeat):
        for j, variant in enumerate(variants):
            bag = tmp / f'{j}_{variant}_{i}'
            r = run_once(experiment, run, variant, bag, args.skip_s, args.profile, args.native)
            results[variant].append(r)
            cpu = ', '.join(f'{n} {c:.2f}' for n, c in r['cpu_ms'].items())
            print(
                f'[{variant} #{i + 1}] CPU per step {r["total_ms"]:.2f} ms ({cpu}); '
                f'{r["rtf"]:.2f} x real time; load {os.getloadavg()[0]:.2f}',
                flush=True,
            )
    print()
    nodes = list(dict.fromkeys(n for v in variants for r in results[v] for n in r['cpu_ms']))
    header = f'{"CPU ms/step":<16}' + ''.join(f'{v:>12}' for v in variants)
    if len(variants) > 1:
        header += ''.join(f'{v + "/" + variants[0]:>20}' for v in variants[1:])
    print(header)

    def mean(variant: str, key) -> float:
        values = [key(r) for r in results[variant]]
        return sum(values) / len(values)

    rows = [(n, lambda r, n=n: r['cpu_ms'].get(n, math.nan)) for n in nodes]  # nan: none
    rows += [('total', lambda r: r['total_ms']), ('x real time', lambda r: r['rtf'])]
    for label, key in rows:
        line = f'{label:<16}' + ''.join(f'{mean(v, key):>12.2f}' for v in variants)
        base = mean(variants[0], key)
        line += ''.join(f'{mean(v, key) / base if base else math.nan:>20.2f}' for v in variants[1:])
        print(line)
    print(f'machine load   {os.getloadavg()[0]:.2f} (1-min load average at the end; 2 cores)')
    reference = tmp / f'0_{variants[0]}_0'
    for i in range(args.repeat):
        for j, variant in enumerate(variants):
            bag = tmp / f'{j}_{variant}_{i}'
            if bag == reference:
                continue
            diff = bag_differences(reference, bag)
            verdict = 'equal message for message' if not diff else 'differs: ' + '; '.join(diff)
            print(f'bag {variant} #{i + 1} vs {variants[0]} #1: {verdict}')
    shutil.rmtree(tmp)
    if args.profile is not None:
        for variant in variants:
            for node in nodes:
                path = args.profile / f'{variant}_{node}.txt'
                if not path.is_file():
                    continue
                total, top, incl = summarize_profile(path)
                print(f'\n[{variant}] {node}: {total} samples')
                for name, share in top:
                    print(f'  own  {share:6.1%}  {name}')
                for name, share in incl.items():
                    print(f'  incl {share:6.1%}  {name}')
    return 0


if __name__ == '__main__':
    threading.current_thread().name = 'bench'
    raise SystemExit(main())

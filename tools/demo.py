# SPDX-License-Identifier: Apache-2.0
"""The demonstration behind ``make demo``.

1. The study's matrix (16 runs: one-way delay 0/250/400/500 ms x no compensation and
   the sliding observer with lambda 0.5/1/1.5) with the offline engine, analysed into
   ``results/paper/report/``.
2. The headline configuration (400 ms, sliding observer lambda 0.5, with its 0 ms and
   uncompensated references) through the live ROS 2 graph (lock-step, a process per
   node) into ``results/headline-graph/``, and with the offline engine into
   ``results/headline-offline/``; that report shows the two engines side by side.
3. Two benches in the loop (``config/experiments/rigs.yaml``): the fuel cell system and
   the in-wheel motors as ``fcev_rig`` processes whose hardware differs from the sites'
   models (+10 % stack resistance, -5 % motor efficiency), 40 s at 400 ms, through the
   live graph (``results/rigs-graph/``) and the offline engine (``results/rigs-offline/``,
   whose report compares the two).

Finished steps are skipped on a second run (delete ``results/`` to start over).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / 'results'


def _experiment_file(name: str) -> str:
    from ament_index_python.packages import get_package_share_directory

    return str(
        Path(get_package_share_directory('fcev_bringup'))
        / 'config'
        / 'experiments'
        / f'{name}.yaml'
    )


def _complete(out: Path, experiment: str) -> bool:
    from fcev_bringup.experiment import load_experiment

    manifest = out / 'manifest.json'
    if not manifest.is_file():
        return False
    done = {r['id'] for r in json.loads(manifest.read_text()).get('runs', [])}
    return done >= {r.id for r in load_experiment(experiment).runs}


def _fcev(*args: str) -> None:
    print(f'\n$ fcev {" ".join(args)}', flush=True)
    done = subprocess.run([sys.executable, '-m', 'fcev_bringup.cli', *args])
    if done.returncode != 0:
        raise SystemExit(done.returncode)


def main() -> int:
    paper, headline = _experiment_file('paper'), _experiment_file('headline')
    out = RESULTS / 'paper'
    if not _complete(out, paper):
        _fcev('experiment', paper, '--out', str(out), '--resume')
    _fcev('analyze', str(out))
    offline = RESULTS / 'headline-offline'
    if not _complete(offline, headline):
        _fcev('experiment', headline, '--out', str(offline), '--resume')
    graph = RESULTS / 'headline-graph'
    if not _complete(graph, headline):
        if graph.exists():
            shutil.rmtree(graph)  # an interrupted live run starts over
        _fcev('run', headline, '--out', str(graph), '--mode', 'lockstep')
    _fcev('analyze', str(offline), '--window', '0', '200', '--compare', str(graph))
    rigs = _experiment_file('rigs')
    rigs_offline, rigs_graph = RESULTS / 'rigs-offline', RESULTS / 'rigs-graph'
    if not _complete(rigs_offline, rigs):
        _fcev('experiment', rigs, '--out', str(rigs_offline), '--resume')
    if not _complete(rigs_graph, rigs):
        if rigs_graph.exists():
            shutil.rmtree(rigs_graph)  # an interrupted live run starts over
        _fcev('run', rigs, '--out', str(rigs_graph), '--mode', 'lockstep')
    _fcev('analyze', str(rigs_offline), '--window', '0', '40', '--compare', str(rigs_graph))
    print('\nreports:')
    for path in (out, offline, rigs_offline):
        print(f'  {path / "report" / "report.html"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

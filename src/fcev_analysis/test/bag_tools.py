# SPDX-License-Identifier: Apache-2.0
"""Test helpers: results directories written by the offline engine and the lock-step graph,
and copies of real bags with a topic dropped, a field changed or another storage.

The analysis library does not import ``fcev_bringup``; its tests do, to read the bags the
platform really writes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sqlite3
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from fcev_bringup.engine import run_experiment
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import run_graph
from fcev_common.typestore import fcev_typestore

#: 40 s of WLTC class 3b from rest at 597 s: pulls away at 600 s, 48 km/h by 613 s, 53 km/h.
SEGMENT = {'name': 'wltc_class3b', 'start_s': 597.0, 'end_s': 637.0}
#: The runs of the shared results directory (experiment order).
RUN_IDS = ('d0_none', 'd250_none', 'd250_sliding_l1', 'd400_none', 'd400_sliding_l0.5')


def experiment(
    cycle: Mapping[str, Any] = SEGMENT,
    *,
    delays: Sequence[float] = (0.0, 0.25, 0.4),
    lambdas: Sequence[float] = (0.5, 1.0),
    recording_period_s: float = 0.1,
    run_ids: Sequence[str] | None = RUN_IDS,
    name: str = 'analysis',
):
    """Experiment on a cycle segment: delays x {none, sliding(lambdas)}, constant link.

    ``run_ids`` keeps only those runs (in experiment order); ``None`` keeps all.
    """
    exp = parse_experiment(
        {
            'name': name,
            'cycle': dict(cycle),
            'step_s': 0.01,
            'recording_period_s': recording_period_s,
            'link': {'model': 'constant', 'delay_s': list(delays)},
            'compensation': [
                {'compensator': 'none'},
                {'compensator': 'sliding', 'lambda': list(lambdas)},
            ],
        }
    )
    if run_ids is None:
        return exp
    missing = set(run_ids) - {r.id for r in exp.runs}
    assert not missing, f'runs {sorted(missing)} not in the experiment'
    return dataclasses.replace(exp, runs=tuple(r for r in exp.runs if r.id in run_ids))


def engine_results(out: Path, exp) -> Path:
    """Run ``exp`` with the offline engine into ``out`` (manifest and bags); return ``out``."""
    run_experiment(exp, out, jobs=1)
    return out


def graph_results(
    out: Path, exp, run_ids: Sequence[str], env: Mapping[str, str], offline: Path
) -> Path:
    """Run ``run_ids`` of ``exp`` through the lock-step ROS graph into ``out``.

    The manifest entries are those of the offline results ``offline`` of the same
    experiment, marked ``engine: graph, mode: lockstep`` as ``fcev run`` writes them.
    """
    entries = {e['id']: e for e in json.loads((offline / 'manifest.json').read_text())['runs']}
    runs = []
    for run_id in run_ids:
        result = run_graph(
            exp, exp.run(run_id), out / 'bags' / run_id, mode='lockstep', env=env, timeout_s=300
        )
        assert not result.interrupted, run_id
        entry = {k: v for k, v in entries[run_id].items() if k != 'summary'}
        runs.append(dict(entry, engine='graph', mode='lockstep', wall_time_s=result.wall_time_s))
    (out / 'manifest.json').write_text(json.dumps({'runs': runs}, indent=1))
    return out


def bag_file(bag: Path, suffix: str = '.mcap') -> Path:
    """The single storage file of a bag directory."""
    files = sorted(bag.glob(f'*{suffix}'))
    assert len(files) == 1, f'{bag}: {len(files)} {suffix} files'
    return files[0]


def copy_bag(
    src: Path,
    dst: Path,
    *,
    drop: Sequence[str] = (),
    edit: Mapping[str, Callable[[Any], Any]] | None = None,
    storage: str = 'mcap',
    with_definitions: bool = True,
) -> Path:
    """Copy a bag message by message, raw except for the edited topics.

    Parameters
    ----------
    drop : sequence of str
        Topics left out of the copy.
    edit : mapping of topic to callable, optional
        ``edit[topic](msg) -> msg`` applied to every deserialized message of ``topic``.
    storage : str
        ``mcap`` or ``sqlite3``.
    with_definitions : bool
        False (sqlite3 only) deletes the stored message definitions afterwards, as in
        bags of older recorders.
    """
    edit = dict(edit or {})
    store = fcev_typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for conn in reader.connections:
            if conn.topic not in drop:
                conns[conn.id] = writer.add_connection(conn.topic, conn.msgtype, typestore=store)
        for conn, timestamp, raw in reader.messages():
            if conn.id not in conns:
                continue
            if conn.topic in edit:
                msg = edit[conn.topic](store.deserialize_cdr(raw, conn.msgtype))
                raw = store.serialize_cdr(msg, conn.msgtype)
            writer.write(conns[conn.id], timestamp, raw)
    if not with_definitions:
        assert storage == 'sqlite3', 'with_definitions=False needs storage sqlite3'
        for db in dst.glob('*.db3'):
            with sqlite3.connect(db) as con:
                con.execute('DELETE FROM message_definitions')
    return dst


def scaled(field: str, factor: float) -> Callable[[Any], Any]:
    """``edit`` callable multiplying ``field`` of every message by ``factor``."""
    return lambda msg: dataclasses.replace(msg, **{field: getattr(msg, field) * factor})


def copy_results(src: Path, dst: Path) -> Path:
    """Byte copy of a results directory (without a report written into it)."""
    return Path(shutil.copytree(src, dst, ignore=shutil.ignore_patterns('report')))

# SPDX-License-Identifier: Apache-2.0
"""Results survive faults: the recorder's bag, the manifest and the results directory.

Each test is named after a finding of the "results at risk" review:

* a live recorder rewrote a ``metadata.yaml`` listing every file once per flush, so a
  flush cost grew with the run length (3600 files at 1 h: 0.8 s per flush);
* the manifest and the metadata were never fsync'd;
* a full disk killed the recorder and nothing stopped the test;
* ``--out`` on a directory without a manifest silently deleted ``bags/<id>``;
* nothing stopped two runs from writing into one directory;
* live runs could not resume.

The recorder's bag is driven here as the recorder drives it (:class:`BagSink`: messages
kept between flushes, one flush per simulated second), without DDS; the process test of
the recorder on a full file system is ``test/test_recorder.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from fcev_analysis.bags import read_topics
from fcev_bringup import graph
from fcev_bringup.bagwriter import FixedLayout, fcev_typestore, reindex
from fcev_bringup.engine import read_manifest, run_experiment, write_manifest
from fcev_bringup.engine.manifest import LOCK_NAME
from fcev_bringup.errors import ExperimentError
from fcev_bringup.experiment import parse_experiment
from fcev_bringup.recorder_node import BagSink, DiskSpaceError
from fcev_common.parameters import ConfigError

NS = 1_000_000_000
#: The graph's recorder: 13 topics; here 10 state-like topics at 100 Hz = 1000 msg/s.
TOPICS = tuple(f'/site1/coupling/out{i}' for i in range(10))
MSGTYPE = 'fcev_msgs/msg/Site1Coupling'
RATE_HZ = 100
SPLIT_S = 10.0
DOC = {
    'name': 'short',
    'cycle': {'name': 'wltc_class3b', 'end_s': 2.0},
    'step_s': 0.01,
    'recording_period_s': 0.1,
    'link': {'model': 'constant', 'delay_s': [0.0, 0.1]},
    'compensation': [{'compensator': 'none'}, {'compensator': 'sliding', 'lambda': 1.0}],
}


@pytest.fixture(scope='module')
def layout():
    return FixedLayout(fcev_typestore(), MSGTYPE)


def _record_second(sink: BagSink, layout: FixedLayout, second: int) -> None:
    """One second of messages on every topic, as the recorder's callbacks hand them over."""
    stamps = second * NS + np.arange(RATE_HZ, dtype=np.int64) * (NS // RATE_HZ)
    payloads = layout.serialize(RATE_HZ, {'header.stamp': stamps, 'seq': stamps // 10**7})
    for topic in TOPICS:
        for stamp, data in zip(stamps, payloads, strict=True):
            sink.write(topic, int(stamp), data.tobytes())


def _wchar() -> int:
    """Bytes this process has passed to write(2) so far (/proc/self/io)."""
    for line in Path('/proc/self/io').read_text().splitlines():
        if line.startswith('wchar:'):
            return int(line.split()[1])
    raise AssertionError('no wchar in /proc/self/io')


def _sink(path: Path, **kwargs) -> BagSink:
    sink = BagSink(path, split_duration_s=SPLIT_S, **kwargs)
    for topic in TOPICS:
        sink.add_topic(topic, MSGTYPE)
    return sink


def test_metadata_cost_per_flush_does_not_grow_with_the_run_length(tmp_path, layout):
    """Bytes written and metadata rewrites per flush, in the first and the 30th split."""
    sink = _sink(tmp_path / 'bag')
    metadata = tmp_path / 'bag' / 'metadata.yaml'
    written, rewrites, inode = [], [], None
    seconds = 300
    for second in range(seconds):
        _record_second(sink, layout, second)
        before = _wchar()
        sink.flush()
        written.append(_wchar() - before)
        now = metadata.stat().st_ino if metadata.exists() else None
        rewrites.append(now != inode)
        inode = now
    sink.close()
    per_split = int(SPLIT_S)
    first, last = np.array(written[1:per_split]), np.array(written[-per_split + 1 :])
    # the same flushes of a split (2nd..10th) write the same bytes, whatever came before
    assert np.all(np.abs(last - first) <= 0.01 * first), (first, last)
    # metadata.yaml is rewritten at the first flush and at splits, not at every flush
    files = sorted((tmp_path / 'bag').glob('*.mcap'))
    assert len(files) == seconds // per_split
    assert sum(rewrites) == len(files), sum(rewrites)
    info = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == seconds * RATE_HZ * len(TOPICS)


def test_a_split_bag_reads_with_rosbags_and_the_analysis(tmp_path, layout):
    sink = _sink(tmp_path / 'bag')
    seconds = 25
    for second in range(seconds):
        _record_second(sink, layout, second)
        sink.flush()
    sink.close()
    bag = tmp_path / 'bag'
    with Reader(bag) as reader:
        assert reader.message_count == seconds * RATE_HZ * len(TOPICS)
        assert reader.start_time == 0
        assert reader.end_time == (seconds * RATE_HZ - 1) * (NS // RATE_HZ) + 1
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == dict.fromkeys(TOPICS, seconds * RATE_HZ)
    assert [p.name for p in sorted(bag.glob('*.mcap'))] == [f'bag_{i}.mcap' for i in range(3)]
    data = read_topics(bag, {TOPICS[0]: ('seq',)})[TOPICS[0]]
    expected = np.arange(seconds * RATE_HZ, dtype=np.int64) * (NS // RATE_HZ)
    np.testing.assert_array_equal(data.stamp_ns, expected)
    np.testing.assert_array_equal(data.log_time_ns, expected)


def test_messages_received_out_of_order_are_written_once_and_in_order(tmp_path, layout):
    """Kept TRANSIENT_LOCAL messages of several writers arrive out of order; each is
    written in the flush after it arrived, never again in later flushes."""
    sink = _sink(tmp_path / 'bag')
    stamps = np.array([3, 1, 2, 0], dtype=np.int64) * (NS // RATE_HZ)
    payloads = layout.serialize(stamps.size, {'header.stamp': stamps, 'seq': stamps // 10**7})
    for stamp, data in zip(stamps, payloads, strict=True):
        sink.write(TOPICS[0], int(stamp), data.tobytes())
    for _ in range(3):
        sink.flush()
    sink.close()
    with Reader(tmp_path / 'bag') as reader:
        logged = [t for c, t, _ in reader.messages() if c.topic == TOPICS[0]]
    assert logged == sorted(stamps.tolist())


def test_a_bag_cut_off_after_a_flush_reads_and_reindex_restores_its_counts(tmp_path, layout):
    """The process dies (no close): every flushed message reads, reindex fixes the counts."""
    sink = _sink(tmp_path / 'bag')
    for second in range(15):
        _record_second(sink, layout, second)
        sink.flush()
    _record_second(sink, layout, 15)  # pending, never flushed: lost with the process
    bag = tmp_path / 'bag'
    stale = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert stale['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap']
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        read = sum(1 for _ in reader.messages())
    assert read == 15 * RATE_HZ * len(TOPICS)
    info = reindex(bag)
    assert info['message_count'] == read
    assert [f['message_count'] for f in info['files']] == [
        10 * RATE_HZ * len(TOPICS),
        5 * RATE_HZ * len(TOPICS),
    ]
    data = read_topics(bag, {TOPICS[3]: ('seq',)})[TOPICS[3]]  # the analysis checks counts
    assert data.stamp_ns.size == 15 * RATE_HZ


def test_a_full_disk_closes_the_recorders_bag_intact(tmp_path, layout):
    free = {'bytes': 10**9}
    sink = _sink(tmp_path / 'bag', min_free_bytes=200 * 10**6, free=lambda path: free['bytes'])
    for second in range(3):
        _record_second(sink, layout, second)
        sink.flush()
    _record_second(sink, layout, 3)
    free['bytes'] = 150 * 10**6
    with pytest.raises(DiskSpaceError, match=r'150\.0 MB free, below min_free_mb = 200'):
        sink.flush()
    with Reader(tmp_path / 'bag') as reader:  # closed: exact counts, every message
        assert reader.message_count == 4 * RATE_HZ * len(TOPICS)
    sink.close()  # the recorder's shutdown closes it again: nothing happens


def test_too_little_free_disk_space_refuses_to_create_the_recorders_bag(tmp_path):
    with pytest.raises(ConfigError, match=r'min_free_mb = 200: only 50\.0 MB free'):
        BagSink(tmp_path / 'bag', min_free_bytes=200 * 10**6, free=lambda path: 50 * 10**6)
    assert not (tmp_path / 'bag').exists()


def _fsynced(monkeypatch) -> list[str]:
    """Paths of the file descriptors passed to os.fsync from now on."""
    synced: list[str] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        synced.append(os.readlink(f'/proc/self/fd/{fd}'))
        real(fd)

    monkeypatch.setattr(os, 'fsync', fsync)
    return synced


def test_manifest_rewrites_are_fsynced(tmp_path, monkeypatch):
    synced = _fsynced(monkeypatch)
    write_manifest(tmp_path, [{'id': 'a'}])
    write_manifest(tmp_path, [{'id': 'a'}, {'id': 'b'}])
    tmp, directory = str(tmp_path / 'manifest.json.tmp'), str(tmp_path)
    assert synced == [tmp, directory, tmp, directory]  # the file before, its directory after
    assert read_manifest(tmp_path) == [{'id': 'a'}, {'id': 'b'}]


def test_bag_metadata_rewrites_are_fsynced(tmp_path, layout, monkeypatch):
    synced = _fsynced(monkeypatch)
    sink = _sink(tmp_path / 'bag')
    _record_second(sink, layout, 0)
    sink.flush()
    sink.close()
    bag = tmp_path / 'bag'
    assert synced.count(str(bag / 'metadata.yaml.tmp')) == 2  # first flush, close
    assert synced.count(str(bag)) == 2
    assert synced.count(str(bag / 'bag_0.mcap')) == 2  # the data, before metadata lists it


def test_out_on_a_directory_without_a_manifest_keeps_its_bags(tmp_path):
    exp = parse_experiment(DOC)
    out = tmp_path / 'out'
    precious = out / 'bags' / exp.runs[0].id / 'data.mcap'
    precious.parent.mkdir(parents=True)
    precious.write_bytes(b"someone else's data")
    with pytest.raises(ExperimentError, match=f'{precious.parent}.*no manifest.json.*--force'):
        run_experiment(exp, out, jobs=1)
    assert precious.read_bytes() == b"someone else's data"
    assert not (out / 'manifest.json').exists()
    entries = run_experiment(exp, out, jobs=1, force=True)
    assert [e['id'] for e in entries] == [r.id for r in exp.runs]
    assert not precious.exists()


def test_a_changed_run_does_not_replace_its_listed_bag_without_force(tmp_path):
    exp = parse_experiment(DOC)
    out = tmp_path / 'out'
    run_experiment(exp, out, jobs=1)
    changed = parse_experiment({**DOC, 'cycle': {**DOC['cycle'], 'end_s': 3.0}})
    assert [r.id for r in changed.runs] == [r.id for r in exp.runs]  # same runs, new config
    before = {p: p.stat().st_mtime_ns for p in (out / 'bags').rglob('*')}
    with pytest.raises(ExperimentError, match='the manifest lists them'):
        run_experiment(changed, out, jobs=1, resume=True)
    assert {p: p.stat().st_mtime_ns for p in (out / 'bags').rglob('*')} == before
    entries = run_experiment(changed, out, jobs=1, resume=True, force=True)
    assert all(e['summary']['simulated_s'] > 2.5 for e in entries)


def test_two_runs_cannot_write_into_one_directory(tmp_path):
    exp = parse_experiment(DOC)
    out = tmp_path / 'out'
    holder = subprocess.Popen(
        [
            sys.executable,
            '-c',
            'import sys, time\n'
            'from fcev_bringup.engine.manifest import results_lock\n'
            'with results_lock(sys.argv[1]):\n'
            '    print("held", flush=True)\n'
            '    time.sleep(60)\n',
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == 'held'
        message = f'{out}: another run is writing into this directory \\(pid {holder.pid} '
        with pytest.raises(ExperimentError, match=message):
            run_experiment(exp, out, jobs=1)
        with pytest.raises(ExperimentError, match=message):
            graph.run_live(exp, out)
        assert not (out / 'bags').exists()
    finally:
        holder.kill()
        holder.wait()
    time.sleep(0.05)
    assert len(run_experiment(exp, out, jobs=1)) == len(exp.runs)  # the kernel freed it
    assert (out / LOCK_NAME).read_text() == ''  # no holder


def test_live_runs_resume_with_the_runs_they_still_lack(tmp_path, monkeypatch):
    """fcev run --resume: finished runs kept, the interrupted one's bag kept unless --force."""
    exp = parse_experiment(DOC)
    out = tmp_path / 'out'
    started: list[str] = []

    def fake_run_graph(experiment, run, bag_path, **kwargs):
        started.append(run.id)
        bag_path.mkdir(parents=True)
        (bag_path / 'data').write_text(run.id)
        if run.id == exp.runs[1].id and len(started) == 2:
            raise KeyboardInterrupt  # Ctrl-C during the second run
        return graph.GraphRun(run.id, bag_path, 1.0, 2.0, False, {})

    monkeypatch.setattr(graph, 'run_graph', fake_run_graph)
    with pytest.raises(KeyboardInterrupt):
        graph.run_live(exp, out)
    first = read_manifest(out)
    assert [e['id'] for e in first] == [exp.runs[0].id]
    assert json.loads((out / 'manifest.json').read_text())['interrupted'][0]['id'] == (
        exp.runs[1].id
    )
    with pytest.raises(graph.GraphError, match='--resume'):
        graph.run_live(exp, out)
    interrupted = out / 'bags' / exp.runs[1].id
    with pytest.raises(ExperimentError, match=f'{interrupted}.*--force'):
        graph.run_live(exp, out, resume=True)
    assert (interrupted / 'data').exists()
    entries = graph.run_live(exp, out, resume=True, force=True)
    assert [e['id'] for e in entries] == [r.id for r in exp.runs]
    assert entries[0] == first[0]  # kept, not run again
    assert started == [exp.runs[0].id, exp.runs[1].id] + [r.id for r in exp.runs[1:]]
    assert read_manifest(out) == entries

# SPDX-License-Identifier: Apache-2.0
"""The recorder keeps every message on SIGINT/SIGTERM and all but the last flush on SIGKILL,
and a full disk stops it with its bag intact and the sites' e-stops engaged.

A publisher process sends two coupling topics at 100 Hz (wall clock, seq numbers, a log
of what it sent and when); the recorder records both (SIGKILL: in MCAP files split at
every flush). After a few seconds the recorder gets a signal; the bag must read with
rosbags, hold a contiguous run of seq numbers per topic up to what was published before
the signal (SIGINT, SIGTERM: all but the last ~0.1 s in flight; SIGKILL: all but at most
one flush period), and its metadata.yaml must describe exactly the MCAP files and
messages in the directory (after SIGKILL once ``reindex`` has brought the open file's
counts up to date, as ``ros2 bag reindex`` does for rosbag2).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest
import yaml

from fcev_bringup.bagwriter import reindex
from fcev_bringup.recorder_node import EXIT_DISK_FULL

TOPICS = {'/site1/coupling/out': 'Site1Coupling', '/site2/coupling/out': 'Site2Coupling'}
RATE_HZ = 100.0
FLUSH_PERIOD_S = 1.0
RECORD_S = 3.5
IN_FLIGHT_S = 0.1  # samples published this close to the signal may still be in transit
KILL_MARGIN_S = 0.3  # scheduling margin on top of one flush period
SPLIT_S = 0.5  # SIGKILL and full disk: a new MCAP file at every flush (flush_period_s 1 s)


def _start_recorder(procs, bag: Path, *params: str):
    topics = ','.join(f'"{t}"' for t in TOPICS)
    args = [f'bag_path:={bag}', f'topics:=[{topics}]', f'flush_period_s:={FLUSH_PERIOD_S}']
    args += list(params)
    recorder = procs.node(
        'recorder', 'fcev_bringup', 'recorder', *(a for p in args for a in ('-p', p))
    )
    deadline = time.monotonic() + 60.0
    while 'recording 2 topics' not in procs.log('recorder'):
        procs.check_running()
        assert time.monotonic() < deadline, procs.log('recorder')
        time.sleep(0.05)
    return recorder


def _start_publisher(procs, sent_log: Path) -> None:
    procs.script(
        'publisher',
        np_.PUBLISHER,
        '--log',
        str(sent_log),
        '--rate-hz',
        str(RATE_HZ),
        *(f'{t}:{k}' for t, k in TOPICS.items()),
    )


def _record(tmp_path: Path, ros_env: dict, sig: int, *params: str) -> dict:
    bag = tmp_path / 'bag'
    sent_log = tmp_path / 'sent.txt'
    with np_.Processes(ros_env, tmp_path / 'logs') as procs:
        _start_publisher(procs, sent_log)
        recorder = _start_recorder(procs, bag, *params)
        time.sleep(RECORD_S)
        procs.check_running()
        signalled_ns = time.time_ns()
        recorder.send_signal(sig)
        code = recorder.wait(timeout=20.0)
        log = procs.log('recorder')
        # the publisher waits up to 15 s for acknowledgements on its way out, which a
        # SIGKILLed recorder never sends
        procs.stop('publisher', timeout_s=60.0)
    sent = np.loadtxt(sent_log, dtype=np.int64, ndmin=2)
    return {
        'bag': bag,
        'code': code,
        'log': log,
        'signalled_ns': signalled_ns,
        'sent_seq': sent[:, 0],
        'sent_stamp': sent[:, 1],
    }


def _read_bag(bag: Path) -> dict[str, list[tuple[int, int, int]]]:
    """Per topic: (log time, seq, stamp) of every message, in bag order."""
    from rosbags.highlevel import AnyReader

    from fcev_bringup.bagwriter import fcev_typestore

    out: dict[str, list] = {t: [] for t in TOPICS}
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * np_.NS + msg.header.stamp.nanosec
            out[conn.topic].append((log_time, msg.seq, stamp))
    return out


def _check_metadata(bag: Path, messages: dict[str, list]) -> dict:
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert sorted(info['relative_file_paths']) == files
    assert [f['path'] for f in info['files']] == info['relative_file_paths']
    assert info['storage_identifier'] == 'mcap'
    counts = {
        t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']
    }
    assert counts == {t: len(m) for t, m in messages.items()}
    assert info['message_count'] == sum(counts.values())
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    log_times = np.array([m[0] for ms in messages.values() for m in ms])
    assert info['starting_time']['nanoseconds_since_epoch'] == log_times.min()
    assert info['duration']['nanoseconds'] == log_times.max() - log_times.min()
    types = {
        t['topic_metadata']['name']: t['topic_metadata']['type']
        for t in info['topics_with_message_count']
    }
    assert types == {t: f'fcev_msgs/msg/{k}' for t, k in TOPICS.items()}
    return info


def _check_contiguous(run: dict, messages: dict[str, list]) -> dict[str, float]:
    """Seq contiguous per topic; return the newest seconds lost per topic."""
    before = run['sent_stamp'] <= run['signalled_ns']
    last_sent = int(run['sent_seq'][before].max())
    lost_s = {}
    for topic, items in messages.items():
        seq = np.array([s for _, s, _ in items])
        log_times = np.array([t for t, _, _ in items])
        assert seq.size > RECORD_S * RATE_HZ / 2, (topic, seq.size)
        np.testing.assert_array_equal(np.diff(seq), 1, err_msg=f'{topic}: seq not contiguous')
        assert np.all(np.diff(log_times) >= 0), f'{topic}: log times go back'
        # A message is logged after it was stamped and before the recorder stopped.
        stamps = np.array([s for _, _, s in items])
        assert np.all(log_times >= stamps)
        lost_s[topic] = (last_sent - seq[-1]) / RATE_HZ
    return lost_s


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_clean_stop_keeps_every_message_up_to_the_signal(tmp_path, ros_env, sig):
    run = _record(tmp_path, ros_env, sig)
    assert run['code'] == 0, run['log']
    assert 'Traceback' not in run['log'], run['log']
    messages = _read_bag(run['bag'])
    info = _check_metadata(run['bag'], messages)
    assert len(info['files']) == 1  # split_duration_s 60 s
    lost_s = _check_contiguous(run, messages)
    for topic, lost in lost_s.items():
        assert lost <= IN_FLIGHT_S, f'{topic}: newest {lost:.2f} s missing after {sig!r}'
    assert not [p for p in run['bag'].iterdir() if p.name.startswith('.')]


@pytest.mark.realtime(24)
def test_sigkill_loses_at_most_one_flush_period(tmp_path, ros_env):
    run = _record(tmp_path, ros_env, signal.SIGKILL, f'split_duration_s:={SPLIT_S}')
    assert run['code'] == -signal.SIGKILL
    messages = _read_bag(run['bag'])  # every file reads as it is
    listed = yaml.safe_load((run['bag'] / 'metadata.yaml').read_text())
    listed = listed['rosbag2_bagfile_information']['relative_file_paths']
    files = sorted(p.name for p in run['bag'].glob('*.mcap'))
    # a kill inside a split can leave the new file (still without messages) unlisted
    assert set(listed) <= set(files) and len(files) - len(listed) <= 1, (listed, files)
    assert len(files) >= 3  # a file per flush: the counts of every file are rebuilt
    reindex(run['bag'])
    _check_metadata(run['bag'], messages)
    lost_s = _check_contiguous(run, messages)
    for topic, lost in lost_s.items():
        assert lost <= FLUSH_PERIOD_S + KILL_MARGIN_S, f'{topic}: newest {lost:.2f} s lost'
    print(f'SIGKILL lost the newest {max(lost_s.values()):.2f} s')


def test_a_full_disk_stops_the_recorder_with_its_bag_intact(tmp_path, ros_env):
    """A 64 MB tmpfs filled below min_free_mb: clean close, both e-stops engaged, exit 3."""
    disk = tmp_path / 'disk'
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip('mounting a small tmpfs needs root')
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=64m', 'tmpfs', str(disk)])
    if mounted.returncode != 0:
        pytest.skip('cannot mount a tmpfs here')
    try:
        bag, probe_out, ready = disk / 'bag', tmp_path / 'estop.jsonl', tmp_path / 'ready'
        with np_.Processes(ros_env, tmp_path / 'logs') as procs:
            _start_publisher(procs, tmp_path / 'sent.txt')
            recorder = _start_recorder(
                procs, bag, 'min_free_mb:=32.0', f'split_duration_s:={SPLIT_S}'
            )
            estops = ('/site1/estop:std_msgs/msg/Bool', '/site2/estop:std_msgs/msg/Bool')
            procs.script(
                'probe', np_.PROBE, '--out', str(probe_out), '--ready', str(ready), *estops
            )
            procs.wait_for(ready, 60.0)
            time.sleep(2 * FLUSH_PERIOD_S)
            (disk / 'filler').write_bytes(bytes(40 << 20))  # 24 MB free: below 32 MB
            filled_ns = time.time_ns()
            code = recorder.wait(timeout=20.0)
            procs.stopped.add('recorder')
            log = procs.log('recorder')
            time.sleep(0.5)
            procs.stop('probe')
            procs.stop('publisher')
        assert code == EXIT_DISK_FULL, log
        assert 'below min_free_mb = 32' in log and 'e-stop sent on' in log, log
        messages = _read_bag(bag)
        _check_metadata(bag, messages)  # closed cleanly: exact counts, no reindex needed
        for topic, items in messages.items():
            seq = np.array([s for _, s, _ in items])
            assert seq.size > 2 * FLUSH_PERIOD_S * RATE_HZ, (topic, seq.size)
            np.testing.assert_array_equal(np.diff(seq), 1, err_msg=f'{topic}: not contiguous')
            assert max(t for t, _, _ in items) <= filled_ns + int(FLUSH_PERIOD_S * np_.NS) * 2
        engaged = {m['topic'] for m in np_.read_lines(probe_out) if m['msg']['data'] is True}
        assert engaged == {'/site1/estop', '/site2/estop'}
    finally:
        subprocess.run(['umount', '-l', str(disk)], check=False)

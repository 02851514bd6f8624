# SPDX-License-Identifier: Apache-2.0
"""A steady forged stream with current stamps from another publisher does not keep the
link up (issue 14, "Forged samples"; docs/design.md, "Hostile input on the coupling
topics", 5).

A site-2 node in paced mode on the wall clock receives a genuine stream; a second
publisher process then publishes its own stream, with current stamps, on the same topic.
The site pins the first publisher, so while the forger is matched its samples (which it
cannot tell from the genuine ones) are dropped as foreign and the link goes down: the
safe state. Once the forger has gone, the link comes back up.
"""

from __future__ import annotations

import time
from pathlib import Path

import node_processes as np_
import pytest

pytestmark = pytest.mark.realtime(11)

REPORT_PERIOD_S = 0.25
TIMEOUT_S = 1.5  # link timeout: a loaded machine's stalls of the genuine stream stay below
TOPIC = '/site2/coupling/in'


def _link_statuses(lines: list[dict]) -> list[dict]:
    out = []
    for m in lines:
        if m['topic'] != '/diagnostics':
            continue
        for s in m['msg']['status']:
            if s['name'] == 'site2: link':
                out.append({**{kv['key']: kv['value'] for kv in s['values']}, 'level': s['level']})
    return out


def _publisher(procs, name: str, log: Path) -> None:
    procs.script(name, np_.PUBLISHER, '--log', str(log), f'{TOPIC}:Site1Coupling')


def _wait_for(procs, out: Path, what: str, ok, after: int, timeout_s: float = 30.0) -> int:
    """Index of the first link status after the first ``after`` for which ``ok`` holds."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        procs.check_running()
        statuses = _link_statuses(np_.read_lines(out)) if out.exists() else []
        for i in range(after, len(statuses)):
            if ok(statuses[i]):
                return i
        time.sleep(REPORT_PERIOD_S)
    raise AssertionError(f'{what}: not within {timeout_s:g} s')


def _flowing(s: dict) -> bool:
    return s['state'] == 'up' and int(s['accepted']) > 0


def test_a_steady_forged_stream_from_another_publisher_does_not_keep_the_link_up(tmp_path, ros_env):
    out = tmp_path / 'probe.jsonl'
    ready = tmp_path / 'ready'
    with np_.Processes(ros_env, tmp_path / 'logs') as procs:
        procs.node(
            'site2',
            'fcev_site2',
            'site2',
            '-p',
            'use_sim_time:=false',
            '-p',
            'lockstep:=false',
            '-p',
            f'diagnostics_period_s:={REPORT_PERIOD_S}',
            '-p',
            f'link.timeout_s:={TIMEOUT_S}',
            '-p',
            'link.resume_s:=0.5',
            '-p',
            'link.check_age:=false',
        )
        procs.script(
            'probe',
            np_.PROBE,
            '--out',
            str(out),
            '--ready',
            str(ready),
            '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
        )
        procs.wait_for(ready, timeout_s=60.0)
        _publisher(procs, 'genuine', tmp_path / 'genuine.txt')
        up = _wait_for(procs, out, 'link up', _flowing, after=0)  # the genuine stream
        _publisher(procs, 'forger', tmp_path / 'forger.txt')
        procs.wait_for(tmp_path / 'forger.txt', timeout_s=60.0)  # publishing
        down = _wait_for(procs, out, 'link down', lambda s: s['state'] == 'down', after=up)
        time.sleep(2.0)  # the forger keeps publishing current samples
        procs.check_running()
        during = len(_link_statuses(np_.read_lines(out)))
        assert procs.stop('forger') == 0
        back = _wait_for(procs, out, 'link up again', _flowing, after=during)  # forger gone
        procs.stop('genuine')
        procs.stop('probe')
        assert procs.stop('site2') == 0
        log = procs.log('site2')
    assert 'Traceback' not in log, log
    statuses = _link_statuses(np_.read_lines(out))
    assert int(statuses[up]['foreign']) == 0
    attacked = statuses[down:during]
    assert len(attacked) >= 2.0 / REPORT_PERIOD_S - 2
    assert {s['state'] for s in attacked} == {'down'}, attacked  # down while it publishes
    assert int(attacked[-1]['foreign']) > 100 and attacked[-1]['level'] == [2]  # ERROR
    assert statuses[back]['state'] == 'up' and int(statuses[back]['accepted']) > int(
        attacked[-1]['accepted']
    )  # the genuine samples count again

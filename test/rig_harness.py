# SPDX-License-Identifier: Apache-2.0
"""A site node paced on the wall clock next to a rig process, for the rig system tests.

:func:`run_site_with_rig` starts a probe (``topic_probe.py``) of ``/diagnostics`` and the
given topics, the rig (a script) and the site node with its component as a rig and the
other site absent (link monitor off), waits until ``done(probe lines)`` holds, lets one
more diagnostics period pass and stops them; :func:`rig_statuses` reads the rig's status
from what the probe recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import node_processes

#: The site that owns each component, and its package.
SITES = {'fuel_cell': 'site1', 'battery': 'site1', 'motor': 'site2', 'road_load': 'site2'}
#: Step 0 this long after the parameters are written: every process started and matched
#: (a site node loads its compiled kernels first: 1.5 s after its start in a clean clone's
#: make test; 25 s were too few at a load average of 16).
START_DELAY_S = 20.0


def site_parameters(component: str, **extra: Any) -> dict[str, Any]:
    """Parameters of the component's site: paced on the wall clock from a common start,
    the component as a rig, no other site (link monitor off), diagnostics every 0.5 s."""
    return {
        'use_sim_time': False,
        'start_time_s': time.time() + START_DELAY_S,
        f'{component}.source': 'rig',
        'rig.max_age_s': 0.2,
        'link.timeout_s': 0.0,
        'diagnostics_period_s': 0.5,
        **extra,
    }


def run_site_with_rig(
    tmp: Path,
    env: Mapping[str, str],
    component: str,
    params: Mapping[str, Any],
    rig: Sequence[str],
    topics: Sequence[str],
    done: Callable[[list[dict]], bool],
    timeout_s: float = 90.0 + START_DELAY_S,
) -> list[dict]:
    """Run the site of ``component`` (``params``) against the rig script ``rig`` (path and
    arguments) until ``done(lines)`` holds for the probe's lines of ``/diagnostics`` and
    ``topics`` (``TOPIC:PKG/msg/TYPE``); return those lines."""
    site = SITES[component]
    probe = tmp / 'probe.jsonl'
    file = node_processes.write_params(tmp / f'{site}.yaml', site, params)
    with node_processes.Processes(env, tmp / 'logs') as procs:
        procs.script(
            'probe',
            node_processes.PROBE,
            '--out',
            str(probe),
            '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
            *topics,
        )
        procs.script('rig', Path(rig[0]), *rig[1:])
        procs.node(site, f'fcev_{site}', site, '--params-file', str(file))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            procs.check_running()
            if probe.exists() and done(node_processes.read_lines(probe)):
                break
            time.sleep(0.2)
        time.sleep(1.0)  # the next diagnostics
        for name in (site, 'rig', 'probe'):
            procs.stop(name)
    return node_processes.read_lines(probe)


def rig_statuses(lines: list[dict], component: str) -> Iterator[tuple[int, dict[str, str]]]:
    """(level, values) of every ``<site>: rig <component>`` status the probe recorded."""
    name = f'{SITES[component]}: rig {component}'
    for x in lines:
        for status in x['msg'].get('status', []) if x['topic'] == '/diagnostics' else []:
            if status['name'] == name:
                level = status['level']  # a byte: a list of one integer in the probe's JSON
                level = level[0] if isinstance(level, list) else level
                yield level, {kv['key']: kv['value'] for kv in status['values']}

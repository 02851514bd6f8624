# SPDX-License-Identifier: Apache-2.0
"""Wall-clock run of the sites and a 250 ms relay, measured by a probe (test and bench helper).

site1, site2, delay_relay (constant delay both ways) and one observer per site
(compensator none) run on the wall clock (``use_sim_time: false``, ``lockstep: false``),
as on real rigs, with the parameter files ``fcev run`` would write. A probe process
subscribed to both ``…/coupling/in`` topics logs every relayed sample with its arrival
time (the probe's callback, on its wall clock) and its reception time at the middleware;
that probe spins rclpy's single-threaded executor, the one that passes the message
info. A second probe, spun by the events executor as the graph's nodes are, logs the
arrival at a callback like a receiving node's.
``test/test_paced_delay.py`` asserts on the samples, ``bench/paced_delay.py`` prints the
distribution of the timing error.
"""

from __future__ import annotations

import importlib.util
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import node_parameters

_spec = importlib.util.spec_from_file_location(
    'node_processes', Path(__file__).with_name('node_processes.py')
)
np_ = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(np_)

DELAY_S = 0.25
STATS_PERIOD_S = 0.5
IN_TOPICS = {
    '/site2/coupling/in': ('fcev_msgs/msg/Site1Coupling', 'site1_to_site2'),
    '/site1/coupling/in': ('fcev_msgs/msg/Site2Coupling', 'site2_to_site1'),
}
NODES = {  # node name -> (package, executable), in start order
    'delay_relay': ('fcev_observer', 'delay_relay'),
    'observer_site1': ('fcev_observer', 'observer'),
    'observer_site2': ('fcev_observer', 'observer'),
    'site1': ('fcev_site1', 'site1'),
    'site2': ('fcev_site2', 'site2'),
}


@dataclass
class Direction:
    """Relayed samples of one direction as the probe saw them.

    ``seq``, ``stamp`` [ns], ``arrival`` (probe callback) [ns] and ``received``
    (middleware reception) [ns] per sample in arrival order, ``node_arrival`` [ns] the
    events-executor probe's callback time of the same sample (-1: that probe did not
    get it); ``startup`` marks the
    samples stamped before both directions were seen flowing; ``statistics`` is the
    relay's last ``/link/statistics`` message of the direction.
    """

    topic: str
    seq: np.ndarray
    stamp: np.ndarray
    arrival: np.ndarray
    received: np.ndarray
    node_arrival: np.ndarray
    startup: np.ndarray
    statistics: dict

    @property
    def delay_s(self) -> np.ndarray:
        """One-way delay ``arrival - stamp`` of every sample [s]."""
        return (self.arrival - self.stamp) * 1e-9

    @property
    def node_delay_s(self) -> np.ndarray:
        """``arrival at the events-executor probe - stamp`` of every sample [s] (NaN where
        that probe did not get it)."""
        got = self.node_arrival >= 0
        return np.where(got, (self.node_arrival - self.stamp) * 1e-9, np.nan)

    @property
    def middleware_delay_s(self) -> np.ndarray:
        """``reception at the middleware - stamp`` of every sample [s]."""
        return (self.received - self.stamp) * 1e-9


def _wall_clock_parameters(tmp_path: Path) -> dict[str, dict]:
    experiment = parse_experiment(
        {
            'name': 'paced_delay',
            'cycle': {'name': 'wltc_class3b', 'end_s': 120.0},
            'step_s': 0.01,
            'link': {'model': 'constant', 'delay_s': [DELAY_S]},
            'compensation': [{'compensator': 'none'}],
            'reference': False,  # the delayed run only
        }
    )
    params = node_parameters(
        experiment, experiment.runs[0], mode='paced', bag_path=tmp_path / 'bag'
    )
    for values in params.values():
        if 'use_sim_time' in values:
            values['use_sim_time'] = False
        if 'lockstep' in values:
            values['lockstep'] = False
    params['delay_relay']['statistics_period_s'] = STATS_PERIOD_S
    return params


def run_relay(
    tmp_path: Path, env: Mapping[str, str], measure_s: float, info_probe: bool = True
) -> tuple[dict[str, Direction], str]:
    """Run the wall-clock graph for ``measure_s`` once samples flow both ways.

    Without ``info_probe`` only the events-executor probe runs (one reader fewer to wake
    per relayed sample); ``received`` is then -1 and ``arrival`` is ``node_arrival``.

    Returns
    -------
    dict of str to Direction, str
        The samples per ``…/coupling/in`` topic, and the CPU share of each node (of one
        core) with the load average, as text.
    """
    params = _wall_clock_parameters(tmp_path)
    out = tmp_path / 'probe.jsonl'
    ready = tmp_path / 'ready'
    node_out = tmp_path / 'node_probe.jsonl'
    in_topics = [f'{t}:{k}' for t, (k, _) in IN_TOPICS.items()]
    with np_.Processes(env, tmp_path / 'logs') as procs:
        if info_probe:
            procs.script(
                'node_probe',
                np_.PROBE,
                '--out',
                str(node_out),
                '--executor',
                'events',
                *in_topics,
            )
        procs.script(
            'probe',
            np_.PROBE,
            '--out',
            str(out),
            '--ready',
            str(ready),
            '--executor',
            'single' if info_probe else 'events',
            *in_topics,
            '/link/statistics:fcev_msgs/msg/LinkStatistics',
        )
        for node, (package, exe) in NODES.items():
            file = np_.write_params(tmp_path / f'{node}.yaml', node, params[node])
            args = ['-r', f'__node:={node}', '--params-file', str(file)]
            procs.node(node, package, exe, *args)
            if node == 'observer_site2':  # relay up before the sites send
                procs.wait_for(ready, timeout_s=60.0)
        deadline = time.monotonic() + 60.0
        while not set(IN_TOPICS) <= {m['topic'] for m in np_.read_lines(out)}:
            procs.check_running()
            assert time.monotonic() < deadline, 'no relayed samples'
            time.sleep(0.1)
        flowing_ns = time.time_ns()
        cpu_s = {node: procs.cpu_seconds(node) for node in NODES}
        time.sleep(measure_s)
        procs.check_running()
        cpu = ', '.join(
            f'{node} {(procs.cpu_seconds(node) - cpu_s[node]) / measure_s:.0%}' for node in NODES
        )
        cpu += ' (load average {:.1f} {:.1f} {:.1f})'.format(*os.getloadavg())
        for node in NODES:
            assert 'Traceback' not in procs.log(node), procs.log(node)
        # Clean stops on signals are the recorder test's subject; here only the run counts.
        for node in ('site1', 'site2'):
            procs.stop(node)
        time.sleep(DELAY_S + 3 * STATS_PERIOD_S)  # the relay delivers what is pending
        procs.check_running()
        procs.stop('probe')
        if info_probe:
            procs.stop('node_probe')
    lines = np_.read_lines(out)
    node_lines = np_.read_lines(node_out) if info_probe else lines
    directions = {}
    for topic, (_, direction) in IN_TOPICS.items():
        items = [m for m in lines if m['topic'] == topic]
        stats = [
            m['msg']
            for m in lines
            if m['topic'] == '/link/statistics' and m['msg']['direction'] == direction
        ]
        stamp = np.array([m['msg']['header']['stamp'] for m in items], dtype=np.int64)
        seq = np.array([m['msg']['seq'] for m in items], dtype=np.int64)
        at_node = {m['msg']['seq']: m['arrival_ns'] for m in node_lines if m['topic'] == topic}
        directions[topic] = Direction(
            topic=topic,
            seq=seq,
            stamp=stamp,
            arrival=np.array([m['arrival_ns'] for m in items], dtype=np.int64),
            received=np.array(
                [-1 if m['received_ns'] is None else m['received_ns'] for m in items],
                dtype=np.int64,
            ),
            node_arrival=np.array([at_node.get(int(q), -1) for q in seq], dtype=np.int64),
            startup=stamp < flowing_ns,
            statistics=stats[-1] if stats else {},
        )
    return directions, cpu

# SPDX-License-Identifier: Apache-2.0
"""Two sites on two emulated hosts: network namespaces joined by a delayed Ethernet link.

Site 1 and site 2 of the FCEV graph run in two Linux network namespaces, each with its
own loopback and one Ethernet interface on a /30. The interfaces are the two ends of a
user-space delay line (:mod:`fcev_bringup.delayline`), so every DDS packet between the
sites — discovery, data, heartbeats, acknowledgements — crosses a link with a one-way
delay per direction, as it would cross the Internet between two labs. No relay node
runs: the delay is the network's, and the receivers measure it from the stamps.

DDS in each namespace is configured as it would be on a real host of a two-lab setup
(see ``docs/two_sites.md``):

* ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` — no shared memory, all traffic through sockets;
* a Fast DDS XML profile (``FASTDDS_DEFAULT_PROFILES_FILE``) with multicast discovery
  off and static initial peers: the other site's address and this host's loopback;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so that the ROS layer leaves the
  profile as it is, and one ``ROS_DOMAIN_ID`` for both sites.

The namespaces, the link and the processes in them are :mod:`fcev_bringup.netns`
(:class:`~fcev_bringup.netns.TwoHosts`, a context manager that removes them on every way
out; root is needed); this module runs the FCEV graph on them.

In each namespace the graph is: ``site<i>``, ``observer`` (``site: site<i>``) and
``recorder``, the site and the observer in one container process (``site<i>``; see
``docs/design.md``, "Processes: one per node, or composed"), on the wall clock
(``use_sim_time: false``, ``lockstep: false``), all given one start time
(``start_time_s``) so that both sites step on the same time grid from the same instant.
The site consumes the observer's estimate (``input_topic: /site<i>/coupling/estimate``);
the observer, and the site's link-health monitor, read the other site's outgoing topic
as it arrives over the link (``/site<i>/coupling/in:=/site<j>/coupling/out``). Each
recorder writes the topics of its own site and the remote outgoing topic as received
there; :func:`merge_site_bags` puts them into one bag of the standard layout
(``docs/design.md``), the received samples under ``/site<i>/coupling/in`` with their
arrival times as log times.

A component the experiment names as a rig (its ``rigs`` section, :mod:`fcev_bringup.rigs`)
runs as an ``fcev_rig`` process (``rig_<component>``) in the namespace of the site that
owns it, on the wall clock from its own start (a bench samples on its own clock, not on
the sites' grid); that host's recorder also writes the component's command and
measurement topics.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from fcev_common.contract import (
    DIAGNOSTICS_TOPIC,
    DIRECTION_NAMES,
    ESTOP_SERVICES,
    MODEL_COPY_KINDS,
    PARAMETER_CHANGES_TOPIC,
    SITES,
    STATES,
    received_by,
    relative,
    site_topics,
)
from fcev_common.rig_seam import COMPONENTS
from fcev_common.typestore import message_definition

from .bagwriter import fcev_typestore
from .dds import dds_environment, fastdds_profile
from .engine import reference_speed
from .errors import ParameterError
from .experiment import load_site
from .graph import NODES, executable, node_parameters
from .netns import SiteHost, TwoHostError, TwoHosts, log_tail, preflight
from .rigs import rig_node_name, rig_nodes

__all__ = [
    'LOCAL_TOPICS',
    'SITES',
    'SiteHost',
    'TwoHostError',
    'TwoHostRun',
    'TwoHosts',
    'dds_environment',
    'fastdds_profile',
    'merge_site_bags',
    'preflight',
    'run_two_hosts',
    'site_parameters',
]

_OTHER = {site: received_by(site).sender for site in SITES}

#: Topics each namespace's recorder writes (the remote ``…/coupling/out`` as received):
#: its site's outgoing samples, the remote ones, its estimate, its states, its observer's
#: status, the diagnostics and the parameter changes.
LOCAL_TOPICS = {
    site: (
        site_topics(site).out,
        site_topics(_OTHER[site]).out,
        site_topics(site).estimate,
        *(t for t in STATES if t.startswith(f'/{site}/')),
        site_topics(site).observer_status,
        DIAGNOSTICS_TOPIC,
        PARAMETER_CHANGES_TOPIC,
    )
    for site in SITES
}


def site_parameters(
    experiment: Any,
    run: Any,
    site: str,
    bag_path: Path,
    delay_s: Mapping[str, float] | None = None,
    start_time_s: float = 0.0,
    site_overrides: Mapping[str, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """Parameters of the nodes of one host: ``site<i>``, ``observer_site<i>``, ``recorder_site<i>``
    and ``rig_<component>`` for each rig of the experiment that site ``site<i>`` owns.

    The graph's parameters (:func:`fcev_bringup.graph.node_parameters`) on the wall clock
    (``use_sim_time: false``, ``lockstep: false``), with the start time ``start_time_s``
    (UNIX time [s], 0: each node starts when ready) for the site and the observer; the
    observer's nominal delay is the delay injected on the link towards it; the sites
    publish their states at every step (:mod:`fcev_bringup.link_replay` reads the inputs
    they used from them); the recorder writes :data:`LOCAL_TOPICS` and the command and
    measurement topics of the site's rigs. A rig node runs on the wall clock, paced, from
    when it is ready (no common start: its samples are stamped on its own clock); the site
    consumes it (``<component>.source: rig``, ``RigConfig.site_parameters``).
    ``site_overrides`` are set on the site node last (e.g. ``link.timeout_s``).
    """
    if site not in SITES:
        raise ParameterError('site', site, '-', 'site1 or site2')
    graph = node_parameters(experiment, run, mode='paced', bag_path=Path(bag_path))
    delays = dict(run.delay_s if delay_s is None else delay_s)
    start = {'use_sim_time': False, 'lockstep': False, 'start_time_s': float(start_time_s)}
    node = {**graph[site], **start}
    if 'state_period_s' in node:  # every step's states: link_replay reads the inputs used
        node['state_period_s'] = 0.0
    node.update(site_overrides or {})
    observer = {**graph[f'observer_{site}'], **start}
    observer['compensator.delay_s'] = float(delays[received_by(site).name])
    if 'model.params_file' in observer:
        observer['model.params_file'] = str(
            Path(bag_path).parent / f'.{run.id}_{_OTHER[site]}.yaml'
        )
    recorder = {
        'use_sim_time': False,
        'lockstep': False,
        'bag_path': str(bag_path),
        'topics': list(LOCAL_TOPICS[site]),
    }
    rigs = {}
    for rig in experiment.rigs:
        component = COMPONENTS[rig.component]
        if component.site != site:
            continue
        name = rig_node_name(rig.component)
        rigs[name] = {**graph[name], 'use_sim_time': False, 'lockstep': False}
        for topic in (component.command_topic, component.state_topic):
            if topic not in recorder['topics']:
                recorder['topics'].append(topic)
    return {site: node, f'observer_{site}': observer, f'recorder_{site}': recorder, **rigs}


@dataclass
class TwoHostRun:
    """Outcome of :func:`run_two_hosts`.

    Attributes
    ----------
    run_id : str
        Run identifier.
    bag : Path
        Merged bag in the standard layout.
    site_bags : dict
        ``{site: bag}`` as recorded on each host.
    delay_s : dict
        Injected one-way delay per direction [s].
    start_time_s : float
        Common start of both sites, step 0 (UNIX time) [s].
    complete : bool
        Site 1's recorder holds the ``duration_s / step`` steps.
    link_stats : dict
        Delay-line statistics (frames, bytes, lateness, frames lost to a cut per
        direction).
    cut_times_s : tuple of float
        When the link was cut and restored (UNIX time) [s].
    estop_calls : tuple of str
        Output line of each e-stop call (``fcev estop``), in the order given.
    """

    run_id: str
    bag: Path
    site_bags: dict[str, Path]
    delay_s: dict[str, float]
    start_time_s: float
    complete: bool
    link_stats: dict[str, Any] = field(default_factory=dict)
    cut_times_s: tuple[float, ...] = ()
    estop_calls: tuple[str, ...] = ()


def _write_params(path: Path, node: str, values: Mapping[str, Any]) -> None:
    path.write_text(yaml.safe_dump({f'/{node}': {'ros__parameters': dict(values)}}, sort_keys=True))


def run_two_hosts(
    experiment: Any,
    run: Any,
    out_dir: str | os.PathLike[str],
    delay_s: float | Mapping[str, float] | None = None,
    duration_s: float | None = None,
    *,
    settle_s: float | None = None,
    start_lead_s: float = 20.0,
    link_cut: tuple[float, float] | None = None,
    estop: Sequence[tuple[float, str, str]] = (),
    site_overrides: Mapping[str, Mapping[str, Any]] | None = None,
    prefix: str | None = None,
    env: Mapping[str, str] | None = None,
    secure: Path | None = None,
    outsider: Sequence[str] | None = None,
    capture: bool = False,
    compose: bool = True,
) -> TwoHostRun:
    """Run ``run`` with each site on its own emulated host, the link delaying the packets.

    Parameters
    ----------
    experiment, run
        The experiment and one of its runs (:mod:`fcev_bringup.experiment`); the run's
        compensator is used, its link model is not (the delay line is the link).
    out_dir : path
        Results directory: ``bags/<id>/`` (merged), ``hosts/<id>_<site>/`` (per host),
        ``hosts/<id>_work/`` (profiles, parameters, logs).
    delay_s : float or mapping, optional
        Injected one-way delay [s], one value for both directions or per direction
        (default: the run's nominal delays).
    duration_s : float, optional
        Simulated (= wall) time to run from the common start [s] (default: the cycle
        segment's length), then ``settle_s`` more.
    settle_s : float, optional
        Extra time after ``duration_s`` so that the last samples cross the link [s]
        (default: the larger delay + 1 s).
    start_lead_s : float
        The common start is this long after the nodes are launched [s]: discovery
        across the link must be complete by then (both recorders see all their topics),
        otherwise the run stops with :class:`TwoHostError`.
    link_cut : (float, float), optional
        ``(at_s, length_s)``: cut the link ``at_s`` after the start for ``length_s`` [s].
    estop : sequence of (float, str, str)
        ``(at_s, site, action)``: ``fcev estop ACTION --site SITE`` at ``at_s`` after the
        start [s], run on that site's host (started with the nodes, it finds the service
        first and calls at the given instant); ``action`` ``engage`` or ``reset``.
    site_overrides : mapping, optional
        ``{"site1": {...}, "site2": {...}}``: parameters set on the site nodes last.
    prefix : str, optional
        Namespace and device name prefix (:class:`TwoHosts`).
    env : mapping, optional
        Base environment of the node processes (default: this process's).
    secure : Path, optional
        Key directory of both sites: run over the secured link (:class:`TwoHosts`
        ``secure``, ``docs/two_sites.md``).
    outsider : sequence of str, optional
        With ``secure``: a command run in a third namespace on the link from the start of
        the nodes to the end (``<work>/outsider.log``; ``SecuredHosts.start_outsider``).
    capture : bool
        With ``secure``: capture the frames at the delay line and the packets on site 1's
        tunnel interface (``<work>/capture_link.bin``, ``capture_tunnel.bin``).
    compose : bool
        Run each host's site and observer in one container process (``site<i>``, as
        ``fcev_bringup container``); False gives each its own process. The recorder and
        the rigs keep their own processes either way.

    Returns
    -------
    TwoHostRun
        Bag paths, start and cut times, link statistics.
    """
    if delay_s is None:
        delays = dict(run.delay_s)
    elif isinstance(delay_s, Mapping):
        delays = {d: float(delay_s[d]) for d in DIRECTION_NAMES}
    else:
        delays = {d: float(delay_s) for d in DIRECTION_NAMES}
    n_steps = reference_speed(experiment).size - 1
    if duration_s is None:
        duration_s = n_steps * experiment.step_s
    if not 1.0 <= float(duration_s) <= 86400.0:
        raise ParameterError('duration_s', duration_s, 's', 'a number in [1, 86400]')
    if not 2.0 <= float(start_lead_s) <= 600.0:
        raise ParameterError('start_lead_s', start_lead_s, 's', 'a number in [2, 600]')
    if link_cut is not None:
        at_s, length_s = (float(v) for v in link_cut)
        if not (0.0 < at_s and 0.0 < length_s and at_s + length_s < float(duration_s)):
            raise ParameterError(
                'link_cut', link_cut, 's', f'(at, length) > 0 with at + length < {duration_s}'
            )
    for at_s, site, action in estop:
        if (
            site not in SITES
            or action not in ESTOP_SERVICES
            or not 0.0 < float(at_s) < float(duration_s)
        ):
            raise ParameterError(
                'estop',
                (at_s, site, action),
                's',
                f'(at in (0, {duration_s}), site1|site2, engage|reset)',
            )
    if secure is None and (outsider is not None or capture):
        raise ParameterError('outsider/capture', (outsider, capture), '-', 'used with secure')
    settle = max(delays.values()) + 1.0 if settle_s is None else float(settle_s)
    out = Path(out_dir)
    hosts_dir = out / 'hosts'
    work = hosts_dir / f'{run.id}_work'
    site_bags = {site: hosts_dir / f'{run.id}_{site}' for site in SITES}
    merged = out / 'bags' / run.id
    for path in (*site_bags.values(), merged):
        if path.exists():
            raise TwoHostError(f'{path} exists already: choose another out_dir')
    work.mkdir(parents=True, exist_ok=True)
    merged.parent.mkdir(parents=True, exist_ok=True)
    if run.compensator.kind in MODEL_COPY_KINDS:
        for other in SITES:
            params = load_site(other, getattr(experiment, other), experiment.cycle)
            _write_params(hosts_dir / f'.{run.id}_{other}.yaml', other, params.to_flat())
    base = dict(os.environ if env is None else env)
    overrides = dict(site_overrides or {})
    cut_times: list[float] = []
    with TwoHosts(
        work, delays, prefix=prefix, secure=secure, outsider=outsider is not None
    ) as hosts:
        if capture:
            hosts.secured.start_captures()
        if outsider is not None:
            hosts.secured.start_outsider('outsider', outsider, base)
        # The nodes share the wall clock of this machine (two hosts: NTP/PTP-synchronised).
        start_s = math.ceil(time.time() + float(start_lead_s))

        def launch(
            site: str,
            process: str,
            nodes: Mapping[str, tuple[str, str]],
            remaps: Sequence[str],
        ) -> None:
            """One process named ``process`` on ``site``'s host running ``nodes`` (node
            name -> package, executable), several through the container."""
            files = []
            for node in nodes:
                files += ['--params-file', str(work / f'{node}.yaml')]
                _write_params(work / f'{node}.yaml', node, params[site][node])
            if len(nodes) == 1:
                ((node, (package, exe)),) = nodes.items()
                head = [executable(package, exe), '--ros-args', '-r', f'__node:={node}']
            else:
                specs = [f'{node}={package}/{exe}' for node, (package, exe) in nodes.items()]
                head = [executable('fcev_bringup', 'container'), *specs, '--ros-args']
            cmd = [*head, *files]
            for remap in remaps:
                cmd += ['-r', remap]
            hosts.start(site, process, cmd, hosts.environment(site, base))

        params = {
            site: site_parameters(
                experiment, run, site, site_bags[site], delays, start_s, overrides.get(site)
            )
            for site in SITES
        }
        for site in SITES:
            remote = (
                f'{relative(site_topics(site).incoming)}:='
                f'{relative(site_topics(_OTHER[site]).out)}',
            )
            launch(site, f'recorder_{site}', {f'recorder_{site}': NODES['recorder']}, ())
            for node, package_exe in rig_nodes(experiment.rigs).items():
                if node in params[site]:  # the bench at its own lab, before the site
                    launch(site, node, {node: package_exe}, ())
            stepping = {f'observer_{site}': NODES[f'observer_{site}'], site: NODES[site]}
            if compose:
                launch(site, site, stepping, remote)
            else:
                for node, package_exe in stepping.items():
                    launch(site, node, {node: package_exe}, remote)
        calls = []
        for i, (at_s, site, action) in enumerate(estop):
            calls.append(work / f'estop_{i}_{action}_{site}.log')
            hosts.start(
                site,
                calls[-1].stem,
                [
                    executable('fcev_bringup', 'fcev'),
                    'estop',
                    action,
                    '--site',
                    site,
                    '--at',
                    repr(start_s + float(at_s)),
                    '--timeout',
                    repr(start_lead_s + float(at_s) + 30.0),
                ],
                hosts.environment(site, base),
                check=False,
            )
        _wait_for_recorders(hosts, work, start_s - time.time() - 0.5)
        end_s = start_s + float(duration_s) + settle
        events = []
        if link_cut is not None:
            events = [
                (start_s + link_cut[0], hosts.cut_link),
                (start_s + link_cut[0] + link_cut[1], hosts.restore_link),
            ]
        while time.time() < end_s:
            hosts.check_running()
            if events and time.time() >= events[0][0] - 0.2:
                time.sleep(max(0.0, events[0][0] - time.time()))
                _, action = events.pop(0)
                action()
                cut_times.append(time.time())
                continue
            time.sleep(0.2 if not events else max(0.0, min(0.2, events[0][0] - 0.2 - time.time())))
        hosts.stop_processes()
    for site, bag in site_bags.items():
        if not (bag / 'metadata.yaml').is_file():
            raise TwoHostError(
                f'the recorder of {site} left no bag at {bag}: see {work}/recorder_{site}.log'
            )
    target = min(round(float(duration_s) / experiment.step_s), n_steps)
    complete = _recorded_count(site_bags['site1'], site_topics('site1').out) >= target
    merge_site_bags(site_bags, merged)
    return TwoHostRun(
        run.id,
        merged,
        site_bags,
        delays,
        float(start_s),
        complete,
        hosts.link_stats,
        tuple(cut_times),
        tuple(log_tail(c, 1) for c in calls),
    )


def _recorded_count(bag: Path, topic: str) -> int:
    """Messages of ``topic`` the recorder has flushed to ``bag`` so far."""
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return 0
    for item in info.get('topics_with_message_count', []):
        if item['topic_metadata']['name'] == topic:
            return int(item['message_count'])
    return 0


def _wait_for_recorders(hosts: TwoHosts, work: Path, timeout_s: float) -> None:
    """Wait until each recorder reports that it records all its topics."""
    deadline = time.monotonic() + timeout_s
    pending = set(SITES)
    while pending:
        hosts.check_running()
        for site in list(pending):
            log = work / f'recorder_{site}.log'
            if log.is_file() and 'recording' in log.read_text():
                pending.discard(site)
        if pending and time.monotonic() > deadline:
            raise TwoHostError(
                f'the recorders of {", ".join(sorted(pending))} did not see all their topics '
                f'within {timeout_s:g} s (discovery across the link failed?): see {work}'
            )
        time.sleep(0.1)


def merge_site_bags(site_bags: Mapping[str, Path], out: Path) -> Path:
    """Merge the bags of the two hosts into one bag of the standard layout.

    Each host's topics are taken from its own bag; the remote ``…/coupling/out`` as
    received on host ``site<i>`` becomes ``/site<i>/coupling/in`` (log time = arrival on
    that host, stamp = the sender's sample time). ``/diagnostics`` crosses the link
    too; each host's bag gives the merged bag only the diagnostics of its own nodes
    (status names ``site<i>: …`` and ``observer site<i>: …``), at their local log times,
    and likewise only the parameter changes of its own nodes (``/site<i>``,
    ``/observer_site<i>``).

    Parameters
    ----------
    site_bags : mapping
        ``{"site1": bag, "site2": bag}``.
    out : Path
        Bag directory to write; must not exist.

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    if out.exists():
        raise TwoHostError(f'{out} exists already: choose another directory')
    rename = {site: {site_topics(_OTHER[site]).out: site_topics(site).incoming} for site in SITES}
    messages: list[tuple[int, str, bytes]] = []
    types: dict[str, str] = {}
    for site, bag in site_bags.items():
        with AnyReader([Path(bag)], default_typestore=fcev_typestore()) as reader:
            own = (f'{site}:', f'observer {site}:')
            for conn, log_time, raw in reader.messages():
                if conn.topic == DIAGNOSTICS_TOPIC and not any(
                    status.name.startswith(own)
                    for status in reader.deserialize(raw, conn.msgtype).status
                ):
                    continue
                if conn.topic == PARAMETER_CHANGES_TOPIC and reader.deserialize(
                    raw, conn.msgtype
                ).node not in (f'/{site}', f'/observer_{site}'):
                    continue  # crosses the link too: each host gives its own nodes' changes
                topic = rename[site].get(conn.topic, conn.topic)
                types[topic] = conn.msgtype
                messages.append((log_time, topic, raw))
    messages.sort(key=lambda m: m[0])
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for topic in sorted(types):
            msgdef, rihs01 = message_definition(types[topic])
            conns[topic] = writer.add_connection(topic, types[topic], msgdef=msgdef, rihs01=rihs01)
        for log_time, topic, raw in messages:
            writer.write(conns[topic], log_time, raw)
    return out

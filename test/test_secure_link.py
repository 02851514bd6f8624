# SPDX-License-Identifier: Apache-2.0
"""Site 1 and site 2 on two emulated hosts joined by the secured link of ``docs/two_sites.md``.

The harness of ``test_two_hosts`` (network namespaces, the user-space delay line between
two TAP devices) with ``secure=<key directory>``: a ``wireguard-go`` tunnel per namespace
whose UDP crosses the delay line (the delay stays beneath the tunnel), the sites'
nftables firewall (drop policy), each site's Fast DDS profile bound to its tunnel address
alone with static peers on the tunnel addresses and no multicast, and every node started
through the fail-closed gate. The tests check that

* the FCEV graph drives 60 s of WLTC across the secured link with 250 ms one way as it
  does across the plain link (``test_two_hosts``): every coupling sample in order, the
  measured delays 250 ms plus a few ms, observers stable without gaps, energies as those
  of the offline engine on the measured link replayed (:mod:`fcev_bringup.link_replay`);
* an outsider — a third namespace on a bridge at site 2's end of the delay line, running
  DDS, knowing both sites' outer and tunnel addresses and routing the tunnel addresses
  to their hosts, but holding no site key — gets no sample into either site and
  receives none of theirs, while its own DDS works (it receives its own samples);
* the frames captured at the delay line carry none of the coupling values the sites
  sent (the little-endian float64 bytes of every torque demand, source power, vehicle
  speed and power request in the bag), while the packets captured on site 1's tunnel
  interface — the plaintext inside the tunnel — do (so the search finds them where they
  are in the clear);
* a broken configuration fails closed: a missing site key stops the setup before any
  tunnel exists, and with the tunnel absent, down or without its address, or a DDS
  profile bound to the outer address, or ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
  the site node is refused (exit code 2, the reason named) instead of starting.

Needs root (namespaces, TAP devices), ``wireguard-go``, ``wg`` and ``nft``
(``tools/setup_system.sh`` installs them); skipped otherwise, naming what is missing.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_bringup.netns import TwoHosts, preflight

pytestmark = pytest.mark.realtime(85)


def _missing() -> str | None:
    reason = preflight()
    if reason is not None:
        return reason
    for program in ('wireguard-go', 'wg', 'nft'):
        if shutil.which(program) is None:
            return f'{program} is not installed (tools/setup_system.sh installs it as root)'
    return None


_REASON = _missing()
if _REASON is not None:
    pytest.skip(f'secured two-host harness unavailable: {_REASON}', allow_module_level=True)

NS = 1_000_000_000
DT = 0.01
DT_NS = 10_000_000
DELAY_S = 0.25
DELAYS = {'site1_to_site2': DELAY_S, 'site2_to_site1': DELAY_S}
#: WLTC medium phase from 589 s, 60 s: the car pulls away at about 590 s.
CYCLE = {'name': 'wltc_class3b', 'start_s': 589.0, 'end_s': 649.0}
SEGMENT_S = 60.0
#: Median extra delay of the nodes over the injected one (as test_two_hosts) [s].
EXTRA_MEDIAN_NODES_S = 0.025
#: Relative tolerance of each total against the engine on the replayed link [-]. The
#: hydrogen and the fuel-cell energy of 60 s hang on the ECU's switch to P_min while the
#: estimated power request is negative: with the 1 kW/s ramp, a sign flip a step earlier
#: or later moves the fuel-cell power by 0.3-0.8 kW for seconds, three times in this
#: segment, which no delay trace reproduces exactly (the 300 s of test_two_hosts agree
#: within 0.3 %); the battery supplies the rest, so it differs by the same kJ. Measured
#: with the replay at load averages of 7, 16 and 15-22: H2 +2.2, -2.7, +0.1 %; fuel-cell
#: energy +2.0, -2.4, +0.05 %; battery +0.7, +0.2, +1.5 %; distance -0.01, +0.1, +0.1 %
#: (nominal delay: H2 +4.8, -5.1, -1.0 %, battery -2.7, -4.4, +3.2 %; the first is the
#: CI failure). Not met when a site takes its estimates seconds late (a busy executor;
#: 3.1 s at a load average of 13 gave battery -19 %): the failure message names that lag
#: (link_replay.estimate_lag_s).
ENERGY_RTOL = {
    'h2_consumed_g': 0.04,
    'fc_energy_kj': 0.04,
    'battery_energy_kj': 0.03,
    'distance_m': 0.01,
}
#: The outsider's forged samples count their seq from here.
MARK = 4_000_000_000
#: Time from the launch of the nodes to the common start [s]: the nodes must have started
#: and discovered each other across the tunnel by then. A node's start (imports, numba
#: kernels) took more than 20 s at a load average of 16 on 2 cores, and 2-10 s in a clean
#: clone's make test.
START_LEAD_S = 30.0
#: The same for the run with the outsider and the packet captures on the link: in a clean
#: clone's make test its recorders saw all their topics 28 s (site 1) and more than 30 s
#: (site 2) after launch, where the other two-host runs took 1.4-6 s; 90 s held in every
#: make test before.
OUTSIDER_START_LEAD_S = 90.0

OUTSIDER = '''
"""An outsider on the link: forges both sites' coupling samples and listens for theirs."""
import json, signal, sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from fcev_msgs.msg import Site1Coupling, Site2Coupling
from std_msgs.msg import Header

MARK = int(sys.argv[1])
# SIGINT (the harness's stop) raises KeyboardInterrupt instead of shutting the context down
# under the loop: a graph query in the instant after such a shutdown raised RCLError, and
# the report was never printed. The handler is set here, whatever the process inherited.
def _interrupt(signum, frame):
    raise KeyboardInterrupt
signal.signal(signal.SIGINT, _interrupt)
signal.signal(signal.SIGTERM, _interrupt)
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = Node("outsider")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
topics = {"/site1/coupling/out": Site1Coupling, "/site2/coupling/out": Site2Coupling}
pubs = {t: node.create_publisher(m, t, qos) for t, m in topics.items()}
genuine = {t: 0 for t in topics}
own = {"selftest": 0}
def on(msg, topic):
    if msg.seq < MARK:
        genuine[topic] += 1
for t, m in topics.items():
    node.create_subscription(m, t, lambda msg, t=t: on(msg, t), qos)
selftest = node.create_publisher(Header, "/outsider/selftest", qos)
node.create_subscription(
    Header, "/outsider/selftest", lambda m: own.__setitem__("selftest", own["selftest"] + 1), qos
)
seq = [MARK]
def tick():
    for t, m in topics.items():
        msg = m()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.seq = seq[0]
        msg.status = 0
        pubs[t].publish(msg)
    seq[0] += 1
    selftest.publish(Header())
node.create_timer(0.01, tick)
nodes = set()
try:
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
        nodes |= set(node.get_node_names())
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print(json.dumps({"genuine": genuine, "selftest": own["selftest"], "forged": seq[0] - MARK,
                  "nodes": sorted(nodes)}), flush=True)
'''


@pytest.fixture(scope='session')  # cheap: built by every worker that needs it
def keys(tmp_path_factory):
    """Both sites' key pairs, made by ``fcev keys``."""
    from fcev_bringup.cli import main

    directory = tmp_path_factory.mktemp('secure') / 'keys'
    for site in ('site1', 'site2'):
        assert main(['keys', '--site', site, '--out', str(directory)]) == 0
    return directory


def _experiment():
    from fcev_bringup.experiment import parse_experiment

    return parse_experiment(
        {
            'name': 'secure_link',
            'cycle': CYCLE,
            'step_s': DT,
            'recording_period_s': 0.1,
            'link': {'model': 'constant', 'delay_s': DELAY_S},
            'compensation': [{'compensator': 'none'}, {'compensator': 'sliding', 'lambda': 0.5}],
            'extra': [{'delay_s': 0.0, 'compensator': 'none'}],
        }
    )


def _run_of(experiment, delay_s: float, kind: str):
    for run in experiment.runs:
        if run.compensator.kind == kind and run.delay_s['site1_to_site2'] == delay_s:
            return run
    raise KeyError((delay_s, kind))


@pytest.fixture(scope='module')
def secure_run(tmp_path_factory, keys):
    """60 s over the secured link, 250 ms each way, sliding observers (lambda 0.5), with
    the outsider on the link and the captures running."""
    from fcev_bringup.engine import simulate
    from fcev_bringup.twohost import run_two_hosts

    experiment = _experiment()
    run = _run_of(experiment, DELAY_S, 'sliding')
    out = tmp_path_factory.mktemp('secure_run')
    script = out / 'outsider.py'
    script.write_text(OUTSIDER)
    result = run_two_hosts(
        experiment,
        run,
        out,
        DELAY_S,
        SEGMENT_S,
        secure=keys,
        outsider=[sys.executable, str(script), str(MARK)],
        capture=True,
        start_lead_s=OUTSIDER_START_LEAD_S,
    )
    work = out / 'hosts' / f'{run.id}_work'
    return experiment, result, np_.read_bag(result.bag), simulate(experiment), work


@pytest.fixture(scope='module')
def replayed(secure_run, tmp_path_factory):
    """The engine run of the same configuration on the secured run's measured link."""
    from fcev_bringup.engine import simulate
    from fcev_bringup.link_replay import replay_experiment

    experiment, result, _, _, _ = secure_run
    run = _run_of(experiment, DELAY_S, 'sliding')
    link_dir = tmp_path_factory.mktemp('secure_replayed_link')
    return simulate(replay_experiment(experiment, run, result.bag, link_dir))


# -- the tunnel beneath DDS: the link delay of tiny processes, plain and secured ----------

PROBE = """
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

role, count = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = Node("probe_" + role)
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
if role == "pub":
    pub = node.create_publisher(Header, "/probe", qos)
    def tick():
        h = Header()
        h.stamp = node.get_clock().now().to_msg()
        pub.publish(h)
    node.create_timer(0.02, tick)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
else:
    delays = []
    def on(msg):
        now = node.get_clock().now().nanoseconds
        delays.append(now - (msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec))
    node.create_subscription(Header, "/probe", on, qos)
    start = time.monotonic()
    while len(delays) < count and time.monotonic() - start < 120.0:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(delays), flush=True)
"""
PROBE_COUNT = 150
#: Median extra delay of the probes allowed over the injected one [s] (test_two_hosts: 5 ms
#: idle; the machine here ran other live graphs at a load average of 16 to 19).
EXTRA_MEDIAN_PROBE_S = 0.025
#: What the tunnel (two wireguard-go hops) may add to the probes' median delay [s].
TUNNEL_EXTRA_S = 0.010


@pytest.fixture(scope='module')
def probe_delays(tmp_path_factory, keys):
    """Delays (arrival - stamp) of 150 stamped messages from site 1 to site 2, over the
    plain link and over the secured one, one after the other."""
    work = tmp_path_factory.mktemp('probe')
    script = work / 'probe.py'
    script.write_text(PROBE)
    delays = {}
    for name, secure in (('plain', None), ('secured', keys)):
        with TwoHosts(work / name, DELAYS, secure=secure) as hosts:
            sub = hosts.start(
                'site2', 'sub', [sys.executable, str(script), 'sub', str(PROBE_COUNT)]
            )
            hosts.start('site1', 'pub', [sys.executable, str(script), 'pub', '0'])
            sub.wait(timeout=150)
        lines = (work / name / 'sub.log').read_text().strip().splitlines()
        delays[name] = np.array(json.loads(lines[-1])) / NS
    return delays


@pytest.mark.parametrize('name', ['plain', 'secured'])
def test_the_link_adds_the_configured_delay_with_and_without_the_tunnel(probe_delays, name):
    steady = probe_delays[name][PROBE_COUNT // 5 :]  # after discovery and the handshake
    print(
        f'{name}: median {np.median(steady) * 1e3:.2f} ms, min {steady.min() * 1e3:.2f} ms, '
        f'max {steady.max() * 1e3:.2f} ms'
    )
    assert probe_delays[name].size == PROBE_COUNT
    assert steady.min() >= DELAY_S - 5e-4
    assert np.median(steady) - DELAY_S < EXTRA_MEDIAN_PROBE_S


def test_the_tunnel_adds_little_to_the_link_delay(probe_delays):
    plain, secured = (np.median(probe_delays[k][PROBE_COUNT // 5 :]) for k in ('plain', 'secured'))
    print(f'the tunnel adds {(secured - plain) * 1e3:+.2f} ms to the median one-way delay')
    assert secured - plain < TUNNEL_EXTRA_S


# -- the 250 ms run over the secured link ------------------------------------------------


# Through the secured run with the outsider and the packet captures [s].
@pytest.mark.realtime(155)
@pytest.mark.parametrize(
    ('in_topic', 'out_topic'),
    [
        ('/site2/coupling/in', '/site1/coupling/out'),
        ('/site1/coupling/in', '/site2/coupling/out'),
    ],
    ids=['site1_to_site2', 'site2_to_site1'],
)
def test_coupling_samples_cross_the_secured_link_with_the_link_delay(
    secure_run, in_topic, out_topic
):
    _, result, data, _, _ = secure_run
    received = data[in_topic]
    delay_s = (
        np.array([t for t, _ in received]) - np.array([np_.stamp_ns(m) for _, m in received])
    ) / NS
    seqs = np.array([m.seq for _, m in received])
    np.testing.assert_array_equal(seqs, np.arange(seqs.size))  # every sample, in order
    assert seqs.size >= SEGMENT_S / DT
    print(
        f'{in_topic} over WireGuard: one-way delay median {np.median(delay_s) * 1e3:.2f} ms, '
        f'p99 {np.percentile(delay_s, 99) * 1e3:.1f} ms, max {delay_s.max() * 1e3:.1f} ms'
    )
    assert delay_s.min() >= DELAY_S - 5e-4
    assert 0.0 <= np.median(delay_s) - DELAY_S < EXTRA_MEDIAN_NODES_S
    assert result.link_stats['a_to_b']['dropped'] == result.link_stats['b_to_a']['dropped'] == 0


@pytest.mark.parametrize('site', ['site1', 'site2'])
def test_observers_measure_the_injected_delay_through_the_tunnel(secure_run, site):
    _, _, data, _, _ = secure_run
    status = [m for _, m in data[f'/{site}/observer/status']]
    steady = np.array([m.delay for m in status if m.samples > 0][3:])
    print(f'observer {site}: measured delay {np.median(steady) * 1e3:.2f} ms')
    assert steady.size >= SEGMENT_S / 1.0 - 20
    assert np.all(steady >= DELAY_S - 5e-4)
    assert np.median(steady) - DELAY_S < EXTRA_MEDIAN_NODES_S
    assert all(m.stable and m.gaps == 0 and m.invalid == 0 for m in status)


def test_energies_over_the_secured_link_agree_with_the_engine_on_the_replayed_link(
    secure_run, replayed
):
    from fcev_bringup.engine import run_summary
    from fcev_bringup.link_replay import estimate_lag_s

    experiment, result, data, reference, _ = secure_run
    assert result.complete
    np_.assert_running_throughout(data, ('/site1/coupling/out', '/site2/coupling/out'))
    start_ns = round(result.start_time_s * NS)
    n = round(SEGMENT_S / DT)

    def steps(topic):
        msgs = [m for _, m in data[topic]]
        k = np.round([(np_.stamp_ns(m) - start_ns) / DT_NS for m in msgs]).astype(np.int64)
        np.testing.assert_array_equal(k[: n + 1], np.arange(n + 1), err_msg=topic)
        return msgs

    fc, bp, veh = (
        steps(t) for t in ('/site1/fuel_cell/state', '/site1/battery/power', '/site2/vehicle/state')
    )
    ours = {
        'h2_consumed_g': fc[n].h2_consumed * 1e3,
        'fc_energy_kj': sum(m.power for m in fc[:n]) * DT / 1e3,
        'battery_energy_kj': sum(m.power for m in bp[:n]) * DT / 1e3,
        'distance_m': veh[n].distance,
    }
    nominal = run_summary(reference, reference.index(_run_of(experiment, DELAY_S, 'sliding').id))
    replay = run_summary(replayed, 0)
    for key, value in ours.items():
        print(
            f'{key}: secured link {value:.3f}, replayed link {replay[key]:.3f} '
            f'({(value / replay[key] - 1) * 100:+.2f} %), nominal delay {nominal[key]:.3f} '
            f'({(value / nominal[key] - 1) * 100:+.2f} %)'
        )
    lag = estimate_lag_s(result.bag, DT)
    print(f'estimates consumed late by up to {lag} s')
    for key, value in ours.items():
        assert_allclose(
            value, replay[key], rtol=ENERGY_RTOL[key], err_msg=f'{key} (estimates {lag} s late)'
        )


# -- the outsider ---------------------------------------------------------------------


def test_outsider_without_a_key_gets_no_sample_into_either_site(secure_run):
    """Its forged samples (seq from MARK) appear in neither site's bag, no site sample
    reaches it, and no site node is visible to it, while its own DDS works."""
    _, result, _, _, work = secure_run
    report = json.loads((work / 'outsider.log').read_text().strip().splitlines()[-1])
    print(f'outsider: {report}')
    assert report['forged'] > 100 * SEGMENT_S * 0.9  # it kept publishing through the run
    assert report['selftest'] > 100 * SEGMENT_S * 0.9  # and its DDS works
    assert report['genuine'] == {'/site1/coupling/out': 0, '/site2/coupling/out': 0}
    assert report['nodes'] == ['outsider']
    for site, bag in result.site_bags.items():
        data = np_.read_bag(bag)
        for topic in ('/site1/coupling/out', '/site2/coupling/out'):
            seqs = np.array([m.seq for _, m in data[topic]])
            assert seqs.size >= SEGMENT_S / DT
            assert seqs.max() < MARK, f'a forged sample reached {site} on {topic}'
            np.testing.assert_array_equal(seqs, np.arange(seqs.size), err_msg=f'{site} {topic}')


# -- no plaintext at the delay line ------------------------------------------------------


def _needles(data) -> set[bytes]:
    """Little-endian float64 bytes of every coupling value sent, none of them regular
    enough (more than two zero bytes) to occur in a packet header by chance."""
    values = set()
    for topic, fields in (
        ('/site1/coupling/out', ('torque_demand', 'source_power')),
        ('/site2/coupling/out', ('vehicle_speed', 'power_request')),
    ):
        for _, m in data[topic]:
            values.update(getattr(m, f) for f in fields)
    packed = {struct.pack('<d', v) for v in values}
    return {b for b in packed if b.count(0) <= 2}


def _frames_with(path: Path, needles: set[bytes]) -> tuple[int, int]:
    from fcev_bringup.securehosts import read_capture

    frames = hits = 0
    for frame in read_capture(path):
        frames += 1
        if any(frame[i : i + 8] in needles for i in range(len(frame) - 7)):
            hits += 1
    return frames, hits


def test_no_coupling_value_crosses_the_delay_line_in_the_clear(secure_run):
    _, _, data, _, work = secure_run
    needles = _needles(data)
    assert len(needles) > 1000
    link_frames, link_hits = _frames_with(work / 'capture_link.bin', needles)
    tunnel_frames, tunnel_hits = _frames_with(work / 'capture_tunnel.bin', needles)
    print(
        f'{len(needles)} coupling values; at the delay line {link_hits} of {link_frames} '
        f'frames carry one; inside the tunnel {tunnel_hits} of {tunnel_frames} packets'
    )
    assert link_frames > 2 * SEGMENT_S / DT  # the capture saw the coupling traffic
    assert link_hits == 0
    # the same search finds the values where they are in the clear: inside the tunnel
    assert tunnel_hits > SEGMENT_S / DT


# -- fail closed ------------------------------------------------------------------------


def test_a_missing_site_key_stops_the_setup_before_any_tunnel_exists(tmp_path, keys):
    from fcev_bringup.wireguard import WireGuardError

    broken = tmp_path / 'keys'
    shutil.copytree(keys, broken)
    (broken / 'site2.key').unlink()
    with pytest.raises(WireGuardError, match=r'site2\.key: private key file missing'):
        with TwoHosts(tmp_path / 'hosts', DELAYS, prefix='fcevkey', secure=broken):
            pytest.fail('the secured hosts came up without site 2 key')
    listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert 'fcevkey' not in listed
    assert not list(Path('/var/run/wireguard').glob('fcevkey*'))
    assert not (tmp_path / 'hosts' / 'wireguard_site1.log').exists()  # no tunnel was started


def _break_tunnel_absent(hosts, env):
    hosts.secured.stop_tunnel('site1')
    return env


def _break_tunnel_down(hosts, env):
    link = hosts.secured.links['site1']
    subprocess.run(
        ['ip', '-n', hosts.hosts['site1'].netns, 'link', 'set', link.interface, 'down'], check=True
    )
    return env


def _break_address_missing(hosts, env):
    link = hosts.secured.links['site1']
    subprocess.run(
        ['ip', '-n', hosts.hosts['site1'].netns, 'addr', 'flush', 'dev', link.interface],
        check=True,
    )
    return env


def _break_profile_on_the_outer_address(hosts, env):
    from fcev_bringup.dds import PROFILE_VARIABLES, fastdds_profile

    profile = hosts.work_dir / 'fastdds_outer.xml'
    profile.write_text(fastdds_profile(hosts.hosts['site1'].address, hosts.hosts['site2'].address))
    return {**env, **{name: str(profile) for name in PROFILE_VARIABLES}}


def _break_localhost_discovery(hosts, env):
    return {**env, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


@pytest.mark.parametrize(
    ('breaker', 'message'),
    [
        (_break_tunnel_absent, 'is absent: refusing to start DDS in the clear'),
        (_break_tunnel_down, 'is down: refusing to start DDS'),
        (_break_address_missing, r'does not carry 10\.251\.0\.1'),
        (_break_profile_on_the_outer_address, r'the profile allows 10\.250\.0\.1'),
        (_break_localhost_discovery, 'must be SYSTEM_DEFAULT'),
    ],
    ids=['tunnel_absent', 'tunnel_down', 'address_missing', 'profile_outer', 'localhost'],
)
def test_a_broken_configuration_keeps_the_site_from_starting(tmp_path, keys, breaker, message):
    site1 = shutil.which('site1')
    assert site1 is not None, 'the site1 executable is not on PATH (run through tools/run)'
    with TwoHosts(tmp_path / 'hosts', DELAYS, secure=keys) as hosts:
        env = breaker(hosts, hosts.environment('site1'))
        proc = hosts.start(
            'site1', 'site1', [site1, '--ros-args', '-r', '__node:=site1'], env, check=False
        )
        code = proc.wait(timeout=60)
    log = (tmp_path / 'hosts' / 'site1.log').read_text()
    print(log.strip())
    assert code == 2
    assert re.search(message, log)


def test_an_intact_secured_link_lets_the_command_start(tmp_path, keys):
    """The positive control of the refusals above: the same gate, nothing broken."""
    marker = tmp_path / 'started'
    with TwoHosts(tmp_path / 'hosts', DELAYS, secure=keys) as hosts:
        proc = hosts.start(
            'site1',
            'marker',
            [sys.executable, '-c', f'import pathlib; pathlib.Path({str(marker)!r}).touch()'],
            check=False,
        )
        code = proc.wait(timeout=60)
    assert code == 0, (tmp_path / 'hosts' / 'marker.log').read_text()
    assert marker.exists()


# -- a 2 s cut of the secured link -------------------------------------------------------

CUT_END_S = 639.0  # 50 s segment; the car drives at 47 km/h when the link is cut
CUT_AT_S, CUT_LENGTH_S = 30.0, 2.0
TIMEOUT_S, RESUME_S = 0.5, 0.5
#: Longest time from the link's return to the sites' "link up" [s] (as test_two_hosts).
RECOVERY_MAX_S = 4.0
ERROR = 2


@pytest.fixture(scope='module')
def secure_cut_run(tmp_path_factory, keys):
    from fcev_bringup.experiment import parse_experiment
    from fcev_bringup.twohost import run_two_hosts

    experiment = parse_experiment(
        {
            'name': 'secure_cut',
            'cycle': {**CYCLE, 'end_s': CUT_END_S},
            'step_s': DT,
            'recording_period_s': 0.1,
            'link': {'model': 'constant', 'delay_s': DELAY_S},
            'compensation': [{'compensator': 'sliding', 'lambda': 0.5}],
        }
    )
    run = _run_of(experiment, DELAY_S, 'sliding')
    result = run_two_hosts(
        experiment,
        run,
        tmp_path_factory.mktemp('secure_cut'),
        DELAY_S,
        CUT_END_S - CYCLE['start_s'],
        link_cut=(CUT_AT_S, CUT_LENGTH_S),
        secure=keys,
        start_lead_s=START_LEAD_S,
    )
    return result, np_.read_bag(result.bag)


def _value(status, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


@pytest.mark.parametrize('site', ['site1', 'site2'])
def test_a_cut_of_the_secured_link_is_detected_and_recovered_as_on_the_plain_link(
    secure_cut_run, site
):
    result, data = secure_cut_run
    cut_s, restore_s = result.cut_times_s
    diags = [
        (np_.stamp_ns(msg), s)
        for _, msg in data['/diagnostics']
        for s in msg.status
        if s.name == f'{site}: link'
    ]
    errors = [(t, s) for t, s in diags if s.level == ERROR]
    assert errors, f'{site} never reported the link down'
    silent_since = float(_value(errors[0][1], 'silent_since_s'))
    down_since = float(_value(errors[0][1], 'down_since_s'))
    ok_after = [(t, s) for t, s in diags if t > errors[-1][0] and s.level != ERROR]
    assert ok_after, f'{site} did not report the link up again'
    back_s = ok_after[0][0] / NS
    print(
        f'{site} over WireGuard: down {down_since - silent_since:.3f} s after the last sample, '
        f'up again {back_s - restore_s:.3f} s after the link returned'
    )
    assert -DT - 0.003 <= silent_since - cut_s - DELAY_S <= 0.03
    # The check of step k runs at t_k plus the step's lateness and records t_k: the
    # recorded silence falls short of the timeout by that lateness (up to 7.4 ms seen
    # with two test workers on 2 cores), never by a whole step.
    assert TIMEOUT_S - DT < down_since - silent_since <= TIMEOUT_S + DT + 1e-6
    assert int(_value(errors[-1][1], 'outages')) == 1
    assert DELAY_S + RESUME_S - 0.02 <= back_s - restore_s <= RECOVERY_MAX_S
    # every coupling sample arrives, the ones sent during the cut after it (retransmitted)
    n = round((CUT_END_S - CYCLE['start_s']) / DT)
    seqs = np.array([m.seq for _, m in data[f'/{site}/coupling/in']])
    np.testing.assert_array_equal(seqs, np.arange(seqs.size))
    assert seqs.size >= n

# SPDX-License-Identifier: Apache-2.0
"""A disk that fills up during a live graph run (``fcev run``, paced mode).

The graph (:func:`fcev_bringup.graph.run_graph`: site1, site2, delay_relay, two observers,
clock and recorder, one process each) runs WLTC class 3b from 599 s, where the car drives
off, at real time with a 100 ms link. Its bag is written onto a tmpfs of its own with a
little more free space than the recorder's default ``min_free_mb`` (200 MB). Once the car
drives, the test writes a file that takes the free space below the threshold. The facts
checked (docs/design.md, "Results that survive faults", "E-stop"):

* the recorder logs the free space and exits with code 3 after its next flush
  (``flush_period_s``, 1 s) and the e-stop acknowledgements; the run then stops with
  "node recorder stopped early (exit 3)", every node ending after the recorder;
* the bag on the full disk opens with rosbags, its ``metadata.yaml`` counts what its
  files hold (closed cleanly), and it holds every sample of the recording grid, in
  order, with the values the sites sent, up to within a bound of the moment the disk
  filled, and no e-stop sample (the bag is closed before the e-stop is sent);
* both sites latch the e-stop before the run stops them: their coupling samples, read
  by a probe subscriber outside the graph, say ``STATUS_ESTOP`` from one step on, to
  the end; in it site 1 ramps its torque demand linearly to zero over
  ``safe_state.ramp_s`` and site 2 brakes at ``safe_state.deceleration_mps2`` (plus road
  loads) to a stop (docs/design.md, "Link health and safe state").

Times are measured from the fill: the probe's arrival of the first e-stop sample, the
recorder's ERROR line, each node process's exit (polled in ``/proc``); ``-s`` prints them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest
import yaml

from fcev_bringup.experiment import parse_experiment
from fcev_bringup.graph import NODES, GraphError, run_graph
from fcev_bringup.recorder_node import EXIT_DISK_FULL
from fcev_common.contract import COUPLING_STATUS, site_topics
from fcev_site1.site1_node import PARAMETERS as P1
from fcev_site2.site2_node import PARAMETERS as P2

pytestmark = pytest.mark.realtime(14)

NS = np_.NS
#: Wall-time limit of the run, start included (tens of seconds on a loaded machine) [s].
RUN_TIMEOUT_S = 2 * np_.START_S
#: The recorder's default min_free_mb, which run_graph keeps [bytes].
MIN_FREE = 200_000_000
#: Size of the tmpfs the bag is written to: 8 MB above the threshold [bytes].
DISK = MIN_FREE + 8_000_000
#: File written once the car drives: the free space falls 4 MB below the threshold [bytes].
FILLER = 12_000_000
#: Speed at which the test fills the disk: the car is driving [m/s].
DRIVING_MPS = 2.0
#: Step of the sites and the recording period of the experiment [s].
STEP_S = 0.01
RECORDING_PERIOD_S = 0.1
RECORDING_PERIOD_NS = round(RECORDING_PERIOD_S * NS)
#: Sample numbers from one point of the recording grid to the next.
GRID_STEPS = round(RECORDING_PERIOD_S / STEP_S)
#: Fill to the recorder's exit: its next flush (once a second), up to 2 s per e-stop topic
#: waiting for the sites' acknowledgements, its shutdown; the rest is the margin of a
#: machine at a load of 10-18 on 2 cores [s].
EXIT_BOUND_S = 12.0
#: After the recorder exits, run_graph stops the other nodes: SIGINT, wait [s].
STOP_BOUND_S = 10.0
#: The sites stay in their e-stop at least this long before the run stops them: the
#: recorder waits for the e-stop acknowledgements, then run_graph sees it gone [s].
MIN_SPAN_S = 0.5
#: Braking rate below the safe-state deceleration allowed for the integration [m/s^2].
DECEL_TOL_MPS2 = 0.01
#: Road loads (rolling resistance, drag) add to the braking at a few m/s [m/s^2].
ROAD_LOAD_MPS2 = 0.5
#: A site latches the e-stop at its next step after the sample arrives [s].
ESTOP_BOUND_S = 6.0
#: The bag's last stamp lies within this much simulated time after the fill [s] (the
#: flush after the fill writes what arrived; the site may run behind its clock) ...
LAST_STAMP_BOUND_S = 3.0
#: ... and at most this much before the newest sample the probe had at the fill: one
#: recording period, and the recorder's executor running behind the probe's under load [s].
EARLY_STAMP_BOUND_S = 0.5
ESTOP = COUPLING_STATUS.index('estop')
RUNNING = COUPLING_STATUS.index('running')
VALUES = {'site1': ('torque_demand', 'source_power'), 'site2': ('vehicle_speed', 'power_request')}
OUT = {site: site_topics(site).out for site in ('site1', 'site2')}
PROBED = (
    f'{OUT["site1"]}:fcev_msgs/msg/Site1Coupling',
    f'{OUT["site2"]}:fcev_msgs/msg/Site2Coupling',
)


def _experiment():
    return parse_experiment(
        {
            'name': 'full_disk',
            'cycle': {'name': 'wltc_class3b', 'start_s': 599.0, 'end_s': 660.0},
            'step_s': STEP_S,
            'recording_period_s': RECORDING_PERIOD_S,
            'link': {'delay_s': [0.1]},
            'compensation': [{'compensator': 'none'}],
        }
    )


def default(parameters, name: str):
    """Default of parameter ``name`` of a node's ``parameters``."""
    [param] = [p for p in parameters if p.name == name]
    return param.default


def _samples(out: Path, site: str) -> list[dict]:
    """The probe's samples of ``site``'s coupling output, with their arrival [ns]."""
    return [
        {**m['msg'], 'arrival_ns': m['arrival_ns']}
        for m in np_.read_lines(out)
        if m['topic'] == OUT[site]
    ]


def _node_pids(params_dir: Path) -> dict[str, int]:
    """Process ids of the graph's nodes (node name -> pid), found by their parameter file."""
    pids = {}
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            args = (proc / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        for arg in args:
            path = Path(arg.decode(errors='replace'))
            if path.parent == params_dir and path.suffix == '.yaml':
                pids[path.stem] = int(proc.name)
    return pids


def _running(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, exited but not yet waited for, does not)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def _exit_times(pids: dict[str, int], thread, timeout_s: float) -> dict[str, float]:
    """When each process exited (``time.monotonic``), polled every 10 ms while ``thread``
    (the run) is alive, for at most ``timeout_s``."""
    exited: dict[str, float] = {}
    deadline = time.monotonic() + timeout_s
    while len(exited) < len(pids) and time.monotonic() < deadline:
        for node, pid in pids.items():
            if node not in exited and not _running(pid):
                exited[node] = time.monotonic()
        if not thread.is_alive():
            break
        time.sleep(0.01)
    return exited


@pytest.fixture(scope='module')
def full_disk(tmp_path_factory, ros_env_factory):
    """The run: its outcome, the times of the fill and the stop, the probe's samples."""
    if os.geteuid() != 0:
        pytest.skip('mounting a small tmpfs needs root')
    tmp = tmp_path_factory.mktemp('full_disk')
    disk = tmp / 'disk'
    disk.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={DISK}', 'tmpfs', str(disk)])
    if mounted.returncode != 0:
        pytest.skip('cannot mount a tmpfs here')
    experiment = _experiment()
    [run] = [r for r in experiment.runs if r.id != 'reference']
    env = ros_env_factory(tmp / 'ros_log')
    bag = disk / 'bag'
    outcome: dict = {}

    def graph() -> None:
        try:
            outcome['result'] = run_graph(
                experiment, run, bag, mode='paced', env=env, timeout_s=RUN_TIMEOUT_S
            )
        except GraphError as err:
            outcome['error'] = err
        finally:
            outcome['stopped'] = time.monotonic()

    probe_out = tmp / 'probe.jsonl'
    thread = threading.Thread(target=graph, daemon=True)
    try:
        with np_.Processes(env, tmp / 'logs') as procs:
            thread.start()
            ready = tmp / 'probe.ready'
            procs.script(
                'probe', np_.PROBE, '--out', str(probe_out), '--ready', str(ready), *PROBED
            )
            procs.wait_until(
                'the car driving',
                lambda: (
                    'stopped' in outcome
                    or ready.exists()
                    and any(s['vehicle_speed'] > DRIVING_MPS for s in _samples(probe_out, 'site2'))
                ),
                timeout_s=RUN_TIMEOUT_S,
            )
            assert 'stopped' not in outcome, f'the run stopped before the fill: {outcome}'
            nodes = _node_pids(disk / f'.{run.id}_params')
            assert {'recorder', 'site1', 'site2'} <= set(nodes), nodes
            free_before = shutil.disk_usage(disk).free
            # the times are taken as the write begins: the threshold is crossed during it
            filled, filled_ns = time.monotonic(), time.time_ns()
            (disk / 'filler').write_bytes(bytes(FILLER))
            free_after = shutil.disk_usage(disk).free
            assert free_after < MIN_FREE < free_before, (free_before, free_after)
            exited = _exit_times(nodes, thread, timeout_s=60.0)
            thread.join(timeout=10.0)
            assert not thread.is_alive(), 'the run did not stop within 60 s of the fill'
            time.sleep(0.5)
            procs.stop('probe')
        params = {node: (disk / f'.{run.id}_params' / f'{node}.yaml').read_text() for node in NODES}
        logs = {p.stem: p.read_text() for p in (disk / f'.{run.id}_params').glob('*.log')}
        yield {
            'outcome': outcome,
            'filled': filled,
            'filled_ns': filled_ns,
            'exited': {node: t - filled for node, t in exited.items()},
            'bag': bag,
            'params': params,
            'logs': logs,
            'samples': {site: _samples(probe_out, site) for site in OUT},
        }
    finally:
        if thread.is_alive():
            thread.join(timeout=RUN_TIMEOUT_S + 30.0)  # run_graph stops at its timeout
        subprocess.run(['umount', '-l', str(disk)], check=False)


def test_a_full_disk_during_a_graph_run_stops_the_recorder_with_code_3_and_then_the_run(
    full_disk,
):
    err = full_disk['outcome'].get('error')
    assert err is not None, f'the run went on: {full_disk["outcome"]}'
    assert f'node recorder stopped early (exit {EXIT_DISK_FULL})' in str(err), str(err)
    log = full_disk['logs']['recorder']
    assert 'below min_free_mb = 200' in log and 'e-stop sent on' in log, log
    [error] = [line for line in log.splitlines() if line.startswith('[ERROR]')]
    logged_s = (float(error.split('] [')[1]) * NS - full_disk['filled_ns']) / NS
    exited = dict(full_disk['exited'])
    recorder_s = exited.pop('recorder')
    print(
        f'fill -> recorder ERROR (after the e-stop acknowledgements) {logged_s:.2f} s, '
        f'-> recorder exit {recorder_s:.2f} s, -> last node exit {max(exited.values()):.2f} s'
    )
    assert 0.0 < logged_s < recorder_s < EXIT_BOUND_S
    assert set(exited) == set(NODES) - {'recorder'}, exited
    assert recorder_s < min(exited.values()) < max(exited.values()) < recorder_s + STOP_BOUND_S


def test_a_full_disk_during_a_graph_run_leaves_a_bag_with_every_sample_up_to_the_stop(full_disk):
    """Closed cleanly (the metadata counts what the files hold), the recording grid without
    a gap up to the fill, the values the sites sent, no e-stop sample yet."""
    bag = full_disk['bag']
    data = np_.read_bag(bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {
        t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']
    }
    assert set(data) <= set(counts)
    assert counts == {topic: len(data.get(topic, ())) for topic in counts}
    at_fill = max(
        s['header']['stamp']
        for s in full_disk['samples']['site2']
        if s['arrival_ns'] <= full_disk['filled_ns']
    )
    for site, topic in OUT.items():
        items = data[topic]
        log_ns = np.array([t for t, _ in items])
        stamps = np.array([np_.stamp_ns(m) for _, m in items])
        assert np.all(np.diff(log_ns) >= 0), f'{topic}: log times out of order'
        np.testing.assert_array_equal(
            np.diff(stamps), RECORDING_PERIOD_NS, err_msg=f'{topic}: a gap in the grid'
        )
        np.testing.assert_array_equal(np.diff([m.seq for _, m in items]), GRID_STEPS)
        assert all(m.status == RUNNING for _, m in items), f'{topic}: an e-stop sample'
        sent = {s['header']['stamp']: s for s in full_disk['samples'][site]}
        common = [m for _, m in items if np_.stamp_ns(m) in sent]
        assert len(common) > 10, f'{topic}: the probe saw {len(common)} samples of the bag'
        for m in common:
            probed = sent[np_.stamp_ns(m)]
            assert (m.seq, *(getattr(m, f) for f in VALUES[site])) == (
                probed['seq'],
                *(probed[f] for f in VALUES[site]),
            )
        late_s = (stamps[-1] - at_fill) / NS
        print(f'{topic}: {stamps.size} samples, the last stamped {late_s:+.2f} s after the fill')
        assert -EARLY_STAMP_BOUND_S < late_s < LAST_STAMP_BOUND_S


def _params(full_disk, node: str, name: str, default):
    """Parameter ``name`` that run_graph gave ``node`` (the node's default if none)."""
    values = yaml.safe_load(full_disk['params'][node])
    [node_values] = values.values()
    return node_values['ros__parameters'].get(name, default)


@pytest.mark.parametrize('site', list(OUT))
def test_a_full_disk_during_a_graph_run_latches_the_e_stop_of_both_sites_before_the_run_stops(
    full_disk, site
):
    samples = full_disk['samples'][site]
    seq = np.array([s['seq'] for s in samples])
    np.testing.assert_array_equal(np.diff(seq), 1, err_msg=f'{site}: the probe missed samples')
    status = np.array([s['status'] for s in samples])
    assert np.any(status == ESTOP), f'{site}: no e-stop sample'
    first = int(np.argmax(status == ESTOP))
    assert first > 0 and np.all(status[:first] == RUNNING), f'{site}: not running before'
    assert np.all(status[first:] == ESTOP), f'{site}: the e-stop did not stay latched'
    estop_s = (samples[first]['arrival_ns'] - full_disk['filled_ns']) / NS
    span_s = (samples[-1]['header']['stamp'] - samples[first]['header']['stamp']) / NS
    print(f'{site}: e-stop sample {estop_s:.2f} s after the fill, then {span_s:.2f} s in it')
    assert 0.0 < estop_s < min(ESTOP_BOUND_S, full_disk['exited']['recorder'])
    assert span_s > MIN_SPAN_S


def test_a_full_disk_during_a_graph_run_ramps_site1_s_torque_demand_to_zero(full_disk):
    """The safe state of site 1: the torque demand of the last running sample ramped
    linearly to zero over ``safe_state.ramp_s`` (step by step, to 1e-6 N m), then held."""
    samples = full_disk['samples']['site1']
    status = np.array([s['status'] for s in samples])
    first = int(np.argmax(status == ESTOP))
    ramp_s = _params(full_disk, 'site1', 'safe_state.ramp_s', default(P1, 'safe_state.ramp_s'))
    seq = np.array([s['seq'] for s in samples[first:]])
    torque = np.array([s['torque_demand'] for s in samples[first:]])
    t0 = samples[first - 1]['torque_demand']
    print(f'torque demand {t0:.1f} -> {torque[-1]:.1f} N m over {ramp_s} s')
    assert abs(t0) > 100.0, 'the car was not driving'
    expected = t0 * np.clip(1.0 - (seq - seq[0]) * STEP_S / ramp_s, 0.0, None)
    np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-6)


def test_a_full_disk_during_a_graph_run_brakes_the_vehicle_at_site2_s_safe_deceleration(
    full_disk,
):
    """The safe state of site 2: braking at ``safe_state.deceleration_mps2`` from the
    brakes, plus the road loads (at most ROAD_LOAD_MPS2 at these speeds), to a stop."""
    samples = full_disk['samples']['site2']
    status = np.array([s['status'] for s in samples])
    first = int(np.argmax(status == ESTOP))
    decel = _params(
        full_disk,
        'site2',
        'safe_state.deceleration_mps2',
        default(P2, 'safe_state.deceleration_mps2'),
    )
    t = np.array([s['header']['stamp'] / NS for s in samples[first:]])
    speed = np.array([s['vehicle_speed'] for s in samples[first:]])
    print(f'speed {speed[0]:.3f} -> {speed[-1]:.3f} m/s in {t[-1] - t[0]:.2f} s')
    assert speed[0] > DRIVING_MPS / 2, 'the car was not driving'
    assert np.all(np.diff(speed) <= 0.0) and np.all(speed >= 0.0)
    moving = speed > 0.1
    rate = -np.diff(speed)[moving[1:]] / STEP_S
    print(f'deceleration {rate.min():.3f} to {rate.max():.3f} m/s^2 ({decel} from the brakes)')
    assert rate.size > 10
    assert np.all(rate > decel - DECEL_TOL_MPS2) and np.all(rate < decel + ROAD_LOAD_MPS2)

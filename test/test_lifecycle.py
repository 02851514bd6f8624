# SPDX-License-Identifier: Apache-2.0
"""Managed site nodes driven with ``fcev lifecycle``, and the e-stop of one site.

A site-1 process started with ``autostart: false`` waits unconfigured; ``fcev lifecycle``
configures it (the node now exists with its publishers, but nothing steps), activates it
(coupling samples flow, status running, the driver demands torque), deactivates it (the
node keeps stepping in its safe state: the torque demand ramps linearly to zero over
``safe_state.ramp_s``, status safe_state) and shuts it down (the process ends, exit 0).
A configure with a bad parameter fails with the node's own message, and a site that is
not running is named in the error. The e-stop of a running site latches from the topic
(``false`` does not release it), reports ``estop`` in every sample and on
``/diagnostics``, and is released by the reset service, which is refused while the link
is down.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import node_processes as np_
import numpy as np
import pytest
from numpy.testing import assert_allclose

pytestmark = pytest.mark.realtime(16)

DT_NS = 10_000_000
RAMP_S = 0.5
RUNNING, SAFE_STATE, ESTOP = 0, 1, 2
#: WLTC class 3b from 600 s: the car pulls away within a second, so the driver demands torque.
SITE1 = {
    'use_sim_time': False,
    'lockstep': False,
    'cycle_start_s': 600.0,
    'safe_state.ramp_s': RAMP_S,
    'diagnostics_period_s': 0.2,
}
#: What a node started with autostart false logs once its lifecycle services are up.
WAITING = 'unconfigured: waiting for the lifecycle transitions'
PROBED = (
    '/site1/coupling/out:fcev_msgs/msg/Site1Coupling',
    '/diagnostics:diagnostic_msgs/msg/DiagnosticArray',
)


def fcev(ros_env, *args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    """``fcev ARGS``; ``fcev lifecycle`` waits up to 60 s for each node and answer."""
    if args[0] == 'lifecycle' and '--timeout' not in args:
        args = (*args, '--timeout', '60')
    return subprocess.run(
        [np_.executable('fcev_bringup', 'fcev'), *args],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def _samples(out: Path) -> list[dict]:
    return [m['msg'] for m in np_.read_lines(out) if m['topic'] == '/site1/coupling/out']


def test_fcev_lifecycle_configures_activates_deactivates_into_the_safe_state_and_shuts_down(
    tmp_path, ros_env, procs
):
    out = tmp_path / 'probe.jsonl'
    procs.node(
        'site1',
        'fcev_site1',
        'site1',
        params={**SITE1, 'autostart': False, 'link.timeout_s': 0.0},
    )
    procs.wait_for_log('site1', WAITING)
    done = fcev(ros_env, 'lifecycle', 'state', '--site', 'site1')
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == '/site1: unconfigured (state)'

    done = fcev(ros_env, 'lifecycle', 'configure', '--site', 'site1')
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('/site1: unconfigured -> inactive (configure done in')
    procs.probe(out, *PROBED)
    time.sleep(1.0)
    assert _samples(out) == []  # configured, not stepping

    done = fcev(ros_env, 'lifecycle', 'activate', '--site', 'site1')
    assert done.returncode == 0, done.stderr
    assert '/site1: inactive -> active' in done.stdout
    procs.wait_until(
        'torque demand', lambda: any(m['torque_demand'] > 100.0 for m in _samples(out))
    )
    done = fcev(ros_env, 'lifecycle', 'deactivate', '--site', 'site1')
    assert done.returncode == 0, done.stderr
    assert '/site1: active -> inactive' in done.stdout
    procs.wait_until(
        'the ramp',
        lambda: sum(m['status'] == SAFE_STATE for m in _samples(out)) > 2 * RAMP_S / 0.01,
    )

    done = fcev(ros_env, 'lifecycle', 'shutdown', '--site', 'site1')
    assert done.returncode == 0, done.stderr
    assert '/site1: inactive -> finalized' in done.stdout
    # a finalized node ends its process
    assert procs.procs['site1'].wait(timeout=np_.START_S) == 0
    procs.stop('probe')
    assert 'Traceback' not in procs.log('site1')
    samples = _samples(out)
    seq = np.array([m['seq'] for m in samples])
    np.testing.assert_array_equal(seq, np.arange(seq.size))  # step 0 was the activation
    status = np.array([m['status'] for m in samples])
    torque = np.array([m['torque_demand'] for m in samples])
    enter = int(np.argmax(status == SAFE_STATE))
    assert enter > 0 and np.all(status[:enter] == RUNNING) and np.all(status[enter:] == SAFE_STATE)
    t0 = torque[enter - 1]
    print(
        f'safe state from step {enter}: torque demand {t0:.1f} N m ramped to zero over {RAMP_S} s'
    )
    assert t0 > 100.0
    expected = t0 * np.clip(1.0 - (seq[enter:] - enter) * DT_NS * 1e-9 / RAMP_S, 0.0, None)
    assert_allclose(torque[enter:], expected, atol=1e-6)
    assert np.all(torque[enter + round(RAMP_S / 0.01) :] == 0.0)


def test_a_configure_with_a_bad_parameter_fails_with_the_node_s_message(ros_env, procs):
    procs.node(
        'site1',
        'fcev_site1',
        'site1',
        params={**SITE1, 'autostart': False, 'fuel_cell.n_cells': -3},
    )
    procs.wait_for_log('site1', WAITING)
    done = fcev(ros_env, 'lifecycle', 'configure', '--site', 'site1')
    print(done.stdout)
    assert done.returncode == 1, done.stdout + done.stderr
    assert done.stdout.startswith('/site1: unconfigured (configure failed: ')
    assert 'fuel_cell.n_cells' in done.stdout and '[1, 1000]' in done.stdout
    procs.check_running()  # the node stays, unconfigured, for another try
    # site2 never appears: the operator waits the whole timeout for it
    done = fcev(ros_env, 'lifecycle', 'state', '--site', 'both', '--timeout', '15')
    assert done.returncode == 2
    assert 'node /site2 is not running' in done.stderr


def _diag(out: Path, key: str) -> list[dict]:
    """Values of the last ``site1: e-stop`` statuses, as dicts."""
    return [
        {kv['key']: kv['value'] for kv in s['values']} | {'level': s['level']}
        for m in np_.read_lines(out)
        if m['topic'] == '/diagnostics'
        for s in m['msg']['status']
        if s['name'] == key
    ]


@pytest.mark.parametrize('link', ['monitor_off', 'link_down'])
def test_the_e_stop_latches_from_the_topic_and_only_the_reset_service_releases_it(
    tmp_path, ros_env, procs, link
):
    out = tmp_path / 'probe.jsonl'
    # no site 2: with the monitor on, the link is down 0.5 s after the start
    timeout = 0.0 if link == 'monitor_off' else 0.5
    procs.node('site1', 'fcev_site1', 'site1', params={**SITE1, 'link.timeout_s': timeout})
    procs.probe(out, *PROBED)
    estop = subprocess.Popen(
        [sys.executable, '-c', ESTOP_PUBLISHER], env=ros_env, stdout=subprocess.PIPE, text=True
    )
    try:
        assert estop.stdout.readline().strip() == 'true sent'
        procs.wait_until('e-stop samples', lambda: any(m['status'] == ESTOP for m in _samples(out)))
        assert estop.stdout.readline().strip() == 'false sent'
    finally:
        estop.wait(timeout=30)
    time.sleep(0.5)
    assert _samples(out)[-1]['status'] == ESTOP  # false did not release it
    reset = fcev(ros_env, 'estop', 'reset', '--site', 'site1')
    if link == 'link_down':
        assert reset.returncode == 1, reset.stdout + reset.stderr
        assert 'refused: the link to the other site is down' in reset.stdout
        time.sleep(0.5)
        assert _samples(out)[-1]['status'] == ESTOP
    else:
        assert reset.returncode == 0, reset.stdout + reset.stderr
        assert 'e-stop released' in reset.stdout
        procs.wait_until('running again', lambda: _samples(out)[-1]['status'] == RUNNING)
        again = fcev(ros_env, 'estop', 'engage', '--site', 'site1')
        assert again.returncode == 0 and 'e-stop engaged' in again.stdout
        procs.wait_until('engaged again', lambda: _samples(out)[-1]['status'] == ESTOP)
    time.sleep(0.5)
    procs.stop('probe')
    assert procs.stop('site1') == 0
    diags = _diag(out, 'site1: e-stop')
    engaged = [d for d in diags if d['engaged'] == 'True']
    assert engaged and engaged[0]['level'] == [2]  # ERROR while latched
    assert engaged[0]['source'] == 'topic' and engaged[0]['status'] == 'estop'
    assert engaged[-1]['engagements'] == ('1' if link == 'link_down' else '2')


#: Publishes true then false on /site1/estop once a subscriber matches.
ESTOP_PUBLISHER = """
import time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
rclpy.init()
node = rclpy.create_node('estop_button')
pub = node.create_publisher(Bool, '/site1/estop', QoSProfile(depth=10,
                            reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.1)
pub.publish(Bool(data=True))
print('true sent', flush=True)
time.sleep(1.0)
pub.publish(Bool(data=False))
print('false sent', flush=True)
time.sleep(0.5)
node.destroy_node()
rclpy.shutdown()
"""

"""Site 1 and site 2 on two emulated hosts joined by a link with a packet-level delay.

Each site runs in its own network namespace; the only path between them is a
user-space delay line between two TAP devices (``fcev_bringup.delayline``). DDS uses
UDPv4 only, static peers and no multicast. The tests check that

* the link adds exactly the configured one-way delay per direction to a DDS message
  (two tiny rclpy processes, stamps on the ROS wall clock that both namespaces share);
* the FCEV graph (site, observer, recorder per host; wall clock; no relay; compensator
  ``none``) drives 60 s of WLTC across the link with a 250 ms one-way delay: the delay
  measured from the stamps of ``/site2/coupling/in`` is 250 ms plus a few ms, no
  coupling sample is lost, and the vehicle covers the cycle's distance.

Needs root (namespaces, TAP devices); skipped otherwise.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_bringup.twohost import TwoHosts, preflight, run_two_hosts

_REASON = preflight()
if _REASON is not None:
    pytest.skip(f"two-host harness unavailable: {_REASON}", allow_module_level=True)

NS = 1_000_000_000
DELAY_12_S = 0.25
SEGMENT_S = 60.0
#: Median extra delay allowed over the injected one [s] (delay line, DDS, Python).
EXTRA_MEDIAN_S = 0.005
#: The same for the real nodes, whose executors also add their wake-up latency [s]
#: (measured 2.4 ms idle, up to 4.9 ms with the machine loaded).
EXTRA_MEDIAN_NODES_S = 0.010

PROBE = '''
"""Publish a stamped Header at 50 Hz, or print the delays (arrival - stamp) received."""
import json, statistics, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

role, topic = sys.argv[1], sys.argv[2]
rclpy.init()
node = Node("probe_" + role + topic.replace("/", "_"))
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
if role == "pub":
    pub = node.create_publisher(Header, topic, qos)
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
    count = int(sys.argv[3])
    delays = []
    def on(msg):
        now = node.get_clock().now().nanoseconds
        delays.append(now - (msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec))
    node.create_subscription(Header, topic, on, qos)
    start = time.monotonic()
    while len(delays) < count and time.monotonic() - start < 60.0:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(delays), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def _stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _read(bag: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    from fcev_bringup.bagwriter import fcev_typestore

    data: dict[str, list] = {}
    with AnyReader([bag], default_typestore=fcev_typestore()) as reader:
        for conn, log_time, raw in reader.messages():
            data.setdefault(conn.topic, []).append((log_time, reader.deserialize(raw, conn.msgtype)))
    return data


PROBE_DELAYS_S = {"site1_to_site2": 0.25, "site2_to_site1": 0.10}
PROBE_COUNT = 150


@pytest.fixture(scope="module")
def probe_delays(tmp_path_factory):
    """Delays received by three subscribers: across the link both ways, and on one host."""
    work = tmp_path_factory.mktemp("probe")
    script = work / "probe.py"
    script.write_text(PROBE)
    subs = {"site1_to_site2": ("site2", "/probe/site1"), "site2_to_site1": ("site1", "/probe/site2"),
            "same_host": ("site1", "/probe/site1")}
    with TwoHosts(work / "hosts", PROBE_DELAYS_S) as hosts:
        procs = [hosts.start(host, f"sub_{name}", [sys.executable, str(script), "sub", topic, str(PROBE_COUNT)])
                 for name, (host, topic) in subs.items()]
        for host, topic in (("site1", "/probe/site1"), ("site2", "/probe/site2")):
            hosts.start(host, f"pub_{host}", [sys.executable, str(script), "pub", topic])
        for proc in procs:
            proc.wait(timeout=70)
    delays = {name: np.array(json.loads((work / "hosts" / f"sub_{name}.log").read_text().strip().splitlines()[-1])) / NS
              for name in subs}
    return delays, hosts.link_stats


@pytest.mark.parametrize(("name", "nominal_s", "stats_key"), [
    ("site1_to_site2", 0.25, "a_to_b"),
    ("site2_to_site1", 0.10, "b_to_a"),
    ("same_host", 0.0, None),   # publisher and subscriber on one host: never touches the link
], ids=["site1_to_site2_250ms", "site2_to_site1_100ms", "same_host_0ms"])
def test_link_adds_the_configured_one_way_delay(probe_delays, name, nominal_s, stats_key):
    delays, link_stats = probe_delays
    delays_s = delays[name]
    assert delays_s.size == PROBE_COUNT
    steady = delays_s[PROBE_COUNT // 5:]  # after discovery and the first retransmissions
    print(f"{name}: median {np.median(steady) * 1e3:.2f} ms, min {steady.min() * 1e3:.2f} ms, "
          f"max {steady.max() * 1e3:.2f} ms")
    # Nothing arrives before the delay; the median is the delay plus a few ms.
    assert steady.min() >= nominal_s - 5e-4
    assert_allclose(np.median(steady), nominal_s + EXTRA_MEDIAN_S / 2, atol=EXTRA_MEDIAN_S / 2)
    if stats_key is not None:
        assert link_stats[stats_key]["frames"] > PROBE_COUNT
        assert link_stats[stats_key]["dropped"] == 0


@pytest.fixture(scope="module")
def wltc_run(tmp_path_factory):
    from fcev_bringup.experiment import parse_experiment

    experiment = parse_experiment({
        "name": "two_hosts",
        "cycle": {"name": "wltc_class3b", "end_s": SEGMENT_S},
        "step_s": 0.01,
        "link": {"model": "constant", "delay_s": DELAY_12_S},
        "compensation": [{"compensator": "none"}],
    })
    run = experiment.runs[0]
    out = tmp_path_factory.mktemp("two_hosts")
    result = run_two_hosts(experiment, run, out, DELAY_12_S, SEGMENT_S)
    return experiment, result, _read(result.bag)


@pytest.mark.parametrize(("in_topic", "out_topic"), [
    ("/site2/coupling/in", "/site1/coupling/out"),
    ("/site1/coupling/in", "/site2/coupling/out"),
], ids=["site1_to_site2", "site2_to_site1"])
def test_coupling_samples_arrive_with_the_link_delay(wltc_run, in_topic, out_topic):
    _, result, data = wltc_run
    received = data[in_topic]
    arrival_ns = np.array([t for t, _ in received])
    delay_s = (arrival_ns - np.array([_stamp(m) for _, m in received])) / NS
    seqs = np.array([m.seq for _, m in received])
    # Reliable coupling across the link: every sample from step 0 on, in order, none lost.
    np.testing.assert_array_equal(seqs, np.arange(seqs.size))
    sent = {m.seq for _, m in data[out_topic]}
    assert set(seqs.tolist()) <= sent and seqs.size >= len(sent) - 200
    # The samples published before the receiver matched come in one burst (late,
    # transient-local history); the delay is measured on the rest.
    steady = delay_s[np.searchsorted(arrival_ns, arrival_ns[0] + 5 * NS):]
    assert steady.size > 0.5 * SEGMENT_S / 0.01
    assert steady.min() >= DELAY_12_S - 5e-4
    extra_median = np.median(steady) - DELAY_12_S
    print(f"{in_topic}: median one-way delay {np.median(steady) * 1e3:.2f} ms "
          f"(p95 {np.percentile(steady, 95) * 1e3:.1f} ms) over {steady.size} samples")
    assert 0.0 <= extra_median < EXTRA_MEDIAN_NODES_S
    assert result.link_stats["a_to_b"]["dropped"] == result.link_stats["b_to_a"]["dropped"] == 0


def test_vehicle_drives_the_cycle_segment_across_the_link(wltc_run):
    from fcev_site1.cycle import load_cycle

    experiment, result, data = wltc_run
    assert result.complete, "site 1 did not step the whole segment in the allowed wall time"
    dt = experiment.step_s
    n_steps = round(SEGMENT_S / dt)
    out1 = data["/site1/coupling/out"]
    last = {m.seq: _stamp(m) for _, m in out1}
    assert max(last) >= n_steps - 1, "site 1 did not drive the whole segment"
    t_end = last[n_steps - 1]
    vehicle = data["/site2/vehicle/state"]
    stamps = np.array([_stamp(m) for _, m in vehicle])
    distance = np.array([m.distance for _, m in vehicle])
    # Distance when the last torque demand of the segment has crossed the link.
    driven_m = distance[min(np.searchsorted(stamps, t_end + round(DELAY_12_S * NS)), distance.size - 1)]
    _, v = load_cycle("wltc_class3b").on_grid(dt)
    cycle_m = float(np.sum(v[:n_steps]) * dt)
    print(f"distance driven {driven_m:.1f} m, cycle segment {cycle_m:.1f} m")
    assert driven_m > 0.0
    assert_allclose(driven_m, cycle_m, rtol=0.05)

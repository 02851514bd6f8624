# SPDX-License-Identifier: Apache-2.0
"""Recorder: writes topics of the FCEV graph to a rosbag2 MCAP bag.

Messages are taken serialized (no decoding), written with their message definitions
and RIHS01 type hashes (:class:`fcev_bringup.bagwriter.BagWriter`), and flushed to disk
once every ``flush_period_s`` of wall time: the open MCAP file gets the pending chunks and
a new summary and footer, so it is complete after every flush. The bag is
split into a new file every ``split_duration_s`` of log time or ``split_mb`` of data, as
rosbag2 splits, and ``metadata.yaml`` is rewritten (atomically, fsync'd, after the files
it lists) at splits, when
topics are added and on close: a flush costs the same at the end of a long run as at its
start. SIGINT and SIGTERM write what is pending and close the bag cleanly; after SIGKILL
the files hold every message up to the last flush, and
:func:`fcev_bringup.bagwriter.reindex` brings the counts of ``metadata.yaml`` up to date.

Free disk space is checked when the bag is created and after every flush. Below
``min_free_mb`` the recorder closes the bag (intact, with everything received so far),
publishes ``true`` on the sites' e-stop topics (``estop_topics``: both sites latch their
safe state), logs an ERROR naming the free space and the bag, and exits with code
:data:`EXIT_DISK_FULL`; a graph run (:func:`fcev_bringup.graph.run_graph`) stops on a
node that stopped early.

In lock-step runs (``lockstep: true``) the recorder steps with the graph: messages
published by the stepping nodes in step ``k`` get the log time ``t_k`` exactly, so the
bag does not depend on machine load. Other messages get their reception time: on the
wall clock (``use_sim_time: false``) the time the middleware received the sample
(``received_timestamp`` of the message info, taken in the DDS receive thread), so that
the recorder's own executor latency (a flush, a busy core) never shows up as link
delay; with simulated time the node clock's time at the callback.

Topic names are relative to the recorder's namespace (``topics``, ``decimated_topics``;
node names in ``stepping_nodes`` too), and the bag gets them without the namespace: a
recorder in ``/a`` records ``/a/site1/coupling/out`` as ``/site1/coupling/out``, so every
bag has the layout of :data:`fcev_common.contract.BAG_TOPICS` whatever the namespace.
Recording every topic (``topics: [""]``), a recorder in a namespace records the topics
inside it only.

The node is managed (:mod:`fcev_common.managed`; ``autostart`` by default): configure
creates the bag and starts discovering topics, activate starts writing (the node reports
ready once it is active and every listed topic is found), deactivate stops writing and
flushes, cleanup and shutdown close the bag.
"""

from __future__ import annotations

import importlib
import shutil
import struct
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import Bool

from fcev_common import qos
from fcev_common.contract import unnamespaced
from fcev_common.entry import run_nodes
from fcev_common.lockstep import Stepper, announce_ready, is_step_topic, node_name
from fcev_common.managed import AUTOSTART, ManagedNode
from fcev_common.parameters import ConfigError, Param, declare
from fcev_common.typestore import message_definition

from .bagwriter import BagWriter, fcev_typestore

__all__ = ['EXIT_DISK_FULL', 'BagSink', 'DiskSpaceError', 'RecorderNode', 'free_bytes', 'main']

#: Exit code of a recorder that stopped because the disk was nearly full.
EXIT_DISK_FULL = 3
#: Wall time the e-stop samples get to reach the sites before the recorder exits [s].
_ESTOP_ACK_S = 2.0

#: header.stamp after the 4-byte CDR encapsulation (byte 1: 1 little-, 0 big-endian)
_STAMP = {1: struct.Struct('<iI'), 0: struct.Struct('>iI')}

PARAMETERS = (
    AUTOSTART,
    Param('bag_path', '', 'Directory of the bag to write; must not exist [path].'),
    Param(
        'topics',
        [''],
        'Topics to record, relative to the node namespace; [""] records '
        'every topic discovered (in a namespace: every topic inside it) [-].',
    ),
    Param(
        'exclude',
        ['/parameter_events', '/rosout', '/clock'],
        'Topics never recorded when recording all (names as in the bag) [-].',
    ),
    Param('flush_period_s', 1.0, 'Wall time between flushes to disk [s].', low=0.05, high=60.0),
    Param(
        'split_duration_s',
        60.0,
        'Start a new MCAP file after this much log time in the open one [s].',
        low=0.5,
        high=86400.0,
    ),
    Param(
        'split_mb',
        256.0,
        'Start a new MCAP file once the open one exceeds this size [MB].',
        low=0.01,
        high=1e6,
    ),
    Param(
        'min_free_mb',
        200.0,
        'Free disk space below which the recorder closes the bag, engages the '
        'e-stops and exits (checked at start and after every flush) [MB].',
        low=0.0,
        high=1e7,
    ),
    Param(
        'estop_topics',
        ['site1/estop', 'site2/estop'],
        'E-stop topics (std_msgs/Bool) that get true when the disk is nearly full, '
        'relative to the node namespace; [""]: none [-].',
    ),
    Param(
        'discovery_period_s',
        0.1,
        'Wall time between topic discovery passes [s].',
        low=0.01,
        high=10.0,
    ),
    Param(
        'decimate_period_s',
        0.0,
        'Record only the messages of decimated_topics whose '
        "header stamp is a multiple of this period (the offline engine's recording "
        'period); 0 records every message [s].',
        low=0.0,
        high=3600.0,
    ),
    Param('decimated_topics', [''], 'Topics that decimate_period_s applies to [-].'),
    Param('lockstep', False, 'Step with the lock-step graph (exact log times) [-].'),
    Param('step_period_s', 0.01, 'Lock-step: step period [s].', low=1e-4, high=1.0),
    Param(
        'report_period_steps',
        1,
        'Lock-step: report every this many steps (and the last step due) on the step '
        "topic, which only the clock's horizon reads [-].",
        low=1,
        high=1000,
    ),
    Param(
        'stepping_nodes',
        ['site1', 'site2'],
        'Lock-step: nodes whose messages are '
        'released step by step; relative to the node namespace unless they start with / '
        '[-].',
    ),
)


class DiskSpaceError(RuntimeError):
    """Free disk space fell below the recorder's ``min_free_mb``; the bag is closed."""


def free_bytes(path: Path) -> int:
    """Free disk space for unprivileged writers on the file system of ``path`` (or of its
    nearest existing parent) [bytes]."""
    path = Path(path).absolute()
    while not path.exists():
        path = path.parent
    return shutil.disk_usage(path).free


class BagSink:
    """The recorder's bag: messages kept in memory between flushes, one open writer.

    Parameters
    ----------
    path : Path
        Bag directory; must not exist.
    split_duration_s : float
        Log time per MCAP file [s] (:class:`~fcev_bringup.bagwriter.BagWriter`).
    split_bytes : int
        Size at which the open MCAP file is closed and the next one started [bytes].
    min_free_bytes : int
        Free disk space needed to create the bag and to go on after each flush [bytes].
    free : callable
        ``free(path) -> bytes`` free on the bag's file system (:func:`free_bytes`).

    Raises
    ------
    ConfigError
        The directory exists, or the disk has less than ``min_free_bytes`` free.
    """

    def __init__(
        self,
        path: Path,
        *,
        split_duration_s: float = 60.0,
        split_bytes: int = 256 << 20,
        min_free_bytes: int = 0,
        free: Callable[[Path], int] = free_bytes,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise ConfigError(
                f'parameter bag_path = {str(self.path)!r}: exists already; choose a new directory'
            )
        self._free = free
        self.min_free_bytes = int(min_free_bytes)
        available = free(self.path)
        if available < self.min_free_bytes:
            raise ConfigError(
                f'parameter min_free_mb = {self.min_free_bytes / 1e6:g}: only '
                f'{available / 1e6:.1f} MB free for {self.path}; free some space first'
            )
        self.writer = BagWriter(
            self.path,
            fcev_typestore(),
            split_bytes=int(split_bytes),
            split_duration_ns=round(split_duration_s * 1e9),
        )
        self._pending: dict[str, list[tuple[int, bytes]]] = {}
        self._closed = False

    def add_topic(self, name: str, msgtype: str) -> None:
        if name in self._pending:
            return
        _, rihs01 = message_definition(msgtype)  # fails early on unknown types
        self.writer.add_topic(name, msgtype, type_hash=rihs01)
        self._pending[name] = []

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._pending[topic].append((log_time_ns, data))

    def _write_pending(self) -> None:
        writer = self.writer
        for name, pending in self._pending.items():
            if not pending:
                continue
            items = pending
            times = np.fromiter((t for t, _ in items), dtype=np.int64, count=len(items))
            order = np.argsort(times, kind='stable')
            if np.any(np.diff(order) != 1):  # reception times of one topic out of order
                items = [items[i] for i in order]
                times = times[order]
            # a late sample of the previous flush's last time keeps its order in the bag
            np.maximum(times, writer.last_time_ns(name), out=times)
            writer.write_serialized(name, times, [d for _, d in items])
            pending.clear()  # the topic's own list: ``items`` may be a sorted copy

    def flush(self) -> None:
        """Write the pending messages and make them durable (see the module doc).

        Raises
        ------
        DiskSpaceError
            Free space is below ``min_free_bytes`` after the flush; the bag is closed.
        """
        if self._closed:
            return
        self._write_pending()
        self.writer.flush()
        available = self._free(self.path)
        if available < self.min_free_bytes:
            self.close()
            raise DiskSpaceError(
                f'{available / 1e6:.1f} MB free, below min_free_mb = '
                f'{self.min_free_bytes / 1e6:g}: bag {self.path} closed with every message '
                'received so far'
            )

    def close(self) -> None:
        """Write what is pending and close the bag (idempotent)."""
        if not self._closed:
            self._closed = True
            self._write_pending()
            self.writer.close()


#: Node names rmw gives a publisher whose node is not (yet) known.
_UNNAMED = frozenset({'_NODE_NAME_UNKNOWN_', '_CREATED_BY_BARE_DDS_APP_', ''})


def _message_class(msgtype: str):
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecorderNode(ManagedNode):
    """Subscribes serialized to the listed (or all) topics and writes them to a bag."""

    def __init__(self) -> None:
        super().__init__('recorder')
        self._sink: BagSink | None = None
        #: on the wall clock the reception times come with the message info, which only
        #: the single-threaded executor passes (fcev_common.entry)
        self.needs_message_info = not self.get_parameter('use_sim_time').value

    def configure(self) -> None:
        """Read and check the parameters; create the bag and start discovering topics."""
        p = declare(self, PARAMETERS)
        if not p['bag_path']:
            raise ConfigError('parameter bag_path is empty: give the bag directory to write')
        self._sink = BagSink(
            Path(p['bag_path']),
            split_duration_s=p['split_duration_s'],
            split_bytes=round(p['split_mb'] * 1e6),
            min_free_bytes=round(p['min_free_mb'] * 1e6),
        )
        self._estops = [self.create_publisher(Bool, t, qos.STATE) for t in p['estop_topics'] if t]
        self._wanted = [self.resolve_topic_name(t) for t in p['topics'] if t]
        self._decimate_ns = round(p['decimate_period_s'] * 1e9)
        self._decimated = (
            {self.resolve_topic_name(t) for t in p['decimated_topics'] if t}
            if self._decimate_ns
            else set()
        )
        self._exclude = set(p['exclude'])
        self._subs: dict[str, object] = {}
        self._bag_names: dict[str, str] = {}
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._steppers = (
            {node_name(self, n) for n in p['stepping_nodes']} if p['lockstep'] else set()
        )
        self._stepper = None
        if p['lockstep'] and not self._wanted:
            raise ConfigError(
                'parameter topics = [""]: lockstep recording needs the list of topics to record'
            )
        if p['lockstep']:
            self._stepper = Stepper(
                self,
                step_period_ns=round(p['step_period_s'] * 1e9),
                lockstep=True,
                step=self._on_step,
                report_period_steps=p['report_period_steps'],
            )
        self.create_timer(p['flush_period_s'], self._flush, clock=self._wall)
        self._discovery = self.create_timer(
            p['discovery_period_s'], self._discover, clock=self._wall
        )
        self._discovered = self._announced = False
        self._discover()

    def activate(self) -> None:
        """Write from now on; report ready once every listed topic is recorded."""
        self._announce()

    def deactivate(self) -> None:
        """Stop writing (messages are dropped while inactive); flush what is pending."""
        self._flush()

    def _flush(self) -> None:
        if self._sink is None:
            return
        try:
            self._sink.flush()
        except DiskSpaceError as err:
            self._stop_for_disk(str(err))
        except OSError as err:  # ENOSPC and friends: keep what the files hold
            self._stop_for_disk(f'cannot write the bag {self._sink.path}: {err}')

    def _stop_for_disk(self, reason: str) -> None:
        """Engage the sites' e-stops, report and exit (:data:`EXIT_DISK_FULL`)."""
        for publisher in self._estops:
            publisher.publish(Bool(data=True))
        # one deadline for all: the sites act on the sample within milliseconds, the
        # acknowledgement comes with the writer's next heartbeat (Fast DDS: up to 3 s)
        deadline = time.monotonic() + _ESTOP_ACK_S
        acked, unacked = [], []
        for publisher in self._estops:
            left = max(0.0, deadline - time.monotonic())
            done = publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            (acked if done else unacked).append(publisher.topic_name)
        sent = ', '.join(p.topic_name for p in self._estops) or 'none'
        line = f'disk space: {reason}; e-stop sent on {sent}'
        if acked:
            line += f'; acknowledged on {", ".join(acked)}'
        if unacked:
            line += f'; not acknowledged within {_ESTOP_ACK_S:g} s on {", ".join(unacked)}'
        self.get_logger().error(f'{line}; stopping')
        # ends the spin loop of fcev_common.entry.run_nodes, which closes the node
        raise SystemExit(EXIT_DISK_FULL)

    def release(self) -> None:
        """Write what is pending and close the bag."""
        if self._sink is not None:
            sink, self._sink = self._sink, None
            try:
                sink.close()
            except OSError as err:
                self.get_logger().error(f'cannot close the bag {sink.path}: {err}')

    def _announce(self) -> None:
        """Tell the clock this node is ready, once: when active and every topic is found."""
        if self._announced or not (self.active and self._discovered):
            return
        self._announced = True
        if self._stepper is not None:
            self._stepper.ready()
        else:
            announce_ready(self)

    def bag_name(self, topic: str) -> str | None:
        """Name in the bag of the fully qualified ``topic``: without the recorder's
        namespace; ``None`` for a topic outside a namespaced recorder's namespace."""
        return unnamespaced(topic, self.get_namespace())

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or not types:
                continue
            if self._wanted and name not in self._wanted:
                continue
            bag_name = self.bag_name(name)
            if bag_name is None and name in self._wanted:
                bag_name = name  # asked for by its absolute name outside the namespace
            if not self._wanted and (
                bag_name is None or bag_name in self._exclude or is_step_topic(name)
            ):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            if self._stepper is not None and any(i.node_name in _UNNAMED for i in infos):
                # the step inputs are keyed by publishing node: wait for the node names
                # (a publisher is discovered before its node's graph information)
                continue
            self._subscribe(name, bag_name, types[0], infos)
        if self._wanted and all(t in self._subs for t in self._wanted):
            self._discovery.cancel()
            self.get_logger().info(f'recording {len(self._subs)} topics')
            self._discovered = True
            self._announce()

    def _subscribe(self, name: str, bag_name: str, msgtype: str, infos) -> None:
        reliable = all(i.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE for i in infos)
        durable = all(
            i.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        profile = QoSProfile(
            depth=1000,
            reliability=QoSReliabilityPolicy.RELIABLE
            if reliable
            else QoSReliabilityPolicy.BEST_EFFORT,
            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
            if durable
            else QoSDurabilityPolicy.VOLATILE,
        )
        self._sink.add_topic(bag_name, msgtype)
        self._bag_names[name] = bag_name
        publishers = tuple(sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos))
        if self._stepper is not None and set(publishers) <= self._steppers:
            self._stepper.add_input(name, publishers, lag=0)

            def callback(data, name=name):
                return self._stepper.receive(name, data)

        elif self._sim_time:

            def callback(data, name=name):
                return self._write(name, self.get_clock().now().nanoseconds, data)

        else:  # wall clock: the middleware's reception time (same system clock)
            # rclpy passes the message info to a callback taking two arguments
            def callback(data, info, name=name):
                return self._write(name, info['received_timestamp'], data)

        self._subs[name] = self.create_subscription(
            _message_class(msgtype), name, callback, profile, raw=True
        )

    def _keep(self, name: str, data: bytes) -> bool:
        """Whether a serialized message of ``name`` is on the recording grid."""
        if name not in self._decimated:
            return True
        # CDR: 4-byte encapsulation, then header.stamp (int32 sec, uint32 nanosec)
        sec, nanosec = _STAMP[data[1] & 1].unpack_from(data, 4)
        return (sec * 1_000_000_000 + nanosec) % self._decimate_ns == 0

    def _write(self, name: str, log_time_ns: int, data: bytes) -> None:
        if self.active and self._keep(name, data):
            self._sink.write(self._bag_names[name], log_time_ns, data)

    def _on_step(self, k: int, t_ns: int, released: dict[str, list]) -> None:
        for name, items in released.items():
            for data in items:
                self._write(name, t_ns, data)


def main(argv=None) -> int:
    return run_nodes(
        'recorder', __doc__.split('\n\n')[0], PARAMETERS, lambda: [RecorderNode()], argv
    )


if __name__ == '__main__':
    raise SystemExit(main())

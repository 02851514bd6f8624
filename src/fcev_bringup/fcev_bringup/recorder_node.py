# SPDX-License-Identifier: Apache-2.0
"""Recorder: writes topics of the FCEV graph to a rosbag2 MCAP bag.

Messages are taken serialized (no decoding), written with their message definitions
and RIHS01 type hashes, and the bag is flushed to disk at least once every
``flush_period_s`` of wall time as a new MCAP file of a split bag, with
``metadata.yaml`` rewritten atomically after each file. SIGINT and SIGTERM write
what is pending and close the bag cleanly; after SIGKILL the bag still holds every
message up to the last flush.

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
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, Writer

from fcev_common.contract import unnamespaced
from fcev_common.entry import run_nodes
from fcev_common.lockstep import Stepper, announce_ready, is_step_topic, node_name
from fcev_common.managed import AUTOSTART, ManagedNode
from fcev_common.parameters import ConfigError, Param, declare
from fcev_common.typestore import message_definition

__all__ = ['BagSink', 'RecorderNode', 'main']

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
        'stepping_nodes',
        ['site1', 'site2'],
        'Lock-step: nodes whose messages are '
        'released step by step; relative to the node namespace unless they start with / '
        '[-].',
    ),
)


@dataclass
class _Topic:
    name: str
    msgtype: str
    count: int = 0
    pending: list = field(default_factory=list)


class BagSink:
    """A rosbag2 bag written as a sequence of MCAP files, one per flush.

    Parameters
    ----------
    path : Path
        Bag directory; must not exist.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise ConfigError(
                f'parameter bag_path = {str(self.path)!r}: exists already; choose a new directory'
            )
        self.path.mkdir(parents=True)
        self._topics: dict[str, _Topic] = {}
        self._files: list[dict] = []
        self._closed = False

    def add_topic(self, name: str, msgtype: str) -> None:
        message_definition(msgtype)  # fail early on unknown types
        self._topics.setdefault(name, _Topic(name, msgtype))

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._topics[topic].pending.append((log_time_ns, data))

    def flush(self) -> None:
        """Write pending messages as the next MCAP file and rewrite metadata.yaml."""
        topics = [t for t in self._topics.values() if t.pending]
        if not topics:
            return
        index = len(self._files)
        name = f'{self.path.name}_{index}'
        tmp = self.path / f'.{name}'
        if tmp.exists():
            shutil.rmtree(tmp)
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            for topic in sorted(self._topics.values(), key=lambda t: t.name):
                msgdef, rihs01 = message_definition(topic.msgtype)
                conn = writer.add_connection(
                    topic.name, topic.msgtype, msgdef=msgdef, rihs01=rihs01
                )
                for log_time_ns, data in topic.pending:
                    writer.write(conn, log_time_ns, data)
        meta = yaml.safe_load((tmp / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        os.replace(tmp / f'.{name}.mcap', self.path / f'{name}.mcap')
        shutil.rmtree(tmp)
        for topic in topics:
            topic.count += len(topic.pending)
            topic.pending.clear()
        self._files.append(
            {
                'path': f'{name}.mcap',
                'starting_time': meta['starting_time'],
                'duration': meta['duration'],
                'message_count': meta['message_count'],
                'topics': meta['topics_with_message_count'],
            }
        )
        self._write_metadata()

    def _write_metadata(self) -> None:
        start = min(f['starting_time']['nanoseconds_since_epoch'] for f in self._files)
        end = max(
            f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in self._files
        )
        per_topic: dict[str, dict] = {}
        for f in self._files:
            for item in f['topics']:
                name = item['topic_metadata']['name']
                entry = per_topic.setdefault(
                    name, {'topic_metadata': item['topic_metadata'], 'message_count': 0}
                )
                entry['message_count'] += item['message_count']
        info = {
            'version': 9,
            'storage_identifier': 'mcap',
            'relative_file_paths': [f['path'] for f in self._files],
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(f['message_count'] for f in self._files),
            'topics_with_message_count': [per_topic[k] for k in sorted(per_topic)],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths_count': len(self._files),
            'files': [
                {k: f[k] for k in ('path', 'starting_time', 'duration', 'message_count')}
                for f in self._files
            ],
            'custom_data': {},
            'ros_distro': 'jazzy',
        }
        del info['relative_file_paths_count']
        tmp = self.path / '.metadata.yaml'
        tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False))
        os.replace(tmp, self.path / 'metadata.yaml')

    def close(self) -> None:
        if not self._closed:
            self.flush()
            self._closed = True


def _message_class(msgtype: str):
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecorderNode(ManagedNode):
    """Subscribes serialized to the listed (or all) topics and writes them to a bag."""

    def __init__(self) -> None:
        super().__init__('recorder')
        self._sink: BagSink | None = None

    def configure(self) -> None:
        """Read and check the parameters; create the bag and start discovering topics."""
        p = declare(self, PARAMETERS)
        if not p['bag_path']:
            raise ConfigError('parameter bag_path is empty: give the bag directory to write')
        self._sink = BagSink(Path(p['bag_path']))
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
            )
        self.create_timer(p['flush_period_s'], self._sink.flush, clock=self._wall)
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
        self._sink.flush()

    def release(self) -> None:
        """Write what is pending and close the bag."""
        if self._sink is not None:
            self._sink.close()
            self._sink = None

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

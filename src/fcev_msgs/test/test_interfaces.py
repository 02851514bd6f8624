# SPDX-License-Identifier: Apache-2.0
"""fcev_msgs: every type crosses DDS between two processes and a rosbag2 MCAP bag intact."""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location('fcev_msgs_roundtrip', HERE / 'roundtrip.py')
roundtrip = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(roundtrip)

MESSAGE_TYPES = roundtrip.MESSAGE_TYPES


def test_every_msg_file_is_covered():
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory('fcev_msgs'))
    assert sorted(p.stem for p in (share / 'msg').glob('*.msg')) == sorted(MESSAGE_TYPES)


@pytest.fixture(scope='module')
def dds_roundtrip(tmp_path_factory, ros_env_factory):
    """Send every sample through an echo process; return {type: received dict} and the reply."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    from fcev_msgs.srv import Analyze

    env = ros_env_factory(tmp_path_factory.mktemp('ros_log'))
    echo = subprocess.Popen(
        [sys.executable, str(HERE / 'roundtrip.py'), 'echo'],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        assert echo.stdout.readline().strip() == 'ready'
        node = Node('roundtrip_probe', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        qos = QoSProfile(
            depth=10,
            reliability=QoSReliabilityPolicy.RELIABLE,
            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
        )
        received = {}
        pubs = {}
        for name in MESSAGE_TYPES:
            cls = roundtrip.message_class(f'fcev_msgs/msg/{name}')
            node.create_subscription(
                cls,
                f'/roundtrip/out/{name}',
                lambda msg, name=name: received.setdefault(name, roundtrip.to_dict(msg)),
                qos,
            )
            pubs[name] = node.create_publisher(cls, f'/roundtrip/in/{name}', qos)
        for name, pub in pubs.items():
            pub.publish(roundtrip.sample(name))
        client = node.create_client(Analyze, '/roundtrip/analyze')
        deadline = time.monotonic() + 30.0
        while len(received) < len(MESSAGE_TYPES) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Analyze.Request(directory='/data/results/paper'))
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        reply = future.result()
        yield received, reply
    finally:
        rclpy.try_shutdown(context=context)
        echo.send_signal(signal.SIGINT)
        echo.wait(timeout=10)


@pytest.mark.parametrize('name', MESSAGE_TYPES)
def test_dds_roundtrip_between_processes(dds_roundtrip, name):
    received, _ = dds_roundtrip
    assert name in received, f'{name} did not come back over DDS'
    assert received[name] == roundtrip.to_dict(roundtrip.sample(name))


def test_service_roundtrip(dds_roundtrip):
    _, reply = dds_roundtrip
    assert reply is not None
    assert reply.success
    assert reply.message == 'echo: /data/results/paper'
    assert reply.report == '/data/results/paper/report/index.html'


def _typestore():
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    share = Path(get_package_share_directory('fcev_msgs')) / 'msg'
    types = {}
    for path in sorted(share.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'fcev_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def _to_rosbags(store, typename: str, value):
    """Build the rosbags object of ``typename`` from the nested dict of a sample."""
    cls = store.types[typename]
    fields = store.fielddefs[typename][1]
    kwargs = {}
    for fname, (kind, spec) in fields:
        item = value[fname]
        if kind == 2:  # NAME: nested message
            kwargs[fname] = _to_rosbags(store, spec, item)
        elif kind == 4:  # SEQUENCE
            sub_kind, sub_spec = spec[0]
            if sub_kind == 2:
                kwargs[fname] = [_to_rosbags(store, sub_spec, v) for v in item]
            elif sub_spec[0] == 'string':
                kwargs[fname] = list(item)
            else:  # numeric sequences are numpy arrays in rosbags
                kwargs[fname] = np.asarray(item, dtype=_NUMPY[sub_spec[0]])
        else:
            kwargs[fname] = item
    return cls(**kwargs)


_NUMPY = {
    'bool': np.bool_,
    'byte': np.uint8,
    'char': np.uint8,
    'int8': np.int8,
    'uint8': np.uint8,
    'int16': np.int16,
    'uint16': np.uint16,
    'int32': np.int32,
    'uint32': np.uint32,
    'int64': np.int64,
    'uint64': np.uint64,
    'float32': np.float32,
    'float64': np.float64,
}


def _from_rosbags(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, '__dataclass_fields__'):
        # fields only: constants (e.g. StepDone.READY) are class-level attributes in rclpy
        return {
            k: _from_rosbags(getattr(obj, k))
            for k in obj.__dataclass_fields__
            if k != '__msgtype__' and not k.isupper()
        }
    if isinstance(obj, list):
        return [_from_rosbags(v) for v in obj]
    return obj


@pytest.fixture(scope='module')
def mcap_bag(tmp_path_factory):
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _typestore()
    path = tmp_path_factory.mktemp('bag') / 'roundtrip'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for i, name in enumerate(MESSAGE_TYPES):
            typename = f'fcev_msgs/msg/{name}'
            conn = writer.add_connection(f'/roundtrip/{name}', typename, typestore=store)
            obj = _to_rosbags(store, typename, roundtrip.to_dict(roundtrip.sample(name)))
            writer.write(conn, 1_000_000_000 + i, store.serialize_cdr(obj, typename))
    return path, store


def test_bag_is_mcap_rosbag2(mcap_bag):
    path, _ = mcap_bag
    assert (path / 'metadata.yaml').is_file()
    assert [p.suffix for p in path.glob('*.mcap')] == ['.mcap']


@pytest.mark.parametrize('name', MESSAGE_TYPES)
def test_bag_roundtrip_with_stored_definitions(mcap_bag, name):
    """A reader whose default typestore lacks fcev_msgs decodes from the bag's definitions."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path, _ = mcap_bag
    default = get_typestore(Stores.ROS2_JAZZY)
    assert f'fcev_msgs/msg/{name}' not in default.types
    with AnyReader([path], default_typestore=default) as reader:
        conns = [c for c in reader.connections if c.topic == f'/roundtrip/{name}']
        assert len(conns) == 1
        ((_, _, raw),) = list(reader.messages(connections=conns))
        decoded = _from_rosbags(reader.deserialize(raw, conns[0].msgtype))
        digest = conns[0].digest
    assert decoded == roundtrip.to_dict(roundtrip.sample(name))
    generated = json.loads(
        (Path(get_package_share_directory('fcev_msgs')) / 'msg' / f'{name}.json').read_text()
    )
    hashes = {h['type_name']: h['hash_string'] for h in generated['type_hashes']}
    assert digest == hashes[f'fcev_msgs/msg/{name}']


@pytest.mark.parametrize('name', MESSAGE_TYPES)
def test_rosbags_cdr_is_rclpy_wire_format(mcap_bag, name):
    """rosbags' CDR and rclpy's wire bytes decode to the same message both ways.

    Lengths match byte for byte; the content may differ only in alignment padding,
    which Fast CDR leaves unset.
    """
    from rclpy.serialization import deserialize_message, serialize_message

    _, store = mcap_bag
    typename = f'fcev_msgs/msg/{name}'
    msg = roundtrip.sample(name)
    obj = _to_rosbags(store, typename, roundtrip.to_dict(msg))
    ours = bytes(store.serialize_cdr(obj, typename))
    wire = serialize_message(msg)
    assert len(ours) == len(wire)
    assert roundtrip.to_dict(deserialize_message(ours, type(msg))) == roundtrip.to_dict(msg)
    assert _from_rosbags(store.deserialize_cdr(wire, typename)) == roundtrip.to_dict(msg)

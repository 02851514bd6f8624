# SPDX-License-Identifier: Apache-2.0
"""Bag reading: bulk CDR decoding against rosbags, storages, corrupt input, engine bags."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rosbags.highlevel import AnyReader

from fcev_analysis import bags
from fcev_analysis.errors import BagError, TopicError

TYPES = {
    'fcev_msgs/msg/VehicleState': ('speed', 'acceleration', 'distance', 'brake_force'),
    'fcev_msgs/msg/FuelCellState': ('power', 'h2_consumed', 'efficiency'),
    'fcev_msgs/msg/Site1Coupling': ('seq', 'torque_demand', 'source_power'),
    'sensor_msgs/msg/BatteryState': ('voltage', 'current', 'percentage', 'present'),
    'fcev_msgs/msg/LinkStatistics': ('received', 'delay_mean', 'delay_p99'),
}


@pytest.mark.parametrize('msgtype', list(TYPES))
def test_bulk_decode_equals_rosbags_deserializer(msgtype):
    store = bags.fcev_typestore()
    cls = store.types
    rng = np.random.default_rng(7)
    raws = []
    for i in range(40):
        # frame_id lengths 0..7 move every later field across alignment boundaries.
        header = cls['std_msgs/msg/Header'](
            stamp=cls['builtin_interfaces/msg/Time'](sec=i, nanosec=i * 1000),
            frame_id='f' * (i % 8),
        )
        kwargs = {}
        for name, (_, arg) in store.fielddefs[msgtype][1][1:]:
            typ = arg[0] if isinstance(arg, tuple) else None
            if typ in ('float64', 'float32'):
                kwargs[name] = float(np.float32(rng.normal()))
            elif typ in ('uint64', 'uint8'):
                kwargs[name] = int(rng.integers(0, 200))
            elif typ == 'bool':
                kwargs[name] = bool(i % 2)
            elif typ == 'string':
                kwargs[name] = 'x' * (i % 5)
            else:
                kwargs[name] = np.array([1.5, 2.5], dtype=np.float32)
        raws.append(bytes(store.serialize_cdr(cls[msgtype](header=header, **kwargs), msgtype)))
    lengths = np.array([len(r) for r in raws])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    buf = np.frombuffer(b''.join(raws), dtype=np.uint8)
    names = ['header.stamp.sec', 'header.stamp.nanosec', *TYPES[msgtype]]
    dec = bags.decode_fixed(store, msgtype, buf, starts, lengths, names)
    assert dec is not None
    for i, raw in enumerate(raws):
        msg = store.deserialize_cdr(raw, msgtype)
        assert dec['header.stamp.sec'][i] == msg.header.stamp.sec
        assert dec['header.stamp.nanosec'][i] == msg.header.stamp.nanosec
        for name in TYPES[msgtype]:
            assert dec[name][i] == getattr(msg, name), (name, i)
    # A field behind the sequences of BatteryState is not in the fixed prefix: no fast path.
    if msgtype == 'sensor_msgs/msg/BatteryState':
        assert bags.decode_fixed(store, msgtype, buf, starts, lengths, ['location']) is None
    # Truncated payloads are refused, not misread.
    with pytest.raises(ValueError, match='too short'):
        bags.decode_fixed(store, msgtype, buf, starts, np.minimum(lengths, 18), names)


def test_bulk_encode_roundtrip():
    store = bags.fcev_typestore()
    vals = {
        'header.stamp.sec': np.arange(5, dtype=np.int32),
        'header.stamp.nanosec': np.full(5, 7, np.uint32),
        'percentage': np.linspace(0.2, 0.9, 5),
        'voltage': np.full(5, 360.0),
    }
    rows = bags.encode_fixed(
        store, 'sensor_msgs/msg/BatteryState', vals, 5, {'header.frame_id': 'bat'}
    )
    for i, row in enumerate(rows):
        msg = store.deserialize_cdr(row.tobytes(), 'sensor_msgs/msg/BatteryState')
        assert msg.header.frame_id == 'bat'
        assert msg.header.stamp.sec == i
        assert_allclose(msg.percentage, np.float32(vals['percentage'][i]))
        assert len(msg.cell_voltage) == 0


def _rosbags_values(bag, topic, field):
    """Stamps [ns] and one field of a topic, decoded message by message with rosbags."""
    stamps, values = [], []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            values.append(getattr(msg, field))
    return np.array(stamps, dtype=np.int64), np.array(values)


def test_engine_bag_reads_as_rosbags_decodes_it(results):
    """The fast path on a bag the offline engine wrote (40 s at 0.1 s) reads what rosbags does."""
    bag = results / 'bags' / 'd250_sliding_l1'
    request = {
        '/site2/vehicle/state': ('speed', 'distance'),
        '/site1/fuel_cell/state': ('h2_consumed',),
        '/site1/battery/state': ('percentage',),
    }
    data = bags.read_topics(bag, request)
    for topic, fields in request.items():
        for name in fields:
            stamps, values = _rosbags_values(bag, topic, name)
            assert_array_equal(data[topic].stamp_ns, stamps)
            assert_array_equal(data[topic].fields[name], values)
    vehicle = data['/site2/vehicle/state']
    assert vehicle.stamp_ns.size == 400 and vehicle.stamp_ns[-1] == 39_900_000_000
    assert np.all(np.diff(vehicle.fields['distance']) >= 0) and vehicle.fields['speed'].max() > 10.0


def test_mcap_and_sqlite3_without_definitions_agree(results, bag_tools, tmp_path):
    src = results / 'bags' / 'd250_none'
    mcap = bag_tools.copy_bag(src, tmp_path / 'mcap')
    sql = bag_tools.copy_bag(src, tmp_path / 'sql', storage='sqlite3', with_definitions=False)
    request = {
        '/site2/vehicle/state': ('speed', 'distance'),
        '/site1/battery/state': ('percentage',),
    }
    original = bags.read_topics(src, request)
    a = bags.read_topics(mcap, request)
    b = bags.read_topics(sql, request)
    for topic in request:
        for other in (a, b):
            assert_array_equal(other[topic].stamp_ns, original[topic].stamp_ns)
            assert_array_equal(other[topic].log_time_ns, original[topic].log_time_ns)
            for name in request[topic]:
                assert_array_equal(other[topic].fields[name], original[topic].fields[name])


def test_truncated_and_missing(results, bag_tools, tmp_path):
    bag = results / 'bags' / 'd250_none'
    with pytest.raises(TopicError, match=r'/site9/none.*missing'):
        bags.read_topics(bag, {'/site9/none': ('x',)})
    cut = tmp_path / 'cut'
    shutil.copytree(bag, cut)
    storage = bag_tools.bag_file(cut)
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=str(cut)):
        bags.read_topics(cut, {'/site2/vehicle/state': ('speed',)})
    with pytest.raises(BagError, match='does not exist'):
        bags.read_topics(tmp_path / 'nothing', {'/site2/vehicle/state': ('speed',)})

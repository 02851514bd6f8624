# SPDX-License-Identifier: Apache-2.0
"""Bulk CDR serialization and the MCAP bag writer, checked against rosbags."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from numpy.testing import assert_array_equal

from fcev_bringup.bagwriter import BagWriter, FixedLayout, fcev_typestore
from fcev_bringup.errors import BagWriterError

TYPES = [
    ('fcev_msgs/msg/Site1Coupling', {}),
    ('fcev_msgs/msg/Site2Coupling', {}),
    ('fcev_msgs/msg/FuelCellState', {}),
    ('fcev_msgs/msg/BatteryPower', {}),
    ('fcev_msgs/msg/DriverState', {}),
    ('fcev_msgs/msg/MotorState', {}),
    ('fcev_msgs/msg/VehicleState', {}),
    ('fcev_msgs/msg/LinkStatistics', {'direction': 'site2_to_site1', 'header.frame_id': 'link'}),
    (
        'sensor_msgs/msg/BatteryState',
        {'present': True, 'location': 'site1', 'power_supply_technology': 2},
    ),
    ('fcev_msgs/msg/ObserverStatus', {'signal': 'torque_demand', 'compensator': 'sliding'}),
]
#: Boolean fields: the bulk encoder writes what it is given, so they get 0 or 1.
BOOLEANS = ('present', 'stable')


@pytest.fixture(scope='module')
def typestore():
    return fcev_typestore()


def _message(ts, msgtype, prefix, values, constants):
    """Build a rosbags message from flat dotted values (fields not given: constants or 0)."""
    _, fields = ts.fielddefs[msgtype]
    kwargs = {}
    for name, (nodetype, desc) in fields:
        path = prefix + name
        if int(nodetype) == 2:
            kwargs[name] = _message(ts, desc, path + '.', values, constants)
        elif int(nodetype) == 4:
            kwargs[name] = np.empty(0, dtype=np.float32)
        elif desc[0] == 'string':
            kwargs[name] = constants.get(path, '')
        elif desc[0] == 'bool':
            kwargs[name] = bool(values.get(path, constants.get(path, False)))
        elif desc[0].startswith('float'):
            kwargs[name] = float(values.get(path, constants.get(path, 0.0)))
        else:
            kwargs[name] = int(values.get(path, constants.get(path, 0)))
    return ts.types[msgtype](**kwargs)


@pytest.mark.parametrize(('msgtype', 'constants'), TYPES, ids=[t[0].split('/')[-1] for t in TYPES])
def test_bulk_bytes_equal_rosbags_serializer(typestore, msgtype, constants):
    layout = FixedLayout(typestore, msgtype, constants)
    rng = np.random.default_rng(7)
    n = 25
    columns = {}
    for path, spec in layout.fields.items():
        if path in constants or path.endswith(('.sec', '.nanosec')):
            continue
        if spec.dtype.kind == 'f':
            columns[path] = rng.normal(0.0, 1e3, n)
        elif spec.dtype == np.dtype('u1'):
            columns[path] = rng.integers(0, 2 if path in BOOLEANS else 9, n)
        else:
            columns[path] = rng.integers(0, 2**31 - 1, n)
    columns['header.stamp'] = rng.integers(0, 1800 * 10**9, n)
    payload = layout.serialize(n, columns)
    assert payload.shape == (n, layout.size)
    for i in range(n):
        values = {k: v[i] for k, v in columns.items() if k != 'header.stamp'}
        stamp = int(columns['header.stamp'][i])
        values['header.stamp.sec'] = stamp // 10**9
        values['header.stamp.nanosec'] = stamp % 10**9
        # float32 fields (BatteryState): the reference gets the value rounded as CDR stores it
        values = {
            k: np.float32(v) if layout.fields[k].dtype == np.dtype('<f4') else v
            for k, v in values.items()
        }
        expected = bytes(
            typestore.serialize_cdr(_message(typestore, msgtype, '', values, constants), msgtype)
        )
        assert payload[i].tobytes() == expected


def test_unknown_field_and_unsupported_constant_are_refused(typestore):
    layout = FixedLayout(typestore, 'fcev_msgs/msg/Site1Coupling')
    with pytest.raises(BagWriterError, match="no primitive field 'torque'"):
        layout.serialize(1, {'torque': [1.0]})
    with pytest.raises(BagWriterError, match='unknown constant'):
        FixedLayout(typestore, 'fcev_msgs/msg/Site1Coupling', {'colour': 'red'})
    with pytest.raises(BagWriterError, match='must stay empty'):
        FixedLayout(typestore, 'sensor_msgs/msg/BatteryState', {'cell_voltage': [3.7]})


def _write_two_topics(path, ts, n=5000):
    layout = FixedLayout(ts, 'fcev_msgs/msg/VehicleState')
    t = np.arange(n, dtype=np.int64) * 100_000_000
    speed = np.linspace(0.0, 30.0, n)
    diag_t = np.arange(0, n, 10, dtype=np.int64) * 100_000_000
    D = ts.types['diagnostic_msgs/msg/DiagnosticArray']
    H = ts.types['std_msgs/msg/Header']
    T = ts.types['builtin_interfaces/msg/Time']
    diags = [
        bytes(
            ts.serialize_cdr(
                D(header=H(stamp=T(sec=int(s // 10**9), nanosec=0), frame_id=''), status=[]),
                'diagnostic_msgs/msg/DiagnosticArray',
            )
        )
        for s in diag_t
    ]
    with BagWriter(path, ts, chunk_bytes=64 * 1024, custom_data={'fcev.run_id': 'x'}) as bag:
        bag.add_topic('/site2/vehicle/state', 'fcev_msgs/msg/VehicleState')
        bag.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
        bag.write_fixed(
            '/site2/vehicle/state',
            t[: n // 2],
            layout.serialize(n // 2, {'header.stamp': t[: n // 2], 'speed': speed[: n // 2]}),
        )
        bag.write_fixed(
            '/site2/vehicle/state',
            t[n // 2 :],
            layout.serialize(n - n // 2, {'header.stamp': t[n // 2 :], 'speed': speed[n // 2 :]}),
        )
        bag.write_serialized('/diagnostics', diag_t, diags)
    return t, speed, diag_t


def test_bag_reads_back_with_anyreader_in_time_order(tmp_path, typestore):
    from rosbags.highlevel import AnyReader

    path = tmp_path / 'bag'
    t, speed, diag_t = _write_two_topics(path, typestore)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == t.size + diag_t.size
    assert meta['relative_file_paths'] == ['bag_0.mcap']
    assert meta['duration']['nanoseconds'] == int(t[-1] - t[0])
    assert meta['custom_data'] == {'fcev.run_id': 'x'}
    with AnyReader([path], default_typestore=typestore) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {'/site2/vehicle/state': t.size, '/diagnostics': diag_t.size}
        stamps, speeds, previous = [], [], -1
        for conn, log_time, raw in reader.messages():
            assert log_time >= previous  # chunks of both topics merge in log-time order
            previous = log_time
            if conn.topic == '/site2/vehicle/state':
                msg = reader.deserialize(raw, conn.msgtype)
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                speeds.append(msg.speed)
                assert log_time == stamps[-1]
    assert_array_equal(stamps, t)
    assert_array_equal(speeds, speed)


def test_failed_write_leaves_no_bag_and_bad_input_is_refused(tmp_path, typestore):
    layout = FixedLayout(typestore, 'fcev_msgs/msg/VehicleState')
    path = tmp_path / 'bag'
    with pytest.raises(BagWriterError, match='non-decreasing'), BagWriter(path, typestore) as bag:
        bag.add_topic('/site2/vehicle/state', 'fcev_msgs/msg/VehicleState')
        bag.write_fixed('/site2/vehicle/state', [2, 1], layout.serialize(2, {}))
    assert not path.exists()
    path.mkdir()
    with pytest.raises(BagWriterError, match='exists already'):
        BagWriter(path, typestore)

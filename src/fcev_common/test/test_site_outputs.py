# SPDX-License-Identifier: Apache-2.0
"""The site nodes' shared wiring, its pure parts: state-message fields, parameters, timing.

:data:`fcev_common.site_outputs.STATE_FIELDS` must name real output columns of the site
that publishes each state topic, and fill every field of its message (none left at the
default); :func:`fcev_common.site_node.link_timing_change` reports the link timing only
when a change touches it; the site parameter table keeps the order and the dynamic set
the nodes document.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcev_common.node_parameters import safe_state_parameter, site_node_parameters
from fcev_common.site_node import link_timing_change
from fcev_common.site_outputs import STATE_FIELDS, columns, filled
from fcev_msgs.msg import BatteryPower, DriverState, FuelCellState, MotorState, VehicleState
from fcev_site1.site import SITE1_OUTPUTS
from fcev_site2.site import SITE2_OUTPUTS

MESSAGES = {
    'fuel_cell': (FuelCellState, SITE1_OUTPUTS),
    'battery_power': (BatteryPower, SITE1_OUTPUTS),
    'driver': (DriverState, SITE1_OUTPUTS),
    'motor': (MotorState, SITE2_OUTPUTS),
    'vehicle': (VehicleState, SITE2_OUTPUTS),
}


@pytest.mark.parametrize('name', sorted(MESSAGES), ids=sorted(MESSAGES))
def test_each_state_message_field_is_filled_from_its_own_output_column(name):
    msg_type, outputs = MESSAGES[name]
    pairs = columns(STATE_FIELDS[name], outputs)
    # every field of the message but the header is carried
    assert {f for f, _ in pairs} == set(msg_type.get_fields_and_field_types()) - {'header'}
    y = np.arange(len(outputs), dtype=float) + 0.5  # column i holds i + 0.5
    msg = filled(msg_type, pairs, y, msg_type().header.stamp)
    for field, column in STATE_FIELDS[name].items():
        assert getattr(msg, field) == outputs.index(column) + 0.5, field


def test_a_column_the_site_does_not_output_is_refused_by_name():
    with pytest.raises(ValueError, match=r'field speed: output column .vehicle_speed.'):
        columns({'speed': 'vehicle_speed'}, SITE1_OUTPUTS)


def test_coupling_fields_name_their_own_columns():
    assert columns(('vehicle_speed', 'power_request'), SITE2_OUTPUTS) == (
        ('vehicle_speed', SITE2_OUTPUTS.index('vehicle_speed')),
        ('power_request', SITE2_OUTPUTS.index('power_request')),
    )


@pytest.mark.parametrize(
    'changes,expected',
    [
        ({'link.timeout_s': 0.8}, (0.8, 0.5)),
        ({'link.resume_s': 0.2}, (0.5, 0.2)),
        ({'safe_state.ramp_s': 2.0}, None),
    ],
    ids=['timeout', 'resume', 'other'],
)
def test_link_timing_is_reported_only_when_a_change_touches_it(changes, expected):
    values = {'link.timeout_s': 0.5, 'link.resume_s': 0.5, 'safe_state.ramp_s': 1.0, **changes}
    assert link_timing_change(changes, values) == expected


def test_a_site_table_has_the_documented_order_and_dynamic_set():
    ramp = safe_state_parameter('ramp_s', 1.0, 'ramp time [s].', (0.01, 60.0))
    assert (ramp.name, ramp.low, ramp.high, ramp.dynamic) == ('safe_state.ramp_s', 0.01, 60.0, True)
    assert ramp.description == 'Safe state: ramp time [s].'
    table = site_node_parameters('site1', ('default', 'fast'), ramp)
    names = [p.name for p in table]
    assert names[:6] == [
        'autostart',
        'preset',
        'step_period_s',
        'lockstep',
        'input_upstream',
        'coupling_reliability',
    ]
    assert names.index('diagnostics_period_s') < names.index('input_topic')
    assert names[-1] == 'safe_state.ramp_s'
    assert table[names.index('input_upstream')].default == 'observer_site1'
    assert {p.name for p in table if p.dynamic} == {
        'link.timeout_s',
        'link.resume_s',
        'safe_state.ramp_s',
    }

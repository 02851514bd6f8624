# SPDX-License-Identifier: Apache-2.0
"""Which site output column each field of the sites' state messages carries.

A site kernel writes one row of named output columns per step (``SITE1_OUTPUTS``,
``SITE2_OUTPUTS``); the site node publishes parts of that row as its model state
messages (:data:`fcev_common.contract.STATES`). :data:`STATE_FIELDS` is that mapping,
message field -> output column name, per state topic (by its name in ``STATES``);
``sensor_msgs/BatteryState`` is built by ``fcev_site1.site.battery_state_fields``
instead, and the coupling samples carry the columns named by their fields
(:func:`fcev_common.contract.sent_by`). :func:`columns` turns a mapping into column
indices once, :func:`filled` fills a message from a row at every step.

Pure: no ROS import (messages are passed in as classes).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ['STATE_FIELDS', 'columns', 'filled']

#: State topic (attribute of :data:`~fcev_common.contract.STATES`) -> message field ->
#: the site output column it carries.
STATE_FIELDS: dict[str, dict[str, str]] = {
    'fuel_cell': {
        'stack_voltage': 'fc_voltage',
        'current': 'fc_current',
        'power': 'fc_power',
        'power_command': 'fc_power_command',
        'h2_mass_flow': 'h2_mass_flow',
        'h2_consumed': 'h2_consumed',
        'efficiency': 'fc_efficiency',
    },
    'battery_power': {
        'power': 'bat_power',
        'current': 'bat_current',
        'temperature': 'bat_temperature',
    },
    'driver': {
        'reference_speed': 'reference_speed',
        'torque_demand': 'torque_demand',
        'feedback_speed': 'feedback_speed',
    },
    'motor': {
        'torque': 'motor_torque',
        'speed': 'motor_speed',
        'electrical_power': 'motor_electrical_power',
        'efficiency': 'motor_efficiency',
        'supply_power': 'supply_power',
        'bus_energy_error': 'bus_energy_error',
    },
    'vehicle': {
        'speed': 'vehicle_speed',
        'acceleration': 'acceleration',
        'distance': 'distance',
        'brake_force': 'brake_force',
    },
}


def columns(
    fields: Mapping[str, str] | Sequence[str], outputs: Sequence[str]
) -> tuple[tuple[str, int], ...]:
    """(message field, output column index) pairs.

    Parameters
    ----------
    fields : mapping of str to str, or sequence of str
        Message field -> output column name; a sequence names fields that are output
        columns of the same name (the coupling fields).
    outputs : sequence of str
        The site's output column names, in column order.

    Raises
    ------
    ValueError
        A column is not one of ``outputs`` (named in the message).
    """
    pairs = fields.items() if isinstance(fields, Mapping) else ((f, f) for f in fields)
    out = []
    for field, column in pairs:
        if column not in outputs:
            raise ValueError(f'field {field}: output column {column!r} is not one of {outputs}')
        out.append((field, outputs.index(column)))
    return tuple(out)


def filled(
    msg_type: type, pairs: Sequence[tuple[str, int]], y: np.ndarray, stamp: Any, **fixed: Any
) -> Any:
    """A ``msg_type`` with every field of ``pairs`` set from output row ``y`` (as float),
    the ``fixed`` fields as given and ``header.stamp`` = ``stamp``."""
    msg = msg_type(**{field: float(y[i]) for field, i in pairs}, **fixed)
    msg.header.stamp = stamp
    return msg

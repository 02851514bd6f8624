# SPDX-License-Identifier: Apache-2.0
from __future__ import annotations

import numpy as np
import pytest

from fcev_site2.params import load_site2_params
from fcev_site2.site import NO2, site2_step


@pytest.fixture(scope='session')
def default_params():
    return load_site2_params()


def _run_constant(params, speed_m_s, torque_nm, steps=1, source_w=0.0, dt=0.01):
    """Step one run from ``speed_m_s`` with a constant torque demand; returns (outputs, state)."""
    k = params.kernel()
    state = params.initial_state(1)
    state[0, 0] = speed_m_s
    out = np.zeros((1, NO2))
    torque = np.array([float(torque_nm)])
    source = np.array([float(source_w)])
    rows = np.zeros((steps, NO2))
    for i in range(steps):
        site2_step(k, state, torque, source, dt, out)
        rows[i] = out[0]
    return rows, state[0].copy()


@pytest.fixture(scope='session')
def run_constant():
    """``run_constant(params, speed_m_s, torque_nm, steps=1, source_w=0.0, dt=0.01)``."""
    return _run_constant

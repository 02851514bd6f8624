# SPDX-License-Identifier: Apache-2.0
"""Shared helpers of the fcev_observer tests (grid-face runs through the njit kernels, and
the ``fcev-lambda`` command line refusing bad input)."""

from __future__ import annotations

import numpy as np
import pytest

from fcev_observer.compensators import allocate_buffers, estimate_on_grid
from fcev_observer.lambda_cli import main as lambda_main
from fcev_observer.link import Channel, LinkConfig, delivery_order


def _run_grid(config, values, arrival_ns, dt_s, model=None):
    """Estimates ``est[k]`` (value used at step ``k``) of a compensator fed on the grid."""
    p = config.kernel(dt_s)
    buf = allocate_buffers(p, 1)
    values = np.asarray(values, dtype=float)
    model = np.full(values.size, np.nan) if model is None else np.asarray(model, dtype=float)
    out = np.empty(values.size)
    return estimate_on_grid(
        p,
        buf,
        0,
        values,
        arrival_ns,
        delivery_order(arrival_ns),
        int(round(dt_s * 1e9)),
        0,
        model,
        out,
    )


def _constant_arrivals(n, dt_s, delay_s):
    """Arrivals [ns] of a constant-delay link for samples stamped ``k*dt``."""
    return Channel(LinkConfig.from_dict({'model': 'constant', 'delay_s': delay_s})).schedule(
        n, int(round(dt_s * 1e9))
    )


@pytest.fixture(scope='session')
def run_grid():
    """``(config, values, arrival_ns, dt_s, model=None) -> estimates`` on the step grid."""
    return _run_grid


@pytest.fixture(scope='session')
def constant_arrivals():
    """``(n, dt_s, delay_s) -> arrival_ns`` of a constant-delay link."""
    return _constant_arrivals


@pytest.fixture
def lambda_cli_error(capsys, tmp_path, monkeypatch):
    """``argv -> message``: ``fcev-lambda`` run in an empty directory must exit with code 2;
    returns what it wrote to stderr (stripped)."""
    monkeypatch.chdir(tmp_path)

    def run(argv):
        with pytest.raises(SystemExit) as info:
            lambda_main(argv)
        assert info.value.code == 2
        return capsys.readouterr().err.strip()

    return run

# SPDX-License-Identifier: Apache-2.0
"""Shared pytest fixtures: DDS isolation for every test that starts ROS processes."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest

# Discovery never leaves the host, whatever the caller's environment says.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')

# Each test that starts DDS gets a domain of its own, so tests never see each
# other's nodes. Valid domain ids on Linux are 0..101 for the default port map.
_DOMAINS = itertools.cycle(range(1 + os.getpid() % 60, 102))


def _ros_env(log_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(next(_DOMAINS))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture(scope='session')
def ros_env_factory():
    """Callable ``(log_dir) -> env`` giving a fresh DDS domain for a group of processes."""
    return _ros_env


@pytest.fixture
def ros_env(tmp_path):
    """Environment for ROS subprocesses: own domain, localhost discovery, own log dir."""
    return _ros_env(tmp_path / 'ros_log')

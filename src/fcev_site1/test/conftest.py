# SPDX-License-Identifier: Apache-2.0
"""Shared fixtures of the site-1 tests."""

from __future__ import annotations

import pytest

from fcev_site1.site import load_site1_params


@pytest.fixture(scope='session')
def params():
    """Default-preset site-1 parameters."""
    return load_site1_params()

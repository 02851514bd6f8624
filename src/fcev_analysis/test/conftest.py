"""Shared synthetic results directories (short runs, written once per session)."""

from __future__ import annotations

import pytest

from fcev_analysis import synthetic

SMALL = [
    synthetic.SyntheticRun('d0_none', 0.0, 'none'),
    synthetic.SyntheticRun('d250_none', 0.25, 'none'),
    synthetic.SyntheticRun('d250_sliding_l1', 0.25, 'sliding', 1.0),
    synthetic.SyntheticRun('d400_none', 0.4, 'none'),
    synthetic.SyntheticRun('d400_sliding_l0.5', 0.4, 'sliding', 0.5),
]


@pytest.fixture(scope='session')
def results(tmp_path_factory):
    """Five runs, 240 s at 0.1 s, seed 1."""
    return synthetic.write_results(tmp_path_factory.mktemp('res') / 'results', SMALL, duration_s=240.0, seed=1)


@pytest.fixture(scope='session')
def other_cycle(tmp_path_factory):
    """A reference run of another drive cycle (seed 2), same duration."""
    return synthetic.write_results(tmp_path_factory.mktemp('res2') / 'results', SMALL[:1], duration_s=240.0, seed=2)


@pytest.fixture(scope='session')
def shorter(tmp_path_factory):
    """A reference run of 200 s instead of 240 s."""
    return synthetic.write_results(tmp_path_factory.mktemp('res3') / 'results', SMALL[:2], duration_s=200.0, seed=1)

# SPDX-License-Identifier: Apache-2.0
"""WLTC class 3b data checks and CSV cycle validation."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fcev_site1.cycle import WLTC_CLASS3B_PHASES, load_cycle, load_cycle_csv, wltc_class3b
from fcev_site1.errors import CycleError, ParameterError

# UN GTR No. 15, Annex 1: phase distances of class 3b [km]
PHASE_KM = {'low': 3.095, 'medium': 4.756, 'high': 7.162, 'extra_high': 8.254}


def test_wltc_sampling_and_duration():
    c = wltc_class3b()
    assert c.time_s.size == 1801
    assert_allclose(c.time_s, np.arange(1801.0))
    assert c.duration_s == 1800.0
    assert c.speed_mps[0] == 0.0 and c.speed_mps[-1] == 0.0


def test_wltc_phases():
    durations = [b - a for _, a, b in WLTC_CLASS3B_PHASES]
    assert durations == [589.0, 433.0, 455.0, 323.0]
    assert WLTC_CLASS3B_PHASES[-1][2] == 1800.0
    c = wltc_class3b()
    # every phase starts and ends at standstill
    for _, a, b in WLTC_CLASS3B_PHASES:
        assert c.speed_at(a) == 0.0 and c.speed_at(b) == 0.0


@pytest.mark.parametrize('phase', list(PHASE_KM))
def test_wltc_phase_distance(phase):
    got_km = wltc_class3b().phase_distances_m()[phase] / 1000.0
    assert_allclose(got_km, PHASE_KM[phase], rtol=2e-3)


def test_wltc_total_distance_and_max_speed():
    c = wltc_class3b()
    assert_allclose(c.distance_m() / 1000.0, 23.27, atol=0.01)
    assert_allclose(c.max_speed_mps * 3.6, 131.3, atol=1e-9)
    # per-phase maxima of the GTR table [km/h]
    maxima = [c.speed_mps[int(a) : int(b) + 1].max() * 3.6 for _, a, b in WLTC_CLASS3B_PHASES]
    assert_allclose(maxima, [56.5, 76.6, 97.4, 131.3], atol=1e-9)


def test_on_grid_interpolates_and_keeps_distance():
    c = wltc_class3b()
    t, v = c.on_grid(0.1)
    assert t.size == 18001
    assert_allclose(t[-1], 1800.0)
    assert_allclose(v[::10], c.speed_mps, atol=1e-12)
    assert_allclose(v[5], 0.5 * (c.speed_mps[0] + c.speed_mps[1]))
    assert_allclose(np.trapezoid(v, t), c.distance_m(), rtol=1e-12)


def test_on_grid_rejects_bad_step():
    with pytest.raises(ParameterError, match=r'dt_s = -0.1: must be a number in \(0, 1800\] \[s\]'):
        wltc_class3b().on_grid(-0.1)


def test_load_cycle_by_name_and_path(tmp_path):
    assert load_cycle('wltc_class3b').name == 'wltc_class3b'
    f = tmp_path / 'ramp.csv'
    f.write_text('# ramp\ntime_s,speed_kmh\n0,0\n10,36\n20,36\n')
    c = load_cycle(f)
    assert c.name == 'ramp'
    assert_allclose(c.distance_m(), 50.0 + 100.0)
    t, v = c.on_grid(0.5)
    assert_allclose(v[t == 5.0], 5.0)


@pytest.mark.parametrize(
    ('body', 'line', 'reason'),
    [
        ('time_s,speed_kmh\n0,0\n1,5\n1,6\n', 4, 'does not increase'),
        ('0,0\n1,-2\n', 2, 'must be >= 0'),
        ('time_s,speed_kmh\n0,0\n1,5,3\n', 3, '2 comma-separated columns'),
        ('time_s,speed_kmh\n0,0\nx,5\n', 3, 'not a number'),
        ('0,0\n1,nan\n', 2, 'finite'),
    ],
)
def test_csv_errors_name_file_and_line(tmp_path, body, line, reason):
    f = tmp_path / 'bad.csv'
    f.write_text(body)
    with pytest.raises(CycleError, match=reason) as info:
        load_cycle_csv(f)
    assert str(info.value).startswith(f'{f}:{line}: ')
    assert info.value.line == line


def test_csv_missing_file(tmp_path):
    with pytest.raises(CycleError, match='cannot read'):
        load_cycle_csv(tmp_path / 'missing.csv')

# SPDX-License-Identifier: Apache-2.0
"""Summary of findings: dominant oscillation, best compensator, run flags, transparency verdicts.

Pure functions on hand-made rows and series: each rule is checked just inside and just
outside its threshold, and the oscillation measure against sines of known amplitude.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcev_analysis import findings
from fcev_analysis.energy import EnergyRow
from fcev_analysis.findings import (
    ENERGY_REL_TOL,
    OSCILLATION_POWER_SHARE,
    OSCILLATION_RMS_FRACTION,
    P_N_LARGE,
    SOC_ABS_TOL,
    Oscillation,
    dominant_oscillation,
    oscillation,
    summarize,
)
from fcev_analysis.indicators import IndicatorRow
from fcev_analysis.transparency import ALPHA, DunnPair, TransparencyResult

STEP_S = 0.1
TIME_S = np.arange(0.0, 600.0, STEP_S)


def _cycle() -> np.ndarray:
    """A drive-cycle-like battery power [W]: slow trips below 0.02 Hz, mean 5 kW."""
    t = TIME_S
    return 5e3 + 12e3 * np.sin(2 * np.pi * t / 120) + 6e3 * np.sin(2 * np.pi * t / 55 + 1.0)


@pytest.mark.parametrize(
    ('freq_hz', 'amp'),
    [(0.3, 1000.0), (0.12, 50.0), (1.7, 5000.0)],
    ids=['0.3Hz-1kW', '0.12Hz-50W', '1.7Hz-5kW'],
)
def test_a_sine_on_a_slow_cycle_is_found_at_its_frequency_with_its_rms(freq_hz, amp):
    series = _cycle() + amp * np.sin(2 * np.pi * freq_hz * TIME_S)
    f0, rms, share = dominant_oscillation(series, STEP_S)
    assert f0 == pytest.approx(freq_hz, abs=1.0 / TIME_S[-1])
    # The window's leakage stays inside the band: the RMS of a sine, A / sqrt(2), within 2 %.
    assert rms == pytest.approx(amp / math.sqrt(2), rel=0.02)
    # Its share of the whole series' power (mean removed): A^2/2 over that plus the cycle's.
    cycle = _cycle()
    expected = (amp**2 / 2) / (amp**2 / 2 + np.var(cycle))
    assert share == pytest.approx(expected, rel=0.03)


def test_a_late_copy_of_the_cycle_is_not_oscillating_and_a_ringing_loop_is():
    ref = _cycle()
    rms_ref = np.sqrt(np.mean(ref**2))
    late = np.interp(TIME_S - 2.0, TIME_S, ref)  # a stable loop two seconds late
    ringing = ref + 0.8 * rms_ref * np.sin(2 * np.pi * 0.3 * TIME_S)
    lag = oscillation('late', late, ref, STEP_S)
    assert lag.rms_fraction < 0.1 * OSCILLATION_RMS_FRACTION
    assert not lag.flagged
    ring = oscillation('ringing', ringing, ref, STEP_S)
    assert ring.frequency_hz == pytest.approx(0.3, abs=1.0 / TIME_S[-1])
    assert ring.rms_fraction == pytest.approx(0.8 / math.sqrt(2), rel=0.02)
    assert ring.power_share > 0.95
    assert ring.flagged


def test_a_large_broadband_deviation_is_not_an_oscillation():
    """Noise as large as the signal, spread over all frequencies, has no dominant oscillation.

    White noise puts ``(r - 1/r) f_0 / f_Nyquist`` of its power in the band around ``f_0``:
    at most about 0.36 on a 10 Hz grid (``f_0`` near 4 Hz), below the share the rule needs.
    """
    ref = _cycle()
    noisy = ref + np.random.default_rng(1).normal(0.0, np.sqrt(np.mean(ref**2)), len(ref))
    osc = oscillation('noisy', noisy, ref, STEP_S)
    assert osc.power_share < 0.8 * OSCILLATION_POWER_SHARE
    assert not osc.flagged


@pytest.mark.parametrize('series', [np.full(100, 3.0), np.zeros(3)], ids=['constant', 'too-short'])
def test_a_series_without_oscillation_has_no_frequency_and_zero_rms(series):
    f0, rms, share = dominant_oscillation(series, STEP_S)
    assert math.isnan(f0)
    assert rms == share == 0.0


def test_the_reference_against_itself_has_zero_oscillation():
    ref = _cycle()
    assert oscillation('ref', ref, ref, STEP_S).rms_fraction == 0.0


@pytest.mark.parametrize(
    ('kwargs', 'name'),
    [
        ({'step_s': 0.0}, 'step_s'),
        ({'step_s': math.nan}, 'step_s'),
        ({'step_s': 0.1, 'band_ratio': 1.0}, 'band_ratio'),
    ],
    ids=['zero-step', 'nan-step', 'band-ratio-1'],
)
def test_bad_parameters_of_the_oscillation_measure_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        dominant_oscillation(np.ones(10), **kwargs)


SIGNALS = ('vehicle_speed', 'battery_power')


def _ind(run: tuple[str, str, str], p_n: dict[str, float]) -> list[IndicatorRow]:
    """``p_n`` rows of ``run`` (id, delay, config), one per signal."""
    return [IndicatorRow(*run, s, 1.0, p_n[s], '-') for s in SIGNALS]


def _energy(
    run: tuple[str, str, str], source_kj: float = 100.0, soc: float = 0.5, h2_g: float = 10.0
) -> EnergyRow:
    """Energy figures of ``run`` (id, delay, config): ``source_kj`` from the sources, half
    from each, over 1 km."""
    return EnergyRow(*run, h2_g, source_kj / 2, source_kj / 2, source_kj, soc, 1000.0, 1.0)


def _summary(indicators=(), energy=(), osc=(), transparency=()):  # noqa: ANN001, ANN202
    return summarize(
        list(indicators),
        [_energy(('ref', '0 ms', 'none')), *energy],
        list(osc),
        list(transparency),
        'ref',
    )


def test_none_is_best_when_every_compensator_has_p_n_above_one_and_a_compensator_when_below():
    rows = (
        _ind(('n', '250 ms', 'none'), {'vehicle_speed': 1.0, 'battery_power': 1.0})
        + _ind(('a', '250 ms', 'sliding λ=1'), {'vehicle_speed': 0.4, 'battery_power': 1.3})
        + _ind(('b', '250 ms', 'sliding λ=2'), {'vehicle_speed': 0.6, 'battery_power': 1.1})
    )
    best = {b.signal: (b.config, b.p_n) for b in _summary(rows).best}
    assert best == {'vehicle_speed': ('sliding λ=1', 0.4), 'battery_power': ('none', 1.0)}


def test_a_nan_p_n_is_never_best_and_a_signal_with_only_nan_reads_n_a():
    rows = _ind(('n', '250 ms', 'none'), {'vehicle_speed': math.nan, 'battery_power': 1.0}) + _ind(
        ('a', '250 ms', 'sliding λ=1'), {'vehicle_speed': math.nan, 'battery_power': math.nan}
    )
    best = {b.signal: b.config for b in _summary(rows).best}
    assert best == {'vehicle_speed': 'n/a', 'battery_power': 'none'}


def test_the_best_table_has_one_row_per_delay_in_indicator_order():
    rows = (
        _ind(('n5', '500 ms', 'none'), {'vehicle_speed': 1.0, 'battery_power': 1.0})
        + _ind(('n2', '250 ms', 'none'), {'vehicle_speed': 1.0, 'battery_power': 1.0})
        + _ind(('a2', '250 ms', 'sliding λ=1'), {'vehicle_speed': 0.25, 'battery_power': 2.0})
    )
    header, body = _summary(rows).best_table()
    assert header == ['delay', *SIGNALS]
    assert body == [
        ['500 ms', 'none (1)', 'none (1)'],
        ['250 ms', 'sliding λ=1 (0.25)', 'none (1)'],
    ]


EPS = 1e-3


@pytest.mark.parametrize(
    ('case', 'flag', 'hit'),
    [
        ({'source_kj': 100.0 * (1 + ENERGY_REL_TOL + EPS)}, 'energy', True),
        ({'source_kj': 100.0 * (1 - ENERGY_REL_TOL - EPS)}, 'energy', True),
        ({'source_kj': 100.0 * (1 + ENERGY_REL_TOL - EPS)}, 'energy', False),
        ({'soc': 0.5 - SOC_ABS_TOL - EPS}, 'SOC', True),
        ({'soc': 0.5 + SOC_ABS_TOL - EPS}, 'SOC', False),
        ({'p_n': P_N_LARGE + EPS}, 'p_n large', True),
        ({'p_n': P_N_LARGE - EPS}, 'p_n large', False),
        ({'osc': OSCILLATION_RMS_FRACTION + EPS}, 'oscillating', True),
        ({'osc': OSCILLATION_RMS_FRACTION - EPS}, 'oscillating', False),
        ({'osc': 3.0, 'share': OSCILLATION_POWER_SHARE - EPS}, 'oscillating', False),
    ],
    ids=[
        'energy-up',
        'energy-down',
        'energy-inside',
        'soc-low',
        'soc-inside',
        'pn-above',
        'pn-below',
        'osc-above',
        'osc-below',
        'osc-large-but-broadband',
    ],
)
def test_each_rule_flags_a_run_just_outside_its_threshold_and_not_just_inside(case, flag, hit):
    p_n = case.get('p_n', 1.0)
    run = ('a', '250 ms', 'sliding λ=1')
    energy = _energy(run, case.get('source_kj', 100.0), case.get('soc', 0.5))
    osc = Oscillation('a', 0.3, 1.0, case.get('osc', 0.0), case.get('share', 0.9))
    result = _summary(
        _ind(run, {'vehicle_speed': 0.5, 'battery_power': p_n}),
        [energy],
        [osc],
    )
    (check,) = result.checks
    assert (flag in check.flags) is hit
    assert set(check.flags) <= {flag}
    assert bool(result.flag_lines()) is hit


def test_a_flagged_run_is_described_with_its_measured_values_and_its_state():
    run = ('a', '500 ms', 'sliding λ=1')
    energy = _energy(run, 232.0, 0.13, 11.0)
    result = _summary(
        _ind(run, {'vehicle_speed': 1.7, 'battery_power': 7.9}),
        [energy],
        [Oscillation('a', 0.26, 1.0, 2.7, 0.8)],
    )
    (check,) = result.checks
    assert check.flags == ('oscillating', 'p_n large', 'energy', 'SOC')
    assert check.unstable and check.far_off
    assert check.source_energy_rel == pytest.approx(1.32)
    assert check.hydrogen_rel == pytest.approx(0.1)
    assert check.soc_diff == pytest.approx(-0.37)
    assert (check.max_p_n, check.max_p_n_signal) == (7.9, 'battery_power')
    (line,) = result.flag_lines()
    assert line.startswith('a (500 ms, sliding λ=1): unstable and far off: oscillating at 0.26 Hz')
    for text in ('p_n 7.9 on battery_power', 'source energy +132.0 %', 'final SOC -0.370'):
        assert text in line


def _pair(a: str, b: str, p_adj: float) -> DunnPair:
    return DunnPair(a, b, 1.0, 2.0, -1.0, 1.0, -1.0, p_adj, p_adj, '', 0.1, 0.1)


def _kw(p: float, variant: str, pairs: tuple[DunnPair, ...]) -> TransparencyResult:
    return TransparencyResult(
        'battery_power', 'study', variant, ('x', 'y', 'z'), (9, 9, 9), 1, 1.0, p, 0.1, pairs
    )


def test_transparency_verdict_lists_the_dunn_pairs_at_alpha_only_when_kruskal_wallis_rejects():
    pairs = (_pair('x', 'y', ALPHA / 2), _pair('x', 'z', ALPHA), _pair('y', 'z', 2 * ALPHA))
    result = _summary(
        transparency=[_kw(ALPHA / 10, 'all samples', pairs), _kw(0.5, 'thinned', pairs)]
    )
    rejected, kept = result.verdicts
    assert rejected.differ and rejected.pairs == (('x', 'y'), ('x', 'z'))
    assert not kept.differ and kept.pairs == ()
    (line,) = result.verdict_lines()
    assert line.startswith(
        'study set, battery_power: thinned: no difference (Kruskal-Wallis p = 0.5); '
        'all samples: groups differ'
    )
    assert line.endswith('x ≠ y, x ≠ z.')


def test_the_rules_state_every_threshold():
    text = ' '.join(_summary().rule_lines())
    for value in (
        f'{P_N_LARGE:g}',
        f'{100 * ENERGY_REL_TOL:g} %',
        f'{SOC_ABS_TOL:g}',
        f'{OSCILLATION_RMS_FRACTION:g}',
        f'{findings.OSCILLATION_MIN_HZ:g} Hz',
        f'{ALPHA:g}',
    ):
        assert value in text


def test_an_unknown_reference_is_refused_by_name():
    with pytest.raises(ValueError, match='reference'):
        summarize([], [_energy(('a', '0 ms', 'none'))], [], [], 'missing')

# SPDX-License-Identifier: Apache-2.0
"""Every cell of the study's Tables 5-15 beside ours, with the reason and the evidence.

The cells, the verdict rules and the readings behind the explanations (the study's
sampling step, its hydrogen unit) are stated in :mod:`fcev_analysis.study`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .runs import SIGNALS
from .study_cells import CellPlace, format_value, judged_cell, missing_cell
from .study_file import ENERGY_QUANTITIES, PAIR_COLUMNS, STUDY_CYCLE_S, parse_group
from .study_hydrogen import HYDROGEN_G_PER_UNIT, hydrogen_reading
from .study_ours import implied_samples, pair_statistics, tukey_p
from .transparency import ALPHA

if TYPE_CHECKING:
    from collections.abc import Mapping

    from .study_cells import StudyCell
    from .study_file import StudyTables
    from .study_ours import OurResults, PairStatistics

__all__ = [
    'DRIVING_COUPLING',
    'ENERGY_AGREE_REL',
    'MEAN_DIFF_AGREE_SE',
    'P_N_AGREE_ABS',
    'SE_AGREE_REL',
    'energy_cells',
    'p_n_cells',
    'transparency_cells',
]

#: ``p_n`` cells agree when ours is within this of the study's [-] (the study prints two
#: decimals; 0.05 is five times its last digit).
P_N_AGREE_ABS = 0.05
#: Mean differences agree within this many standard errors of their difference [-].
MEAN_DIFF_AGREE_SE = 2.0
#: Standard errors agree within this relative difference [-].
SE_AGREE_REL = 0.10
#: Energy and hydrogen cells agree within this relative difference [-] (the findings'
#: ``ENERGY_REL_TOL`` for a run far off in energy).
ENERGY_AGREE_REL = 0.05

#: The coupling field that drives each compared signal at the receiving site: site 1's
#: driver follows the vehicle speed it receives, its energy management the power request;
#: site 2's motors follow the torque demand (docs/models.md).
DRIVING_COUPLING = {
    'vehicle_speed': 'vehicle_speed',
    'fuel_cell_power': 'power_request',
    'battery_power': 'power_request',
    'motor_torque': 'torque_demand',
}


def p_n_cells(study: StudyTables, ours: OurResults, span_ok: bool) -> list[StudyCell]:
    """Tables 5-8: ``p_n`` of every signal, row λ, column delay."""
    cells = []
    for t, signal in enumerate(SIGNALS):
        for i, lam in enumerate(study.lambdas):
            for j, delay in enumerate(study.delays_ms):
                place = CellPlace(
                    f'Table {5 + t}', f'p_n {signal}', f'sliding λ={lam:g}', f'{delay:g} ms', '-'
                )
                value = float(study.p_n[signal][i, j])
                run = ours.run(delay, 'sliding', lam)
                if run is None:
                    why = f'no sliding run with λ = {lam:g} at {delay:g} ms in this directory'
                    cells.append(missing_cell(place, value, why, '', span_ok))
                    continue
                rid = run.spec.run_id
                mine = ours.p_n.get((rid, signal), float('nan'))
                agree = abs(mine - value) <= P_N_AGREE_ABS
                reason, why = _p_n_reason(study, ours, signal, rid, mine, value, lam, j)
                if agree and span_ok:
                    why = f'within ±{P_N_AGREE_ABS:g}; {why}'
                cells.append(judged_cell(place, mine, value, agree, reason, why, rid, span_ok))
    return cells


def _p_n_reason(
    study: StudyTables,
    ours: OurResults,
    signal: str,
    rid: str,
    mine: float,
    value: float,
    lam: float,
    j: int,
) -> tuple[str, str]:
    """Category and evidence of one p_n cell (rules in the order they are tried)."""
    delay = study.delays_ms[j]
    parts = []
    flag = ours.flagged(rid)
    oscillates = 'oscillates' in flag
    if oscillates:
        parts.append(
            f'{flag}, although λ·t_d = {lam * delay / 1000:.2f} lies in the observer '
            "error system's stable range (below π/2): the loop around the observer is "
            'unstable, not the observer alone'
        )
    elif mine > 1 >= value:
        parts.append(
            'our observer makes this signal worse than no compensation (p_n > 1), the '
            "study's does not"
        )
    elif mine < value:
        parts.append("our observer brings the signal closer to the reference than the study's")
    else:
        parts.append("our observer helps this signal less than the study's")
    coupling = DRIVING_COUPLING[signal]
    plain = ours.run(delay, 'none')
    fid = ours.fidelity.get(rid)
    fid0 = ours.fidelity.get(plain.spec.run_id) if plain is not None else None
    if fid is not None and fid0 is not None:
        parts.append(
            f'reference-free coupling error of {coupling} (normalised RMS): '
            f'{fid.nrms[coupling]:.3f} with the observer, {fid0.nrms[coupling]:.3f} '
            'without'
        )
    column = study.p_n[signal][:, j]
    constant = len(column) > 1 and np.ptp(column) == 0
    if constant:
        mine_col = [
            ours.p_n.get((r.spec.run_id, signal), float('nan'))
            for r in (ours.run(delay, 'sliding', x) for x in study.lambdas)
            if r is not None
        ]
        parts.append(
            f"the study's p_n is {value:.2f} for every λ at {delay:g} ms, although the "
            f'gain shapes the estimate; ours spans {min(mine_col):.2f} to '
            f'{max(mine_col):.2f}'
        )
    elif abs(value - 1.0) <= 0.01:
        parts.append(
            f"the study's {value:.2f} says its observer left the signal as it was "
            'without compensation'
        )
    if oscillates:
        reason = 'our closed loop oscillates'
    elif constant:
        reason = 'study value independent of λ'
    elif mine > 1 >= value:
        reason = 'our observer worsens the signal'
    else:
        reason = 'our observer helps more' if mine < value else 'our observer helps less'
    return reason, '; '.join(parts) + '.'


def _change_percent(value: float, base: float) -> float:
    """``100 (value / base - 1)`` [%], NaN where the base is 0 (a run that did not move)."""
    return 100.0 * (value / base - 1.0) if base != 0 else float('nan')


def transparency_cells(study: StudyTables, ours: OurResults, span_ok: bool) -> list[StudyCell]:
    """Tables 9-12: mean difference, standard error and p of every pair of the group set."""
    pstats = pair_statistics(study, ours)
    n_study = implied_samples(study, pstats)
    cells = []
    for t, signal in enumerate(SIGNALS):
        table = f'Table {9 + t}'
        st = pstats.get(signal)
        label = f'{signal}: {{}} (observer λ = {study.transparency_lambda:g} 1/s)'
        for pair, published in study.transparency[signal].items():
            places = {
                col: CellPlace(
                    table, label.format(col), pair, col, '-' if col == 'p' else SIGNALS[signal][2]
                )
                for col in PAIR_COLUMNS
            }
            missing = [g for g in pair.split('-') if st is None or g not in st.means]
            if missing:
                why = f'no run for group {missing[0]} in this directory'
                cells += [
                    missing_cell(places[col], value, why, '', span_ok)
                    for col, value in zip(PAIR_COLUMNS, published, strict=True)
                ]
                continue
            cells += _pair_cells(study, ours, st, signal, pair, n_study, span_ok, places)
    return cells


def _pair_cells(
    study: StudyTables,
    ours: OurResults,
    st: PairStatistics,
    signal: str,
    pair: str,
    n_study: float,
    span_ok: bool,
    places: Mapping[str, CellPlace],
) -> list[StudyCell]:
    """The three cells of one pair at ``places`` (by column): mean difference, standard
    error, p (module notes of :mod:`fcev_analysis.study`)."""
    s_diff, s_se, s_p = study.transparency[signal][pair]
    unit = SIGNALS[signal][2]
    span = ours.runset.span_s[1] - ours.runset.span_s[0]
    a, b = pair.split('-')
    diff, se = st.pair(a, b)
    s_p_ours = math.sqrt(st.mse)
    runs = f'{st.runs[a]} vs {st.runs[b]}'
    flags = [f for f in (ours.flagged(st.runs[g]) for g in (a, b)) if f]
    if not se > 0:
        why = f'our {signal} has no spread in {runs} (e.g. a car at rest): no test to compare'
        return [
            missing_cell(places[col], value, why, runs, span_ok)
            for col, value in zip(PAIR_COLUMNS, (s_diff, s_se, s_p), strict=True)
        ]
    cells = []

    # mean difference
    agree = abs(diff - s_diff) <= MEAN_DIFF_AGREE_SE * math.hypot(se, s_se)
    parts = [f'our group means {st.means[a]:.4g} ({a}) and {st.means[b]:.4g} ({b}) {unit}']
    reason = 'model difference'
    if unit == 'W':
        parts.append(
            f'a mean power difference is an energy difference over the cycle: ours × '
            f"{span:.0f} s = {diff * span / 1000:.4g} kJ, the study's × "
            f'{STUDY_CYCLE_S:g} s = {s_diff * STUDY_CYCLE_S / 1000:.4g} kJ'
        )
        check = _study_energy_check(study, signal, a, b, s_diff)
        if check is not None:
            parts.append(check[1])
            if check[0]:
                reason = 'study inconsistent with its energy tables'
    repeat = _repeated_in_study(study, signal, pair, 0)
    if repeat:
        parts.append(repeat)
        reason = 'study repeats another table'
    parts += flags
    if any('oscillates' in f for f in flags):
        reason = 'our closed loop oscillates'
    why = (
        (
            f'within {MEAN_DIFF_AGREE_SE:g} standard errors of the difference '
            f'({MEAN_DIFF_AGREE_SE * math.hypot(se, s_se):.3g} {unit}); '
            if agree and span_ok
            else ''
        )
        + '; '.join(parts)
        + '.'
    )
    cells.append(
        judged_cell(places['mean difference'], diff, s_diff, agree, reason, why, runs, span_ok)
    )

    # standard error
    agree = abs(se - s_se) <= SE_AGREE_REL * s_se
    parts = [
        f'SE = s_p·sqrt(1/n_a + 1/n_b): ours s_p = {s_p_ours:.4g} {unit}, n = '
        f'{st.sizes[a]} samples per group on our {ours.runset.period_s:g} s grid'
    ]
    reason = 'model difference'
    if math.isfinite(n_study):
        if signal == 'vehicle_speed':
            reason = 'sampling step'
            parts.append(
                f"the drive cycle fixes the speed's spread, so the study's SE means "
                f'n ≈ {n_study:.0f} samples per group, a step of '
                f'{STUDY_CYCLE_S / n_study:.3g} s over {STUDY_CYCLE_S:g} s'
            )
        else:
            s_study = s_se * math.sqrt(n_study / 2.0)
            reason = 'sampling step and signal spread'
            parts.append(
                f"at the study's n ≈ {n_study:.0f} (from its speed SE) its SE means "
                f's_p = {s_study:.4g} {unit}, ours is {s_p_ours:.4g} {unit} '
                f'({100 * (s_p_ours / s_study - 1):+.0f} %): the signal spreads '
                'differently in the two models'
            )
    why = (
        (f'within {100 * SE_AGREE_REL:g} %; ' if agree and span_ok else '') + '; '.join(parts) + '.'
    )
    cells.append(judged_cell(places['standard error'], se, s_se, agree, reason, why, runs, span_ok))

    # p
    p = tukey_p(diff, se, st.k, st.df)
    agree = (p < ALPHA) == (s_p < ALPHA)
    k_study = len(study.groups)
    ratio = abs(s_diff) / s_se if s_se else math.inf
    parts = [
        f"Tukey's HSD on the study's own mean difference and SE (k = {k_study}) gives "
        f'p = {tukey_p(s_diff, s_se, k_study, math.inf):.4f}, the published {s_p:.3f}',
        f"|difference|/SE: ours {abs(diff) / se:.2f}, the study's {ratio:.2f}",
    ]
    reason = 'model difference'
    if math.isfinite(n_study):
        p_at_n = tukey_p(diff, se * math.sqrt(st.sizes[a] / n_study), st.k, math.inf)
        parts.append(
            f"our difference and spread at the study's n ≈ {n_study:.0f} would give "
            f'p = {p_at_n:.3g}'
        )
        if (p_at_n < ALPHA) == (s_p < ALPHA):
            reason = 'sample count'
    d_all, d_thin = st.dunn.get((a, b), (float('nan'), float('nan')))
    parts.append(
        f'Dunn (Bonferroni, ranks): p = {format_value(d_all, 3)} on all samples, '
        f'{format_value(d_thin, 3)} on one sample per decorrelation time'
    )
    side = 'below' if p < ALPHA else 'at or above'
    why = (f'both {side} {ALPHA:g}; ' if agree and span_ok else '') + '; '.join(parts) + '.'
    cells.append(judged_cell(places['p'], p, s_p, agree, reason, why, runs, span_ok))
    return cells


def _repeated_in_study(study: StudyTables, signal: str, pair: str, column: int) -> str:
    """The study's cell repeats the same cell of another signal's table to every digit."""
    value = study.transparency[signal][pair][column]
    for t, other in enumerate(SIGNALS):
        if other == signal or pair not in study.transparency[other] or value == 0:
            continue
        if study.transparency[other][pair][column] == value:
            return f"the study's value repeats Table {9 + t}'s ({other}) to every printed digit"
    return ''


def _study_energy_check(
    study: StudyTables, signal: str, a: str, b: str, s_diff: float
) -> tuple[bool, str] | None:
    """Compare the study's mean power difference x cycle with its own energy tables."""
    key = {'fuel_cell_power': 'fuel_cell_energy_kj', 'battery_power': 'battery_energy_kj'}.get(
        signal
    )
    cells = []
    for g in (a, b):
        delay, observed = parse_group(g) or (math.nan, False)
        if key is None or delay == 0 or delay not in study.delays_ms:
            return None
        lam = study.transparency_lambda
        if observed and lam not in study.lambdas:
            return None
        row = 1 + study.lambdas.index(lam) if observed else 0
        cells.append(float(study.energy[key][row, study.delays_ms.index(delay)]))
    table_diff = cells[0] - cells[1]
    from_means = s_diff * STUDY_CYCLE_S / 1000.0
    off = abs(from_means - table_diff) > max(0.05 * abs(table_diff), 5.0)
    name = 'Table 14' if key == 'fuel_cell_energy_kj' else 'Table 15'
    return off, (
        f"the study's own {name} gives {table_diff:.4g} kJ for this pair"
        + (' (inconsistent)' if off else ' (consistent)')
    )


def energy_cells(study: StudyTables, ours: OurResults, span_ok: bool) -> list[StudyCell]:
    """Tables 13-15: hydrogen, fuel cell and battery energy, rows "no observer" and λ."""
    cells = []
    ref = ours.energy[ours.runset.reference.spec.run_id]
    g_per_unit = HYDROGEN_G_PER_UNIT[study.hydrogen_unit]
    rows = [('no observer', 'none', None)] + [
        (f'sliding λ={lam:g}', 'sliding', lam) for lam in study.lambdas
    ]
    base_delay = study.delays_ms[0]
    for t, (key, (quantity, field)) in enumerate(ENERGY_QUANTITIES.items()):
        table = f'Table {13 + t}'
        unit = study.hydrogen_unit if key == 'hydrogen' else 'kJ'
        scale = 1.0 / g_per_unit if key == 'hydrogen' else 1.0
        base_run = ours.run(base_delay, 'none')
        base_ours = (
            getattr(ours.energy[base_run.spec.run_id], field) * scale if base_run else float('nan')
        )
        base_study = float(study.energy[key][0, 0])
        for i, (row, comp, lam) in enumerate(rows):
            for j, delay in enumerate(study.delays_ms):
                place = CellPlace(table, quantity, row, f'{delay:g} ms', unit)
                value = float(study.energy[key][i, j])
                run = ours.run(delay, comp, lam)
                if run is None:
                    why = f'no {row} run at {delay:g} ms in this directory'
                    cells.append(missing_cell(place, value, why, '', span_ok))
                    continue
                rid = run.spec.run_id
                row_e = ours.energy[rid]
                mine = getattr(row_e, field) * scale
                agree = abs(mine - value) <= ENERGY_AGREE_REL * abs(value)
                parts = []
                reason = 'model difference'
                flag = ours.flagged(rid)
                if flag and ('oscillates' in flag or 'SOC' in flag):
                    parts.append(flag)
                    reason = (
                        'our closed loop oscillates' if 'oscillates' in flag else 'our run far off'
                    )
                parts.append(
                    f'change from {base_delay:g} ms without observer: ours '
                    f"{_change_percent(mine, base_ours):+.2f} %, the study's "
                    f'{_change_percent(value, base_study):+.2f} %'
                )
                if key == 'hydrogen':
                    parts.append(hydrogen_reading(study, row_e, i, j, g_per_unit))
                    if reason == 'model difference':
                        reason = 'unit of the study and model difference'
                else:
                    s_fc = float(study.energy['fuel_cell_energy_kj'][i, j])
                    s_bat = float(study.energy['battery_energy_kj'][i, j])
                    share = _change_percent(row_e.battery_energy_kj, row_e.source_energy_kj) + 100
                    parts.append(
                        f'our sources deliver {row_e.source_energy_kj:.0f} kJ (at 0 ms '
                        f'{ref.source_energy_kj:.0f} kJ), {share:.0f} % of it from the '
                        f"battery; the study's {s_fc + s_bat:.0f} kJ, "
                        f'{100 * s_bat / (s_fc + s_bat):.0f} %: the vehicles demand '
                        'different energies and the models split it differently'
                    )
                study_row = study.energy[key][i]
                if np.ptp(study_row) == 0 and len(study_row) > 1:
                    parts.append(f"the study's row is {value:g} at every delay")
                why = (
                    (f'within {100 * ENERGY_AGREE_REL:g} %; ' if agree and span_ok else '')
                    + '; '.join(parts)
                    + '.'
                )
                cells.append(judged_cell(place, mine, value, agree, reason, why, rid, span_ok))
    return cells

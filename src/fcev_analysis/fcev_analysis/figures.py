# SPDX-License-Identifier: Apache-2.0
"""Figures of the analysis (matplotlib, Agg backend, PNG and SVG).

Every function draws one figure, writes ``<stem>.png`` and ``<stem>.svg`` into the
output directory and returns the PNG bytes (for embedding in the HTML report).
"""

from __future__ import annotations

import io
import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import lambertw

from .runs import SIGNALS

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from .compare import Comparison
    from .coupling_fidelity import RankCorrelation
    from .distribution import Spread
    from .energy import EnergyRow
    from .indicators import IndicatorRow
    from .runs import RunSet, RunSpec
    from .transparency import TransparencyResult

__all__ = [
    'comparison_speed',
    'energy_bars',
    'fidelity_correlation',
    'indicator_heatmap',
    'pn_distribution',
    'stability_map',
    'time_series',
    'transparency_overview',
]

_LABELS = {
    'vehicle_speed': 'vehicle speed [m/s]',
    'fuel_cell_power': 'fuel cell power [W]',
    'battery_power': 'battery power [W]',
    'motor_torque': 'motor torque [N·m]',
}


def _plt():  # noqa: ANN202
    import matplotlib  # noqa: PLC0415 -- cold start: matplotlib loads only when a figure is drawn

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415 -- cold start: matplotlib on first figure

    return plt


def _save(fig, out_dir: Path, stem: str) -> bytes:  # noqa: ANN001
    plt = _plt()
    fig.savefig(out_dir / f'{stem}.svg')
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90)
    (out_dir / f'{stem}.png').write_bytes(buf.getvalue())
    plt.close(fig)
    return buf.getvalue()


def time_series(
    runset: RunSet,
    delay_s: tuple[float, float],
    window_s: tuple[float, float],
    out_dir: Path,
    stem: str,
) -> bytes:
    """The four signals over ``window_s`` for one delay.

    Reference, uncompensated and each compensator.
    """
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True, layout='constrained')
    grid = runset.grid()
    grid = grid[(grid >= window_s[0]) & (grid <= window_s[1])]
    runs = [runset.reference] + [r for r in runset.runs if r.spec.delay_s == delay_s]
    for ax, signal in zip(axes, SIGNALS, strict=True):
        for i, run in enumerate(runs):
            label = '0 ms (reference)' if i == 0 else run.spec.config_label
            style = {'color': 'k', 'lw': 1.6} if i == 0 else {'lw': 1.0}
            if run.spec.compensator == 'none' and i:
                style = {'color': 'tab:red', 'lw': 1.0, 'ls': '--'}
            ax.plot(grid, runset.resampled(run, signal, grid), label=label, **style)
        ax.set_ylabel(_LABELS[signal])
        ax.grid(alpha=0.3)
    # Legend and title above the panels, so that they cover no curve.
    fig.legend(
        *axes[0].get_legend_handles_labels(),
        loc='outside upper center',
        fontsize=8,
        ncol=min(len(runs), 5),
        title=f'delay {runs[-1].spec.delay_label}, {window_s[0]:g}–{window_s[1]:g} s',
        title_fontsize=9,
    )
    axes[-1].set_xlabel('time [s]')
    return _save(fig, out_dir, stem)


def indicator_heatmap(
    rows: Sequence[IndicatorRow], out_dir: Path, stem: str = 'pn_heatmap'
) -> bytes:
    """p_n per signal: rows compensator/lambda, columns delay (log colour scale around 1).

    The panels share their axes: row labels only on the left column, delays only on the
    bottom row, so that no label runs into a neighbouring panel.
    """
    plt = _plt()
    from matplotlib import ticker  # noqa: PLC0415 -- cold start: matplotlib on first use
    from matplotlib.colors import LogNorm  # noqa: PLC0415 -- cold start: matplotlib on first use

    delays = list(dict.fromkeys(r.delay for r in rows))
    configs = list(dict.fromkeys(r.config for r in rows if r.config != 'none'))
    height = 2.2 + 0.55 * 2 * max(1, len(configs))
    fig, axes = plt.subplots(
        2, 2, figsize=(10, height), sharex=True, sharey=True, layout='constrained'
    )
    vals = [r.p_n for r in rows if r.config != 'none' and np.isfinite(r.p_n) and r.p_n > 0]
    span = max(2.0, max((max(v, 1 / v) for v in vals), default=2.0))
    norm = LogNorm(1 / span, span)
    cmap = plt.get_cmap('RdYlGn_r')
    for ax, signal in zip(axes.flat, SIGNALS, strict=True):
        mat = np.full((len(configs), len(delays)), np.nan)
        for r in rows:
            if r.signal == signal and r.config in configs:
                mat[configs.index(r.config), delays.index(r.delay)] = r.p_n
        img = ax.imshow(np.where(mat > 0, mat, np.nan), cmap=cmap, norm=norm, aspect='auto')
        for (i, j), val in np.ndenumerate(mat):
            # White on the dark ends of the colour map, black in its light middle.
            dark = np.isfinite(val) and val > 0 and abs(math.log(val)) > 0.6 * math.log(span)
            ax.text(
                j, i, f'{val:.3g}', ha='center', va='center', fontsize=8, color='w' if dark else 'k'
            )
        ax.set_xticks(range(len(delays)), delays)
        ax.set_yticks(range(len(configs)), configs)
        ax.set_title(f'p_n {signal}', fontsize=10)
        ax.label_outer()
    bar = fig.colorbar(img, ax=axes, shrink=0.8, label='p_n [-] (< 1: compensator helps)')
    ticks = [t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100) if 1 / span <= t <= span]
    bar.ax.yaxis.set_major_locator(ticker.FixedLocator(ticks))
    bar.ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f'{v:g}'))
    bar.ax.yaxis.set_minor_locator(ticker.NullLocator())
    return _save(fig, out_dir, stem)


#: The p_n distribution figure uses a log scale where its values span more than this [-].
_LOG_SPAN = 5.0


def pn_distribution(
    spreads: Sequence[Spread], out_dir: Path, stem: str = 'pn_distribution'
) -> bytes:
    """Median p_n (marker) and its 5-95 % band (bar) per compensator over the delays.

    One panel per signal, p_n = 1 (no compensation) dashed, a log scale where the values
    span more than a factor of :data:`_LOG_SPAN`; the compensators side by side at each
    delay, the number of runs in the legend.
    """
    plt = _plt()
    from matplotlib import ticker  # noqa: PLC0415 -- cold start: matplotlib on first use

    shown = [s for s in spreads if s.config != 'none' and s.runs > 0]
    delays = list(dict.fromkeys(s.delay for s in spreads))
    configs = list(dict.fromkeys(s.config for s in shown))
    runs = {c: max(s.runs for s in shown if s.config == c) for c in configs}
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True, layout='constrained')
    width = 0.8 / max(1, len(configs))
    for ax, signal in zip(axes.flat, SIGNALS, strict=True):
        for k, config in enumerate(configs):
            mine = [s for s in shown if s.config == config and s.signal == signal]
            x = (
                np.array([delays.index(s.delay) for s in mine])
                + (k - (len(configs) - 1) / 2) * width
            )
            mid = np.array([s.median for s in mine])
            err = np.array([[s.median - s.p5 for s in mine], [s.p95 - s.median for s in mine]])
            ax.errorbar(
                x, mid, yerr=err, fmt='o', ms=5, capsize=3, label=f'{config} ({runs[config]} runs)'
            )
        ax.axhline(1.0, color='k', ls='--', lw=0.8)
        values = [v for s in shown if s.signal == signal for v in (s.p5, s.p95) if v > 0]
        if values and max(*values, 1.0) / min(*values, 1.0) > _LOG_SPAN:
            ax.set_yscale('log')
            ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f'{v:g}'))
            ax.yaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_title(f'p_n {signal}', fontsize=10)
        ax.set_xticks(range(len(delays)), delays)
        ax.grid(alpha=0.3, which='both')
        ax.set_ylabel('p_n [-]')
    fig.legend(
        *axes.flat[0].get_legend_handles_labels(),
        loc='outside upper center',
        fontsize=8,
        ncol=min(max(1, len(configs)), 4),
        title='median and 5–95 % band over the runs; dashed: no compensation (p_n = 1)',
        title_fontsize=9,
    )
    return _save(fig, out_dir, stem)


def transparency_overview(
    results: Sequence[TransparencyResult], out_dir: Path, stem: str = 'transparency'
) -> bytes:
    """Adjusted Dunn p values per pair (rows) and signal/variant (columns); 0.05 marked."""
    plt = _plt()
    cols = [f'{r.signal}\n{r.group_set}, {r.variant}' for r in results]
    pairs = list(dict.fromkeys(f'{p.group_a} vs {p.group_b}' for r in results for p in r.pairs))
    mat = np.full((len(pairs), len(results)), np.nan)
    for j, res in enumerate(results):
        for p in res.pairs:
            mat[pairs.index(f'{p.group_a} vs {p.group_b}'), j] = p.p_adjusted
    fig, ax = plt.subplots(
        figsize=(max(6, 1.1 * len(cols) + 3), max(3, 0.35 * len(pairs) + 2)), layout='constrained'
    )
    logp = np.log10(np.clip(mat, 1e-300, 1))
    img = ax.imshow(logp, cmap='viridis', aspect='auto', vmin=-10, vmax=0)
    for (i, j), val in np.ndenumerate(mat):
        if np.isfinite(val):
            ax.text(
                j,
                i,
                'same' if val > 0.05 else f'{val:.0e}',
                ha='center',
                va='center',
                fontsize=6,
                color='k' if val > 0.05 else 'w',
            )
    ax.set_xticks(range(len(cols)), cols, fontsize=6, rotation=45, ha='right')
    ax.set_yticks(range(len(pairs)), pairs, fontsize=7)
    fig.colorbar(img, ax=ax, label='log10 adjusted p (Dunn, Bonferroni)')
    ax.set_title('transparency: "same" = adjusted p > 0.05')
    return _save(fig, out_dir, stem)


def energy_bars(rows: Sequence[EnergyRow], out_dir: Path, stem: str = 'energy') -> bytes:
    """Hydrogen, fuel cell, battery and source energy, final SOC per run."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    ids = [r.run_id for r in rows]
    x = np.arange(len(rows))
    axes[0].bar(x, [r.hydrogen_g for r in rows], color='tab:blue')
    axes[0].set_ylabel('hydrogen [g]')
    w = 0.28
    axes[1].bar(x - w, [r.fuel_cell_energy_kj for r in rows], w, label='fuel cell')
    axes[1].bar(x, [r.battery_energy_kj for r in rows], w, label='battery')
    axes[1].bar(x + w, [r.source_energy_kj for r in rows], w, label='sum')
    axes[1].set_ylabel('output energy [kJ]')
    axes[1].legend(fontsize=7)
    axes[2].bar(x, [r.final_soc for r in rows], color='tab:green')
    axes[2].set_ylabel('final SOC [-]')
    for ax in axes:
        ax.set_xticks(x, ids, rotation=90, fontsize=6)
        ax.grid(axis='y', alpha=0.3)
    fig.tight_layout()
    return _save(fig, out_dir, stem)


def fidelity_correlation(
    rows: Sequence[RankCorrelation], out_dir: Path, stem: str = 'fidelity_correlation'
) -> bytes:
    """Spearman's rho of each reference-free figure (rows) with p_n of each signal (columns).

    One panel per variant (the figure itself, and over the uncompensated run's at the same
    delay); each cell shows rho and its p value, the number of runs in the title.
    """
    plt = _plt()
    variants = list(dict.fromkeys(r.variant for r in rows))
    names = list(dict.fromkeys(r.figure for r in rows))
    labels = {r.figure: r.label for r in rows}
    signals = list(dict.fromkeys(r.signal for r in rows))
    fig, axes = plt.subplots(
        1,
        len(variants),
        figsize=(5.2 * len(variants) + 1.5, 4.2),
        sharey=True,
        squeeze=False,
        layout='constrained',
    )
    img = None
    for ax, variant in zip(axes[0], variants, strict=True):
        mine = {(r.figure, r.signal): r for r in rows if r.variant == variant}
        mat = np.array([[mine[(f, s)].rho for s in signals] for f in names])
        img = ax.imshow(mat, cmap='RdBu_r', vmin=-1, vmax=1, aspect='auto')
        for (i, j), val in np.ndenumerate(mat):
            r = mine[(names[i], signals[j])]
            text = 'n/a' if not np.isfinite(val) else f'{val:.2f}\n(p {r.p:.1g})'
            ax.text(
                j,
                i,
                text,
                ha='center',
                va='center',
                fontsize=7,
                color='w' if np.isfinite(val) and abs(val) > 0.6 else 'k',
            )
        ax.set_xticks(
            range(len(signals)), [f'p_n {s}' for s in signals], rotation=20, ha='right', fontsize=8
        )
        ax.set_yticks(range(len(names)), [labels[f] for f in names], fontsize=8)
        n = max((r.n for r in mine.values()), default=0)
        ax.set_title(f'{variant} ({n} compensated runs)', fontsize=9)
    fig.colorbar(img, ax=axes, shrink=0.9, label="Spearman's rho [-]")
    return _save(fig, out_dir, stem)


def _boundaries() -> tuple[float, float, object]:
    """(pi/2, 1/e, rightmost-root function) from fcev_observer.stability when importable."""
    try:
        from fcev_observer import stability  # noqa: PLC0415 -- optional dependency: fcev_observer

        return stability.STABLE_PRODUCT_MAX, stability.FASTEST_PRODUCT, stability.rightmost_root
    except ImportError:
        return math.pi / 2, math.exp(-1), lambda lam, td: complex(lambertw(-lam * td, 0)) / td


def _closed_loop():  # noqa: ANN202
    """fcev_observer.loop_stability (the closed loop's stable gains) when importable, else None."""
    try:
        from fcev_observer import loop_stability  # noqa: PLC0415 -- optional dependency: fcev_observer
    except ImportError:
        return None
    return loop_stability


def stability_map(specs: Sequence[RunSpec], out_dir: Path, stem: str = 'stability') -> bytes:
    """Decay rate of the sliding observer's error over (t_d, lambda) with the Lambert-W bounds,
    the closed loop's stable gains (driver PI, vehicle, both delays, observers) and the runs."""
    plt = _plt()
    stable_max, fastest, root = _boundaries()
    runs = [s for s in specs if s.lam is not None and not s.is_reference]
    td_max = max([0.6] + [max(r.delay_s) * 1.2 for r in runs])
    # Tall enough to show the stability limit lambda = (pi/2) / t_d at the largest delay.
    lam_max = max([2.0, 1.1 * stable_max / td_max] + [r.lam * 1.2 for r in runs])  # type: ignore[operator]
    tds = np.linspace(td_max / 80, td_max, 80)
    lams = np.linspace(lam_max / 80, lam_max, 80)
    rate = np.array([[root(lam, td).real for td in tds] for lam in lams])
    fig, ax = plt.subplots(figsize=(7, 5.6), layout='constrained')
    lim = float(np.nanmax(np.abs(rate)))
    img = ax.pcolormesh(tds, lams, rate, cmap='RdBu_r', vmin=-lim, vmax=lim, shading='auto')
    fig.colorbar(img, ax=ax, label='Re s_0 = Re W_0(-λ t_d)/t_d [1/s]')
    ax.plot(tds, stable_max / tds, 'k-', label="λ t_d = π/2 (error system's limit)")
    ax.plot(tds, fastest / tds, 'k--', label='λ t_d = 1/e (fastest non-oscillating)')
    loop = _closed_loop()
    ranges: dict[tuple[float, float], tuple[tuple[float, float], ...]] = {}

    def stable_gains(delays: tuple[float, float]) -> tuple[tuple[float, float], ...]:
        """Closed-loop stable gains for (t_12, t_21), default sites, 10 ms step."""
        if delays not in ranges:
            ranges[delays] = loop.stable_lambda_ranges(*delays)
        return ranges[delays]

    def stable(delays: tuple[float, float], lam: float) -> bool:
        if loop is None:
            return 0 < lam * max(delays) < stable_max
        return any(lo < lam < hi for lo, hi in stable_gains(delays))

    if loop is not None:  # symmetric delays; hatched where the closed loop is stable
        cols = np.linspace(td_max / 24, td_max, 24)
        gains = [stable_gains((td, td)) for td in cols]
        for k in range(max(len(g) for g in gains)):
            band = np.array([g[k] if len(g) > k else (np.nan, np.nan) for g in gains])
            ax.fill_between(
                cols,
                band[:, 0],
                np.minimum(band[:, 1], lam_max),
                hatch='//',
                facecolor='none',
                edgecolor='tab:green',
                linewidth=0.0,
            )
            ax.plot(
                cols,
                band[:, 1],
                color='tab:green',
                lw=1.8,
                label=None
                if k
                else 'closed-loop limit, t_12 = t_21 (driver PI, vehicle; hatched: stable)',
            )
    # The runs are their (t_d, lambda) points; no run-id labels, which collide where delays
    # or gains lie close together.
    verdict = 'λ t_d' if loop is None else 'closed loop'
    for marker, label, inside_loop in (
        ('o', f'run, {verdict} stable', True),
        ('x', f'run, {verdict} unstable', False),
    ):
        pts = [
            (max(r.delay_s), r.lam)
            for r in runs
            if stable(r.delay_s, r.lam) == inside_loop  # type: ignore[arg-type]
        ]
        if pts:
            ax.plot(*zip(*pts, strict=True), marker, color='k', ms=7, ls='none', label=label)
    ax.set_ylim(0, lam_max)
    ax.set_xlim(0, td_max)
    ax.set_xlabel('one-way delay t_d [s]')
    ax.set_ylabel('λ [1/s]')
    fig.legend(fontsize=7, loc='outside lower center', ncols=2)
    return _save(fig, out_dir, stem)


def comparison_speed(
    comparison: Comparison,
    run_ids: Sequence[str],
    window_s: tuple[float, float],
    out_dir: Path,
    stem: str = 'comparison_speed',
) -> bytes:
    """Vehicle speed of both directories over ``window_s``.

    One panel per run, the difference on a twin axis.
    """
    plt = _plt()
    grid = comparison.grid_s
    grid = grid[(grid >= window_s[0]) & (grid <= window_s[1])]
    sets = comparison.runset_a, comparison.runset_b
    fig, axes = plt.subplots(
        len(run_ids), 1, figsize=(9, 1.2 + 2.2 * len(run_ids)), sharex=True, squeeze=False
    )
    for ax, run_id in zip(axes[:, 0], run_ids, strict=True):
        v_a, v_b = (s.resampled(s.by_id[run_id], 'vehicle_speed', grid) for s in sets)  # type: ignore[union-attr]
        ax.plot(grid, v_a, color='tab:blue', lw=1.4, label=comparison.label_a)
        ax.plot(grid, v_b, color='tab:orange', lw=1.0, ls='--', label=comparison.label_b)
        twin = ax.twinx()
        twin.plot(
            grid,
            v_b - v_a,
            color='tab:red',
            lw=0.8,
            ls=':',
            label=f'{comparison.label_b} − {comparison.label_a}',
        )
        twin.set_ylabel('difference [m/s]', fontsize=8)
        ax.set_ylabel(_LABELS['vehicle_speed'], fontsize=8)
        spec = sets[0].by_id[run_id].spec  # type: ignore[union-attr]
        ax.set_title(f'{run_id}: {spec.delay_label}, {spec.config_label}', fontsize=9)
        ax.grid(alpha=0.3)
        lines = ax.get_lines() + twin.get_lines()
        ax.legend(lines, [ln.get_label() for ln in lines], fontsize=7, loc='upper right')
    axes[-1, 0].set_xlabel('time [s]')
    fig.tight_layout()
    return _save(fig, out_dir, stem)

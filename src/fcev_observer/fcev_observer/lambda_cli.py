# SPDX-License-Identifier: Apache-2.0
"""``fcev-lambda``: stability of the sliding observer gain, error system and closed loop.

Usage::

    fcev-lambda --delay 0.4 [--lambda 1.5] [--delay-12 T] [--delay-21 T] [--speed V]
                [--step DT] [--site1 FILE] [--site2 FILE] [--branches 5] [--json]
                [--plot FILE]

Two verdicts for one gain ``lambda`` of every observer:

* the error system of each observer (:mod:`fcev_observer.stability`): the rightmost roots
  of ``s + lambda*exp(-s*t_d) = 0``, the stable range ``0 < lambda < pi/(2*t_d)``, the
  fastest non-oscillating gain ``1/(e*t_d)`` and the margin;
* the closed loop (:mod:`fcev_observer.loop_stability`): driver PI, vehicle, both
  one-way delays and the observers, sampled at the engine step, in the ``drive`` and
  ``brake`` regimes, with the power signals' observers; its rightmost roots, the verdict
  and the gains that keep the loop stable.

``--delay`` sets both directions; ``--delay-12`` (site 1 to site 2, torque demand) and
``--delay-21`` (site 2 to site 1, vehicle speed) override one. Without ``--lambda`` the
fastest gain of the longer delay is analysed. ``--site1`` / ``--site2`` read the sites'
ROS parameter files (driver gains, vehicle data; default: the ``default`` presets).
``--plot`` writes the error system's root locus and the stable region (PNG or SVG, by the
file's extension). Bad arguments print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fcev_common.contract import DIRECTION_NAMES
from fcev_common.errors import FcevError
from fcev_site1.site import load_site1_params
from fcev_site2.params import load_site2_params

from .loop_stability import LoopParams, LoopReport, analyse_loop
from .stability import STABLE_PRODUCT_MAX, StabilityReport, analyse, characteristic_roots

__all__ = ['main', 'plot_root_locus']

_PLOT_SUFFIXES = ('.png', '.svg')

#: Force law of each regime, as printed.
_REGIME_LAW = {'drive': 'F = T i eta_t / r', 'brake': 'F = T i / (eta_t r)'}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f'{self.prog}: error: {message}\n')


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='fcev-lambda',
        description='Stability of the sliding-surface delay '
        'observer: its error system (s + lambda*exp(-s*t_d) = 0, Lambert W) and the '
        'closed loop of driver PI, vehicle, both delays and the observers.',
    )
    p.add_argument(
        '--delay', type=float, default=None, help='one-way delay t_d of both directions [s], > 0'
    )
    p.add_argument(
        '--delay-12',
        dest='delay_12',
        type=float,
        default=None,
        help='delay site 1 -> site 2 (torque demand) [s], > 0 (default: --delay)',
    )
    p.add_argument(
        '--delay-21',
        dest='delay_21',
        type=float,
        default=None,
        help='delay site 2 -> site 1 (vehicle speed) [s], > 0 (default: --delay)',
    )
    p.add_argument(
        '--lambda',
        dest='lambda_',
        type=float,
        default=None,
        help='gain lambda of every observer [1/s] (default: fastest 1/(e*t_d) of the longer delay)',
    )
    p.add_argument(
        '--speed',
        type=float,
        default=0.0,
        help='operating speed of the linearised vehicle [m/s] (default 0: no drag '
        'damping, the least damped)',
    )
    p.add_argument('--step', type=float, default=0.01, help='engine step [s] (default 0.01)')
    p.add_argument('--site1', type=Path, default=None, help='site-1 ROS parameter file')
    p.add_argument('--site2', type=Path, default=None, help='site-2 ROS parameter file')
    p.add_argument('--branches', type=int, default=5, help='number of roots to list (default 5)')
    p.add_argument('--json', action='store_true', help='print JSON instead of text')
    p.add_argument(
        '--plot',
        type=Path,
        default=None,
        help="write the error system's root-locus figure (.png or .svg)",
    )
    return p


def _text(report: StabilityReport) -> str:
    lines = [
        f'delay t_d            : {report.delay_s:g} s',
        f'gain lambda          : {report.lambda_per_s:.6g} 1/s   '
        f'(lambda*t_d = {report.product:.6g})',
        f'stable range         : 0 < lambda < {report.lambda_max:.6g} 1/s   (lambda*t_d < pi/2)',
        f'fastest (no overshoot): lambda = {report.lambda_fastest:.6g} 1/s   (lambda*t_d = 1/e)',
        f'gain margin          : {report.margin:+.4g} (lambda_max/lambda - 1)',
        'rightmost roots s_k = W_k(-lambda*t_d)/t_d [1/s]:',
    ]
    for r in report.roots:
        lines.append(f'  {r.real:+.6g} {r.imag:+.6g}j')
    s0 = report.rightmost_root
    if report.stable:
        tau = -1.0 / s0.real
        verdict = f'STABLE: error decays as exp({s0.real:.4g} t) (time constant {tau:.4g} s)'
        if abs(s0.imag) > 1e-9:
            verdict += f', oscillating at {abs(s0.imag) / (2 * math.pi):.4g} Hz'
    else:
        verdict = f'UNSTABLE: Re(s_0) = {s0.real:.4g} 1/s >= 0 (lambda*t_d >= pi/2 or lambda <= 0)'
    lines.append(f'error-system verdict : {verdict}')
    return '\n'.join(lines)


def _ranges(ranges: Sequence[tuple[float, float]]) -> str:
    if not ranges:
        return 'none'
    return ', '.join(f'{lo:.4g} < lambda < {hi:.4g}' for lo, hi in ranges) + ' 1/s'


def _loop_text(loop: LoopReport) -> str:
    t12, t21 = loop.delays_s
    lines = [
        f'delays t_12 / t_21   : {t12:g} / {t21:g} s   ({loop.steps[0]} / {loop.steps[1]} steps '
        f'of {loop.step_s:g} s), operating speed {loop.speed_mps:g} m/s',
    ]
    for r in loop.regimes:
        s, c = r.rightmost_root, r.continuous_root
        state = 'stable' if r.stable else 'UNSTABLE'
        lines.append(
            f'{r.regime} ({_REGIME_LAW[r.regime]}): max |z| = {r.spectral_radius:.6f}, '
            f's_0 = {s.real:+.4g} {s.imag:+.4g}j 1/s ({r.frequency_hz:.3g} Hz, '
            f'damping {r.damping_ratio:+.3g}): {state}'
        )
        lines.append(
            f'  quasi-polynomial (continuous time): s_0 = {c.real:+.4g} {c.imag:+.4g}j 1/s'
        )
    lim = loop.power_observer_limits
    lines += [
        f'power observers      : stable for lambda < {lim[0]:.4g} / {lim[1]:.4g} 1/s '
        '(p_ist at site 2 / p_req at site 1): '
        + ('stable' if loop.power_observers_stable else 'UNSTABLE'),
        f'stable range         : {_ranges(loop.stable_ranges)}   '
        f'(drive alone: {_ranges(loop.drive_ranges)})',
    ]
    if loop.lambda_per_s is not None and loop.stable:
        lines.append(f'gain margin          : {loop.margin:+.4g} (lambda_max/lambda - 1)')
    worst = loop.worst
    if loop.stable:
        verdict = f'STABLE: slowest mode exp({worst.rightmost_root.real:.4g} t) ({worst.regime})'
    elif not worst.stable:
        verdict = (
            f'UNSTABLE: the {worst.regime} regime grows as exp('
            f'{worst.rightmost_root.real:.4g} t) at {worst.frequency_hz:.3g} Hz '
            '(a limit cycle once motor, regeneration or brake limits bound it)'
        )
    else:
        verdict = "UNSTABLE: a power signal's observer is unstable"
    lines.append(f'closed-loop verdict  : {verdict}')
    return '\n'.join(lines)


def plot_root_locus(report: StabilityReport, path: Path, n_branches: int = 3) -> None:
    """Write the root locus over lambda*t_d in (0, 2] and Re(s_0)(lambda) to ``path``."""
    import matplotlib  # noqa: PLC0415 -- cold start: matplotlib loads only for --plot

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # noqa: PLC0415 -- cold start: matplotlib loads only for --plot

    td = report.delay_s
    products = np.linspace(1e-3, 2.0, 400)
    fig, (ax_locus, ax_rate) = plt.subplots(1, 2, figsize=(10, 4.2))
    locus = np.array([characteristic_roots(p / td, td, 2 * n_branches) for p in products])
    for col in range(locus.shape[1]):
        ax_locus.plot(locus[:, col].real, locus[:, col].imag, '.', ms=1.5, color='0.5')
    ax_locus.axvspan(
        ax_locus.get_xlim()[0], 0.0, color='tab:green', alpha=0.08, label='stable half-plane'
    )
    ax_locus.axvline(0.0, color='k', lw=0.8)
    ax_locus.plot(
        [r.real for r in report.roots],
        [r.imag for r in report.roots],
        'x',
        color='tab:red',
        ms=8,
        label=f'lambda = {report.lambda_per_s:.3g} 1/s',
    )
    ax_locus.set_xlabel('Re(s) [1/s]')
    ax_locus.set_ylabel('Im(s) [1/s]')
    ax_locus.set_title(f'Roots of s + lambda e^(-s t_d) = 0, t_d = {td:g} s')
    ax_locus.legend(loc='upper left', fontsize=8)
    lam = products / td
    re0 = np.array([characteristic_roots(g, td, 1)[0].real for g in lam])
    ax_rate.plot(lam, re0, color='tab:blue', label='Re(s_0)')
    ax_rate.axvspan(
        0.0, STABLE_PRODUCT_MAX / td, color='tab:green', alpha=0.1, label='stable gains'
    )
    ax_rate.axvline(report.lambda_fastest, color='tab:orange', ls='--', label='fastest (1/e)')
    ax_rate.axvline(report.lambda_per_s, color='tab:red', ls=':', label='analysed lambda')
    ax_rate.axhline(0.0, color='k', lw=0.8)
    ax_rate.set_xlabel('lambda [1/s]')
    ax_rate.set_ylabel('Re(s_0) [1/s]')
    ax_rate.set_title('Rightmost root vs gain')
    ax_rate.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _delays(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[float, float]:
    t12 = args.delay if args.delay_12 is None else args.delay_12
    t21 = args.delay if args.delay_21 is None else args.delay_21
    if t12 is None or t21 is None:
        parser.error('--delay is required unless both --delay-12 and --delay-21 are given')
    return t12, t21


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fcev-lambda``; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    t12, t21 = _delays(parser, args)
    names = {
        'delay = ': '--delay = ',
        'lambda = ': '--lambda = ',
        'speed = ': '--speed = ',
        'step_s = ': '--step = ',
    }
    try:
        if args.branches < 1 or args.branches > 50:
            parser.error(f'--branches {args.branches}: must be an integer in [1, 50]')
        if args.plot is not None and args.plot.suffix.lower() not in _PLOT_SUFFIXES:
            parser.error(f'--plot {args.plot}: the file must end in .png or .svg')
        if args.plot is not None and not args.plot.resolve().parent.is_dir():
            parser.error(
                f'--plot {args.plot}: directory {args.plot.resolve().parent} does not exist'
            )
        errors = {
            d: analyse(t, args.lambda_, args.branches)
            for d, t in zip(DIRECTION_NAMES, (t12, t21), strict=True)
        }
        lam = args.lambda_
        if lam is None:  # the fastest gain of the longer delay
            lam = errors[DIRECTION_NAMES[int(t21 > t12)]].lambda_per_s
            errors = {
                d: analyse(t, lam, args.branches)
                for d, t in zip(DIRECTION_NAMES, (t12, t21), strict=True)
            }
        params = LoopParams.from_sites(
            load_site1_params(args.site1), load_site2_params(args.site2), args.step
        )
        loop = analyse_loop(t12, t21, lam, params, args.speed)
    except FcevError as exc:
        message = str(exc)
        for name, option in names.items():
            message = message.replace(name, option)
        parser.error(message)
    stable = loop.stable and all(r.stable for r in errors.values())
    if args.json:
        payload: dict[str, object] = {
            'delays_s': [t12, t21],
            'lambda': lam,
            'stable': stable,
            'error_system': {d: r.as_dict() for d, r in errors.items()},
            'closed_loop': loop.as_dict(),
        }
        if args.plot is not None:
            payload['plot'] = str(args.plot)
        print(json.dumps(payload, indent=2))
    else:
        blocks = []
        shown = list(errors.items()) if t12 != t21 else list(errors.items())[:1]
        for d, r in shown:
            title = 'error system of each observer' if t12 == t21 else f'error system, {d}'
            blocks.append(f'{title} (s + lambda*exp(-s*t_d) = 0):\n{_text(r)}')
        blocks.append(
            'closed loop (driver PI, vehicle, both delays, observers; sampled at '
            f'the engine step):\n{_loop_text(loop)}'
        )
        print('\n\n'.join(blocks))
    if args.plot is not None:
        plot_root_locus(errors[DIRECTION_NAMES[int(t21 > t12)]], args.plot)
        if not args.json:
            print(f'figure written to {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

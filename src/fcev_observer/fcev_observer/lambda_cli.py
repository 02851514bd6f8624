"""``fcev-lambda``: Lambert W stability analysis of the sliding observer gain.

Usage::

    fcev-lambda --delay 0.4 [--lambda 1.5] [--branches 5] [--json] [--plot FILE]

Prints the rightmost roots of ``s + lambda*exp(-s*t_d) = 0``, the stable gain range
``0 < lambda < pi/(2*t_d)``, the fastest non-oscillating gain ``1/(e*t_d)``, the margin
and the verdict. Without ``--lambda`` the fastest gain is analysed. ``--plot`` writes the
root locus and the stable region (PNG or SVG, by the file's extension). Bad arguments
print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import FcevObserverError
from .stability import STABLE_PRODUCT_MAX, StabilityReport, analyse, characteristic_roots

__all__ = ["main", "plot_root_locus"]

_PLOT_SUFFIXES = (".png", ".svg")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fcev-lambda", description="Stability of the sliding-surface delay "
                "observer: roots of s + lambda*exp(-s*t_d) = 0 via Lambert W.")
    p.add_argument("--delay", type=float, required=True, help="one-way delay t_d [s], > 0")
    p.add_argument("--lambda", dest="lambda_", type=float, default=None,
                   help="observer gain lambda [1/s] (default: fastest 1/(e*t_d))")
    p.add_argument("--branches", type=int, default=5, help="number of roots to list (default 5)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--plot", type=Path, default=None, help="write a root-locus figure (.png or .svg)")
    return p


def _text(report: StabilityReport) -> str:
    lines = [
        f"delay t_d            : {report.delay_s:g} s",
        f"gain lambda          : {report.lambda_per_s:.6g} 1/s   (lambda*t_d = {report.product:.6g})",
        f"stable range         : 0 < lambda < {report.lambda_max:.6g} 1/s   (lambda*t_d < pi/2)",
        f"fastest (no overshoot): lambda = {report.lambda_fastest:.6g} 1/s   (lambda*t_d = 1/e)",
        f"gain margin          : {report.margin:+.4g} (lambda_max/lambda - 1)",
        "rightmost roots s_k = W_k(-lambda*t_d)/t_d [1/s]:",
    ]
    for r in report.roots:
        lines.append(f"  {r.real:+.6g} {r.imag:+.6g}j")
    s0 = report.rightmost_root
    if report.stable:
        tau = -1.0 / s0.real
        verdict = f"STABLE: error decays as exp({s0.real:.4g} t) (time constant {tau:.4g} s)"
        if abs(s0.imag) > 1e-9:
            verdict += f", oscillating at {abs(s0.imag) / (2 * math.pi):.4g} Hz"
    else:
        verdict = f"UNSTABLE: Re(s_0) = {s0.real:.4g} 1/s >= 0 (lambda*t_d >= pi/2 or lambda <= 0)"
    lines.append(f"verdict              : {verdict}")
    return "\n".join(lines)


def plot_root_locus(report: StabilityReport, path: Path, n_branches: int = 3) -> None:
    """Write the root locus over lambda*t_d in (0, 2] and Re(s_0)(lambda) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    td = report.delay_s
    products = np.linspace(1e-3, 2.0, 400)
    fig, (ax_locus, ax_rate) = plt.subplots(1, 2, figsize=(10, 4.2))
    locus = np.array([characteristic_roots(p / td, td, 2 * n_branches) for p in products])
    for col in range(locus.shape[1]):
        ax_locus.plot(locus[:, col].real, locus[:, col].imag, ".", ms=1.5, color="0.5")
    ax_locus.axvspan(ax_locus.get_xlim()[0], 0.0, color="tab:green", alpha=0.08, label="stable half-plane")
    ax_locus.axvline(0.0, color="k", lw=0.8)
    ax_locus.plot([r.real for r in report.roots], [r.imag for r in report.roots], "x", color="tab:red",
                  ms=8, label=f"lambda = {report.lambda_per_s:.3g} 1/s")
    ax_locus.set_xlabel("Re(s) [1/s]")
    ax_locus.set_ylabel("Im(s) [1/s]")
    ax_locus.set_title(f"Roots of s + lambda e^(-s t_d) = 0, t_d = {td:g} s")
    ax_locus.legend(loc="upper left", fontsize=8)
    lam = products / td
    re0 = np.array([characteristic_roots(l, td, 1)[0].real for l in lam])
    ax_rate.plot(lam, re0, color="tab:blue", label="Re(s_0)")
    ax_rate.axvspan(0.0, STABLE_PRODUCT_MAX / td, color="tab:green", alpha=0.1, label="stable gains")
    ax_rate.axvline(report.lambda_fastest, color="tab:orange", ls="--", label="fastest (1/e)")
    ax_rate.axvline(report.lambda_per_s, color="tab:red", ls=":", label="analysed lambda")
    ax_rate.axhline(0.0, color="k", lw=0.8)
    ax_rate.set_xlabel("lambda [1/s]")
    ax_rate.set_ylabel("Re(s_0) [1/s]")
    ax_rate.set_title("Rightmost root vs gain")
    ax_rate.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fcev-lambda``; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.branches < 1 or args.branches > 50:
            parser.error(f"--branches {args.branches}: must be an integer in [1, 50]")
        if args.plot is not None and args.plot.suffix.lower() not in _PLOT_SUFFIXES:
            parser.error(f"--plot {args.plot}: the file must end in .png or .svg")
        if args.plot is not None and not args.plot.resolve().parent.is_dir():
            parser.error(f"--plot {args.plot}: directory {args.plot.resolve().parent} does not exist")
        report = analyse(args.delay, args.lambda_, args.branches)
    except FcevObserverError as exc:
        parser.error(str(exc).replace("delay = ", "--delay = ").replace("lambda = ", "--lambda = "))
    if args.json:
        payload = report.as_dict()
        if args.plot is not None:
            payload["plot"] = str(args.plot)
        print(json.dumps(payload, indent=2))
    else:
        print(_text(report))
    if args.plot is not None:
        plot_root_locus(report, args.plot)
        if not args.json:
            print(f"figure written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

# SPDX-License-Identifier: Apache-2.0
"""Stability of the delayed closed loop: driver PI, vehicle, both links and the observers.

The Lambert-W analysis of :mod:`fcev_observer.stability` covers the observer's error
system alone. In the coupled test the observers sit inside a loop (driver PI at site 1,
both links, the observers, the vehicle at site 2); :mod:`fcev_observer.loop_model`
linearises it exactly as the offline engine steps it. This module judges that loop: its
spectrum per regime of the vehicle's force law, the gains that keep it stable, and the
verdict for one pair of delays and one gain (:func:`analyse_loop`).

Notes
-----
Derivation and units: ``docs/stability.md``; the loop, its characteristic polynomial
``chi(z)`` and quasi-polynomial ``Delta(s)``: :mod:`fcev_observer.loop_model`.

Stable gain ranges (:func:`stable_lambda_ranges`), one ``lambda`` for every observer:
``chi`` is quadratic in ``mu``, ``chi = A(z) + mu B(z) + mu^2 C(z)``. A root crosses the
unit circle at ``z = e^{j theta}`` for a real ``mu`` iff ``Im(C* A) + mu Im(C* B) = 0``
and ``Re(C* A) + mu Re(C* B) + mu^2 |C|^2 = 0``; eliminating ``mu`` leaves one real
equation in ``theta`` (D-subdivision), solved on a fine grid of ``(0, pi)`` and at
``theta = pi``. The crossing gains cut ``lambda > 0`` into intervals of constant
stability, each judged by the spectral radius at its midpoint.

References
----------
Neimark, Yu. I., "D-subdivisions and spaces of quasi-polynomials", Prikl. Mat. Mekh. 13
(1949) 349-380.
Michiels, W. and Niculescu, S.-I., *Stability and Stabilization of Time-Delay Systems*,
SIAM, 2007, ch. 1-2 (spectrum of retarded systems, stability crossing curves).
Breda, D., Maset, S. and Vermiglio, R., *Stability of Linear Delay Differential
Equations*, Springer, 2015 (discretisation of the delay operator: the sampled loop's
step map is such a discretisation, exact for the engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as poly
from scipy.optimize import brentq

from .errors import CHECKS
from .loop_model import (
    REGIMES,
    LinearLoop,
    LoopParams,
    check_loop_lambda,
    delay_steps,
    error_system_limit,
    observer_response,
    s_plane,
)

__all__ = [
    'REGIMES',
    'LinearLoop',
    'LoopParams',
    'LoopReport',
    'RegimeResult',
    'analyse_loop',
    'delay_steps',
    'error_system_limit',
    'observer_response',
    'stable_lambda_ranges',
]


@dataclass(frozen=True)
class RegimeResult:
    """Closed-loop spectrum of one linear regime.

    Attributes
    ----------
    regime : str
        ``drive`` or ``brake``.
    spectral_radius : float
        Largest ``|z|`` of the loop's roots [-]; stable iff < 1.
    rightmost_root : complex
        ``s = ln(z)/dt`` of that root [1/s] (positive imaginary part).
    stable : bool
        ``spectral_radius < 1``.
    continuous_root : complex
        Rightmost root of the quasi-polynomial ``Delta(s)`` found from the sampled loop's
        rightmost roots (:meth:`LinearLoop.continuous_roots`) [1/s]; nan (JSON: null) if none.
    """

    regime: str
    spectral_radius: float
    rightmost_root: complex
    stable: bool
    continuous_root: complex = complex(math.nan, math.nan)

    @property
    def frequency_hz(self) -> float:
        """Frequency of the rightmost root [Hz]."""
        return abs(self.rightmost_root.imag) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """``-Re(s)/|s|`` of the rightmost root [-] (< 0: growing)."""
        s = self.rightmost_root
        return -s.real / abs(s) if abs(s) > 0 else 0.0

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary."""
        return {
            'regime': self.regime,
            'spectral_radius': self.spectral_radius,
            'rightmost_root': [self.rightmost_root.real, self.rightmost_root.imag],
            'frequency_hz': self.frequency_hz,
            'damping_ratio': self.damping_ratio,
            'stable': self.stable,
            'continuous_root': (
                None
                if math.isnan(self.continuous_root.real)
                else [self.continuous_root.real, self.continuous_root.imag]
            ),
        }


#: Rightmost roots of the sampled loop that seed the quasi-polynomial's roots [-].
_N_SEEDS = 6


def _regime_result(loop: LinearLoop, delays_s: tuple[float, float]) -> RegimeResult:
    dt = loop.params.step_s
    steps = (delay_steps(delays_s[0], dt), delay_steps(delays_s[1], dt))
    z = loop.roots(steps)
    rho = float(abs(z[0]))
    seeds = np.array([s_plane(x, dt) for x in z[:_N_SEEDS] if x != 0])
    found = loop.continuous_roots(seeds, delays_s)
    s_c = complex(found[0].real, abs(found[0].imag)) if found.size else complex(math.nan, math.nan)
    return RegimeResult(loop.regime, rho, s_plane(z[0], dt), rho < 1.0, s_c)


def _spectral_radius(loop: LinearLoop, steps: tuple[int, int]) -> float:
    z = poly.polyroots(loop.polynomial(steps))
    return float(np.max(np.abs(z)))


def _crossing_gains(
    params: LoopParams, steps: tuple[int, int], regime: str, speed_mps: float, lambda_top: float
) -> list[float]:
    """Gains in ``(0, lambda_top)`` at which a loop root crosses the unit circle."""
    b, a = params.plant(regime, speed_mps)
    dt = params.step_s
    kp, ki = params.kp_nm_per_mps, params.ki_nm_per_m
    d1, d2 = steps

    def coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.exp(1j * theta)
        p0 = w * w * (w - 1.0) * (w - 1.0 + a * dt)
        u1 = np.exp(1j * d1 * theta) * (w - 1.0)
        u2 = np.exp(1j * d2 * theta) * (w - 1.0)
        q = b * dt * (kp * (w - 1.0) + ki * dt)
        return (
            p0 * u1 * u2 + q * (w - 1.0) ** 2,
            p0 * (u1 + u2) + 2.0 * q * w * (w - 1.0),
            p0 + q * w * w,
        )

    def eliminated(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ca, cb, cc = coefficients(theta)
        ia, ib = np.conj(cc) * ca, np.conj(cc) * cb
        f = ia.real * ib.imag**2 - ia.imag * ib.imag * ib.real + ia.imag**2 * np.abs(cc) ** 2
        with np.errstate(divide='ignore', invalid='ignore'):
            mu = -ia.imag / ib.imag
        return f, mu, np.abs(ca) + np.abs(cb) + np.abs(cc)

    n_grid = max(20000, 64 * (d1 + d2 + 6))
    theta = math.pi * (np.arange(n_grid) + 0.5) / n_grid
    f, mu_grid, _ = eliminated(theta)
    # a crossing in range has a gain near (0, lambda_top) at both ends of its grid cell
    near = (mu_grid > -0.5 * lambda_top * dt) & (mu_grid < 1.5 * lambda_top * dt)
    cells = (np.sign(f[:-1]) * np.sign(f[1:]) < 0) & (near[:-1] | near[1:])
    gains: list[float] = []
    for i in np.flatnonzero(cells):
        th = brentq(
            lambda t: float(eliminated(np.array([t]))[0][0]), theta[i], theta[i + 1], xtol=1e-14
        )
        _, mu, scale = eliminated(np.array([th]))
        mu_star = float(mu[0])
        if not (math.isfinite(mu_star) and mu_star > 0.0):
            continue
        ca, cb, cc = coefficients(np.array([th]))
        residual = abs(ca[0] + mu_star * cb[0] + mu_star**2 * cc[0])
        if residual <= 1e-7 * (abs(ca[0]) + mu_star * abs(cb[0]) + mu_star**2 * abs(cc[0])):
            gains.append(mu_star / dt)
    # z = -1: every coefficient is real
    ca, cb, cc = (float(x[0].real) for x in coefficients(np.array([math.pi])))
    for mu_star in np.roots([cc, cb, ca]) if cc != 0 else np.roots([cb, ca]):
        if abs(mu_star.imag) < 1e-12 and mu_star.real > 0:
            gains.append(float(mu_star.real) / dt)
    return sorted(g for g in gains if 0.0 < g < lambda_top)


def _intersect(
    a: list[tuple[float, float]], b: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo < hi:
                out.append((lo, hi))
    return sorted(out)


def stable_lambda_ranges(
    delay_12_s: float,
    delay_21_s: float,
    params: LoopParams | None = None,
    speed_mps: float = 0.0,
    regimes: tuple[str, ...] = REGIMES,
) -> tuple[tuple[float, float], ...]:
    """Open intervals of the gain ``lambda`` [1/s] (every observer) that keep the loop stable.

    Stable means: the loop is stable in every regime of ``regimes`` and the power
    signals' observers are stable (``lambda`` below :func:`error_system_limit` of both
    directions). Empty when no gain is stable.
    """
    p = LoopParams.from_sites() if params is None else params
    steps = (delay_steps(delay_12_s, p.step_s), delay_steps(delay_21_s, p.step_s))
    top = min(error_system_limit(delay_12_s, p.step_s), error_system_limit(delay_21_s, p.step_s))
    ranges = [(0.0, top)]
    for regime in regimes:
        cuts = [0.0, *_crossing_gains(p, steps, regime, speed_mps, top), top]
        stable = []
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            if hi - lo <= 1e-12 * top:
                continue
            mid = 0.5 * (lo + hi)
            if _spectral_radius(LinearLoop(p, (mid, mid), regime, speed_mps), steps) < 1.0:
                if stable and stable[-1][1] == lo:
                    stable[-1] = (stable[-1][0], hi)
                else:
                    stable.append((lo, hi))
        ranges = _intersect(ranges, stable)
    return tuple(ranges)


@dataclass(frozen=True)
class LoopReport:
    """Result of :func:`analyse_loop`.

    Attributes
    ----------
    delays_s : tuple[float, float]
        One-way delays ``(t_12, t_21)`` [s].
    steps : tuple[int, int]
        Delay steps ``(D_12, D_21)`` [-].
    step_s : float
        Engine step [s].
    lambda_per_s : float or None
        Gain of every observer [1/s]; ``None``: no compensation (hold).
    speed_mps : float
        Operating speed v_0 [m/s].
    regimes : tuple[RegimeResult, ...]
        Loop spectrum per regime.
    power_observer_limits : tuple[float, float]
        Largest stable gain of the power signals' observers per direction [1/s].
    power_observers_stable : bool
        Both power observers stable (always true for the hold).
    stable_ranges : tuple[tuple[float, float], ...]
        Gains keeping everything stable (:func:`stable_lambda_ranges`) [1/s].
    drive_ranges : tuple[tuple[float, float], ...]
        The same with the ``drive`` regime alone [1/s].
    """

    delays_s: tuple[float, float]
    steps: tuple[int, int]
    step_s: float
    lambda_per_s: float | None
    speed_mps: float
    regimes: tuple[RegimeResult, ...]
    power_observer_limits: tuple[float, float]
    power_observers_stable: bool
    stable_ranges: tuple[tuple[float, float], ...]
    drive_ranges: tuple[tuple[float, float], ...]

    @property
    def stable(self) -> bool:
        """Every regime and both power observers stable."""
        return self.power_observers_stable and all(r.stable for r in self.regimes)

    @property
    def worst(self) -> RegimeResult:
        """The regime with the largest spectral radius."""
        return max(self.regimes, key=lambda r: r.spectral_radius)

    @property
    def lambda_max(self) -> float:
        """Upper end of the stable range containing ``lambda`` (nan if none) [1/s]."""
        lam = self.lambda_per_s
        for lo, hi in self.stable_ranges:
            if lam is not None and lo < lam < hi:
                return hi
        return math.nan

    @property
    def margin(self) -> float:
        """Closed-loop gain margin ``lambda_max/lambda - 1`` [-] (nan if unstable or no gain)."""
        lam = self.lambda_per_s
        return self.lambda_max / lam - 1.0 if lam else math.nan

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary (complex numbers as ``[re, im]``, NaN as ``None``)."""

        def num(x: float) -> float | None:
            return None if math.isnan(x) else x

        return {
            'delays_s': list(self.delays_s),
            'delay_steps': list(self.steps),
            'step_s': self.step_s,
            'lambda': self.lambda_per_s,
            'speed_mps': self.speed_mps,
            'stable': self.stable,
            'regimes': [r.as_dict() for r in self.regimes],
            'worst_regime': self.worst.regime,
            'power_observer_lambda_max': list(self.power_observer_limits),
            'power_observers_stable': self.power_observers_stable,
            'stable_lambda_ranges': [list(r) for r in self.stable_ranges],
            'drive_only_lambda_ranges': [list(r) for r in self.drive_ranges],
            'lambda_max': num(self.lambda_max),
            'margin': num(self.margin),
        }


def analyse_loop(
    delay_12_s: float,
    delay_21_s: float,
    lambda_per_s: float | None,
    params: LoopParams | None = None,
    speed_mps: float = 0.0,
) -> LoopReport:
    """Closed-loop verdict for one pair of delays and one gain of every observer.

    Parameters
    ----------
    delay_12_s, delay_21_s : float
        One-way delays site 1 to site 2 (torque demand) and back (vehicle speed) [s].
    lambda_per_s : float or None
        Gain of every sliding observer [1/s], > 0; ``None`` for no compensation.
    params : LoopParams or None
        Loop data; ``None``: :meth:`LoopParams.from_sites` with the default presets.
    speed_mps : float
        Operating speed v_0 [m/s]; 0 (no drag damping) is the least damped.
    """
    p = LoopParams.from_sites() if params is None else params
    lam = check_loop_lambda(lambda_per_s)
    delays = (
        CHECKS.number(delay_12_s, 'delay_12', 's', 0.0, 60.0),
        CHECKS.number(delay_21_s, 'delay_21', 's', 0.0, 60.0),
    )
    steps = (delay_steps(delays[0], p.step_s), delay_steps(delays[1], p.step_s))
    limits = (error_system_limit(delays[0], p.step_s), error_system_limit(delays[1], p.step_s))
    regimes = tuple(
        _regime_result(LinearLoop(p, (lam, lam), r, speed_mps), delays) for r in REGIMES
    )
    return LoopReport(
        delays_s=delays,
        steps=steps,
        step_s=p.step_s,
        lambda_per_s=lam,
        speed_mps=float(speed_mps),
        regimes=regimes,
        power_observer_limits=limits,
        power_observers_stable=lam is None or 0.0 < lam < min(limits),
        stable_ranges=stable_lambda_ranges(delays[0], delays[1], p, speed_mps),
        drive_ranges=stable_lambda_ranges(delays[0], delays[1], p, speed_mps, ('drive',)),
    )

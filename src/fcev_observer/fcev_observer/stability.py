# SPDX-License-Identifier: Apache-2.0
"""Stability of the sliding-surface delay observer (Lambert W analysis).

The estimation error of the observer
``dx_hat/dt(t) = xdot_d(t - t_d) - lambda*(x_hat(t - t_d) - x_d(t - t_d))`` obeys the
retarded differential equation ``e_dot(t) = -lambda*e(t - t_d) + w(t)``. Its
characteristic equation ``s + lambda*exp(-s*t_d) = 0`` has the roots

    s_k = W_k(-lambda*t_d) / t_d,    k = 0, +-1, +-2, ...

where ``W_k`` is branch ``k`` of the Lambert W function. The principal branch gives
the rightmost root, hence

* stable iff ``0 < lambda*t_d < pi/2`` (at ``pi/2`` the root ``s_0 = j*pi/(2*t_d)``
  sits on the imaginary axis);
* the fastest non-oscillating decay is at ``lambda*t_d = 1/e`` where
  ``W_0(-1/e) = -1``, i.e. ``s_0 = -1/t_d`` (a double real root).

References
----------
Asl, F. M. and Ulsoy, A. G., "Analysis of a system of linear delay differential
equations", J. Dyn. Sys., Meas., Control 125 (2003) 215-223.
Corless, R. M. et al., "On the Lambert W function", Adv. Comput. Math. 5 (1996) 329-359.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw

from .errors import CHECKS, ParameterError, UnstableGainError

__all__ = [
    'FASTEST_PRODUCT',
    'STABLE_PRODUCT_MAX',
    'StabilityReport',
    'analyse',
    'check_gain',
    'characteristic_roots',
    'fastest_lambda',
    'is_stable',
    'rightmost_root',
    'stable_lambda_range',
]

#: Upper end of the stable range of lambda*t_d [-] (pi/2).
STABLE_PRODUCT_MAX = math.pi / 2.0
#: lambda*t_d of the fastest non-oscillating decay [-] (1/e).
FASTEST_PRODUCT = math.exp(-1.0)


def _lambertw(z: float, k: int) -> complex:
    """Branch ``k`` of Lambert W; exact ``-1`` at the branch point ``-1/e``.

    ``scipy.special.lambertw`` returns nan at (the float nearest to) ``-1/e``, where
    branches 0 and -1 meet at ``W = -1``.
    """
    if k in (0, -1) and abs(z + FASTEST_PRODUCT) <= 1e-12:
        return complex(-1.0, 0.0)
    return complex(lambertw(z, k))


def _check_delay(delay_s: float, name: str = 'delay_s') -> float:
    return CHECKS.number(delay_s, name, 's', 0.0, low_open=True)


def _check_lambda(lambda_per_s: float, name: str = 'lambda') -> float:
    return CHECKS.number(lambda_per_s, name, '1/s')


def _check_nonzero_lambda(lambda_per_s: float) -> float:
    lam = _check_lambda(lambda_per_s)
    if lam == 0.0:
        raise ParameterError('lambda', lambda_per_s, '1/s', 'a finite number != 0')
    return lam


def characteristic_roots(lambda_per_s: float, delay_s: float, n_branches: int = 5) -> np.ndarray:
    """Rightmost roots of ``s + lambda*exp(-s*t_d) = 0``.

    Parameters
    ----------
    lambda_per_s : float
        Observer gain lambda [1/s], != 0.
    delay_s : float
        Delay t_d [s], > 0.
    n_branches : int
        Number of roots returned [-], >= 1.

    Returns
    -------
    numpy.ndarray
        Complex roots [1/s], sorted by decreasing real part (then by increasing
        ``|imag|``, positive imaginary part first), duplicates removed.

    Notes
    -----
    ``s_k = W_k(-lambda*t_d)/t_d`` for the branches ``k = -n .. n``.
    """
    lam = _check_nonzero_lambda(lambda_per_s)
    td = _check_delay(delay_s)
    n = CHECKS.number(n_branches, 'n_branches', '-', 1, integer=True)
    ks = range(-n - 1, n + 1)
    roots = np.array([_lambertw(-lam * td, k) / td for k in ks])
    # remove duplicates (branches 0 and -1 coincide at -1/e)
    unique: list[complex] = []
    for r in roots:
        if not any(abs(r - u) <= 1e-9 * max(1.0, abs(u)) for u in unique):
            unique.append(r)
    unique.sort(key=lambda z: (-round(z.real, 12), round(abs(z.imag), 12), -z.imag))
    return np.array(unique[:n], dtype=complex)


def rightmost_root(lambda_per_s: float, delay_s: float) -> complex:
    """Rightmost root ``s_0 = W_0(-lambda*t_d)/t_d`` [1/s] (principal branch)."""
    lam = _check_lambda(lambda_per_s)
    td = _check_delay(delay_s)
    return _lambertw(-lam * td, 0) / td


def stable_lambda_range(delay_s: float) -> tuple[float, float]:
    """Open interval of stable gains ``(0, pi/(2*t_d))`` [1/s] for delay ``t_d`` [s]."""
    td = _check_delay(delay_s)
    return 0.0, STABLE_PRODUCT_MAX / td


def fastest_lambda(delay_s: float) -> float:
    """Gain of the fastest non-oscillating decay, ``1/(e*t_d)`` [1/s]."""
    td = _check_delay(delay_s)
    return FASTEST_PRODUCT / td


def is_stable(lambda_per_s: float, delay_s: float) -> bool:
    """True iff ``0 < lambda*t_d < pi/2``."""
    product = _check_lambda(lambda_per_s) * _check_delay(delay_s)
    return 0.0 < product < STABLE_PRODUCT_MAX


def check_gain(
    lambda_per_s: float,
    delay_s: float,
    allow_unstable: bool = False,
    name: str = 'lambda',
) -> None:
    """Refuse a gain outside the stable range for ``delay_s`` (unless allowed).

    Raises
    ------
    UnstableGainError
        If ``lambda*t_d`` is not in ``(0, pi/2)`` and ``allow_unstable`` is false.
    """
    lam = _check_lambda(lambda_per_s, name)
    td = float(delay_s)
    if td <= 0.0 or allow_unstable:
        return
    if not is_stable(lam, td):
        raise UnstableGainError(name, lam, td)


@dataclass(frozen=True)
class StabilityReport:
    """Result of :func:`analyse`; the gain range and margin follow from the delay and gain.

    Attributes
    ----------
    delay_s : float
        Delay t_d [s].
    lambda_per_s : float
        Gain analysed [1/s].
    roots : tuple[complex, ...]
        Rightmost characteristic roots [1/s], rightmost first.
    """

    delay_s: float
    lambda_per_s: float
    roots: tuple[complex, ...]

    @property
    def product(self) -> float:
        """lambda*t_d [-]."""
        return self.lambda_per_s * self.delay_s

    @property
    def stable(self) -> bool:
        """True iff 0 < lambda*t_d < pi/2."""
        return is_stable(self.lambda_per_s, self.delay_s)

    @property
    def lambda_max(self) -> float:
        """Upper end of the stable gain range pi/(2*t_d) [1/s]."""
        return STABLE_PRODUCT_MAX / self.delay_s

    @property
    def lambda_fastest(self) -> float:
        """Gain of the fastest non-oscillating decay 1/(e*t_d) [1/s]."""
        return FASTEST_PRODUCT / self.delay_s

    @property
    def margin(self) -> float:
        """Relative gain margin ``lambda_max/lambda - 1`` [-] (> 0: stable)."""
        return self.lambda_max / self.lambda_per_s - 1.0

    @property
    def rightmost_root(self) -> complex:
        """Rightmost root s_0 [1/s]."""
        return self.roots[0]

    @property
    def decay_rate_per_s(self) -> float:
        """``-Re(s_0)`` [1/s]: the error's exponential decay rate (< 0: growth)."""
        return -self.roots[0].real

    def as_dict(self) -> dict[str, object]:
        """JSON-ready dictionary (complex numbers as ``[re, im]``)."""
        return {
            'delay_s': self.delay_s,
            'lambda': self.lambda_per_s,
            'lambda_delay_product': self.product,
            'stable': self.stable,
            'lambda_min': 0.0,
            'lambda_max': self.lambda_max,
            'lambda_fastest': self.lambda_fastest,
            'margin': self.margin,
            'rightmost_root': [self.roots[0].real, self.roots[0].imag],
            'decay_rate_per_s': self.decay_rate_per_s,
            'roots': [[r.real, r.imag] for r in self.roots],
        }


def analyse(
    delay_s: float, lambda_per_s: float | None = None, n_branches: int = 5
) -> StabilityReport:
    """Lambert W analysis of the observer for one delay and gain.

    Parameters
    ----------
    delay_s : float
        Delay t_d [s], > 0.
    lambda_per_s : float or None
        Gain [1/s], != 0; ``None`` analyses the fastest gain ``1/(e*t_d)``.
    n_branches : int
        Number of roots reported [-].

    Returns
    -------
    StabilityReport
    """
    td = _check_delay(delay_s, 'delay')
    lam = fastest_lambda(td) if lambda_per_s is None else _check_nonzero_lambda(lambda_per_s)
    roots = tuple(complex(r) for r in characteristic_roots(lam, td, n_branches))
    return StabilityReport(delay_s=td, lambda_per_s=lam, roots=roots)

# SPDX-License-Identifier: Apache-2.0
"""Exceptions of the ``fcev_observer`` package.

Every error raised on bad user input derives from :class:`FcevObserverError`, so that
command lines and nodes can catch one type and print one line; :data:`CHECKS` raises the
observer's :class:`ParameterError` (a :class:`fcev_common.errors.ParameterError`).
"""

from __future__ import annotations

import math

from fcev_common import errors
from fcev_common.checks import Checks

__all__ = [
    'CHECKS',
    'FcevObserverError',
    'ParameterError',
    'TraceError',
    'UnstableGainError',
]


class FcevObserverError(errors.FcevError):
    """Base class of all errors of the ``fcev_observer`` package."""


class ParameterError(FcevObserverError, errors.ParameterError):
    """An observer or link configuration value outside its allowed range (see the base class)."""


class TraceError(FcevObserverError, errors.InputFileError):
    """A delay trace file cannot be read or holds no usable delay: ``TraceError(path, reason)``."""

    what = 'trace file'


class UnstableGainError(ParameterError):
    """The observer gain is outside the stable range for the configured delay.

    Parameters
    ----------
    name : str
        Dotted name of the gain parameter.
    lambda_per_s : float
        Observer gain lambda [1/s].
    delay_s : float
        One-way delay the observer works against [s].
    """

    def __init__(self, name: str, lambda_per_s: float, delay_s: float) -> None:
        lambda_max = math.pi / 2.0 / delay_s if delay_s > 0 else math.inf
        self.lambda_per_s = lambda_per_s
        self.delay_s = delay_s
        self.lambda_max_per_s = lambda_max
        allowed = (
            f'in the stable range 0 < lambda < pi/(2*t_d) = {lambda_max:.6g} for the '
            f'delay t_d = {delay_s:g} s (lambda*t_d = {lambda_per_s * delay_s:.4g}, '
            'stable for 0 < lambda*t_d < pi/2 = 1.5708; set allow_unstable: true to '
            'run it anyway)'
        )
        super().__init__(name, lambda_per_s, '1/s', allowed)


#: The parameter checks of :mod:`fcev_common.checks`, raising the observer's errors.
CHECKS = Checks(ParameterError)

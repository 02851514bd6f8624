"""Exceptions of the ``fcev_observer`` package.

Every error raised on bad user input derives from :class:`FcevObserverError`, so that
command lines and nodes can catch one type and print one line.
"""

from __future__ import annotations

__all__ = [
    "FcevObserverError",
    "ParameterError",
    "TraceError",
    "UnstableGainError",
]


class FcevObserverError(Exception):
    """Base class of all errors of the ``fcev_observer`` package."""


class ParameterError(FcevObserverError, ValueError):
    """A configuration value is missing, of the wrong type or outside its range.

    Parameters
    ----------
    name : str
        Dotted name of the parameter, e.g. ``link.jitter.std_s``.
    value : object
        The value that was given.
    unit : str
        Unit of the parameter, e.g. ``s`` or ``-``.
    allowed : str
        Human readable allowed range, e.g. ``a float in [0, 10]``.
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f"{name} = {value!r}: must be {allowed} [{unit}]")


class TraceError(FcevObserverError):
    """A delay trace file cannot be read or holds no usable delay."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"trace file {path}: {reason}")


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
        import math

        lambda_max = math.pi / 2.0 / delay_s if delay_s > 0 else math.inf
        self.lambda_per_s = lambda_per_s
        self.delay_s = delay_s
        self.lambda_max_per_s = lambda_max
        allowed = (
            f"in the stable range 0 < lambda < pi/(2*t_d) = {lambda_max:.6g} for the "
            f"delay t_d = {delay_s:g} s (lambda*t_d = {lambda_per_s * delay_s:.4g}, "
            "stable for 0 < lambda*t_d < pi/2 = 1.5708; set allow_unstable: true to "
            "run it anyway)"
        )
        super().__init__(name, lambda_per_s, "1/s", allowed)

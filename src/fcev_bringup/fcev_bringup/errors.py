"""Exceptions of the ``fcev_bringup`` package.

Every error raised on purpose by the engine, the experiment loader, the bag writer and the
command line derives from :class:`FcevBringupError`; command lines print its message on one
line and exit with code 2.
"""

from __future__ import annotations

__all__ = [
    "BagWriterError",
    "ExperimentError",
    "FcevBringupError",
    "ParameterError",
]


class FcevBringupError(Exception):
    """Base class of the errors of ``fcev_bringup``."""


class ParameterError(FcevBringupError, ValueError):
    """A configuration value outside its allowed range.

    Parameters
    ----------
    name : str
        Dotted name of the parameter, e.g. ``link.site1_to_site2.delay_s``.
    value : object
        The offending value.
    unit : str
        Unit of the value, ``-`` when dimensionless.
    allowed : str
        Human-readable description of the allowed values.

    Notes
    -----
    The message reads ``step_s = -0.01: must be a float in (0, 1] [s]`` (``allowed`` is
    the part after "must be").
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f"{name} = {value!r}: must be {allowed} [{unit}]")


class ExperimentError(FcevBringupError):
    """An experiment file that cannot be read or resolved (syntax, missing file, unknown key)."""


class BagWriterError(FcevBringupError):
    """A bag that cannot be written (existing directory, unordered times, unknown topic)."""

"""Exceptions of the site-1 models (drive cycle, driver, ECU, fuel cell, battery)."""

from __future__ import annotations

__all__ = [
    "FcevSite1Error",
    "ParameterError",
    "UnknownParameterError",
    "ConfigFileError",
    "CycleError",
]


class FcevSite1Error(Exception):
    """Base class of every error raised by :mod:`fcev_site1`."""


class ParameterError(FcevSite1Error, ValueError):
    """A parameter value is outside its allowed range.

    Parameters
    ----------
    name : str
        Dotted parameter name, e.g. ``fuel_cell.n_cells``.
    value : object
        The rejected value.
    unit : str
        Unit of the parameter, ``-`` for dimensionless values.
    allowed : str
        Human-readable allowed range, e.g. ``an integer in [1, 1000]``.
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f"{name} = {value!r}: must be {allowed} [{unit}]")


class UnknownParameterError(FcevSite1Error, KeyError):
    """A parameter file or override names a parameter site 1 does not have.

    Parameters
    ----------
    name : str
        The unknown dotted name.
    source : str
        Where the name came from (file path, ``preset`` or ``overrides``).
    suggestion : str or None
        The closest known parameter name, if any.
    """

    def __init__(self, name: str, source: str, suggestion: str | None) -> None:
        self.name = name
        self.source = source
        self.suggestion = suggestion
        hint = f" (did you mean {suggestion}?)" if suggestion else ""
        self.message = f"{name}: unknown site-1 parameter in {source}{hint}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class ConfigFileError(FcevSite1Error):
    """A site-1 parameter file cannot be read or has the wrong layout."""


class CycleError(FcevSite1Error, ValueError):
    """A drive-cycle file or array is malformed.

    Parameters
    ----------
    source : str
        File path (or ``<array>``) the cycle came from.
    line : int or None
        1-based line number in the file, ``None`` if the problem is not tied to a line.
    reason : str
        What is wrong.
    """

    def __init__(self, source: str, line: int | None, reason: str) -> None:
        self.source = source
        self.line = line
        self.reason = reason
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {reason}")

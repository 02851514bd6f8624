"""Exceptions of the site-2 models (e-motors and vehicle)."""

from __future__ import annotations

__all__ = ["FcevSite2Error", "ParameterError", "UnknownParameterError", "ConfigFileError"]


class FcevSite2Error(Exception):
    """Base class of every error raised by :mod:`fcev_site2`."""


class ParameterError(FcevSite2Error, ValueError):
    """A parameter value is outside its allowed range.

    Parameters
    ----------
    name : str
        Dotted parameter name, e.g. ``vehicle.mass_kg``.
    value : object
        The rejected value.
    unit : str
        Unit of the parameter, ``-`` for dimensionless values.
    allowed : str
        Human-readable allowed range, e.g. ``a number in (0, 100000]``.
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f"{name} = {value!r}: must be {allowed} [{unit}]")


class UnknownParameterError(FcevSite2Error, KeyError):
    """A parameter file or override names a parameter site 2 does not have.

    Parameters
    ----------
    name : str
        The unknown dotted name.
    source : str
        Where the name came from (file path or ``overrides``).
    suggestion : str or None
        The closest known parameter name, if any.
    """

    def __init__(self, name: str, source: str, suggestion: str | None) -> None:
        self.name = name
        self.source = source
        hint = f" (did you mean {suggestion}?)" if suggestion else ""
        self.message = f"{name}: unknown site-2 parameter in {source}{hint}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class ConfigFileError(FcevSite2Error):
    """A site-2 parameter file cannot be read or has the wrong layout."""

# SPDX-License-Identifier: Apache-2.0
"""Base exceptions of the FCEV platform: bad input names the parameter, the unit and the range.

Every error a package raises on purpose for bad input derives from :class:`FcevError`, so
that a command line or a node can print its message on one line (command lines exit with
code 2). A package that needs its own exception types (to catch only its own errors)
derives thin subclasses from these, e.g. ``class ParameterError(FcevSite1Error,
fcev_common.errors.ParameterError)``, and hands them to :class:`fcev_common.checks.Checks`,
which raises them.
"""

from __future__ import annotations

__all__ = [
    'ConfigFileError',
    'FcevError',
    'InputFileError',
    'ParameterError',
    'UnknownParameterError',
]


class FcevError(Exception):
    """Base class of every error the platform raises on purpose for bad input."""


class ParameterError(FcevError, ValueError):
    """A parameter value is missing, of the wrong type or outside its allowed range.

    Parameters
    ----------
    name : str
        Dotted parameter name, e.g. ``fuel_cell.n_cells`` or ``link.site1_to_site2.delay_s``.
    value : object
        The rejected value.
    unit : str
        Unit of the parameter, ``-`` when dimensionless.
    allowed : str
        The allowed values in words, the part after "must be", e.g. ``an integer in [1, 1000]``.

    Notes
    -----
    The message reads ``fuel_cell.n_cells = -3: must be an integer in [1, 1000] [-]``.
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f'{name} = {value!r}: must be {allowed} [{unit}]')


class UnknownParameterError(FcevError, KeyError):
    """A parameter file or an override names a parameter that does not exist.

    Parameters
    ----------
    name : str
        The unknown dotted name.
    source : str
        Where the name came from (file path, ``preset`` or ``overrides``).
    suggestion : str or None
        The closest known parameter name, if any.
    owner : str
        Whose parameters, for the message (e.g. ``site-1``); empty for none.
    """

    def __init__(self, name: str, source: str, suggestion: str | None, owner: str = '') -> None:
        self.name = name
        self.source = source
        self.suggestion = suggestion
        hint = f' (did you mean {suggestion}?)' if suggestion else ''
        what = f'{owner} parameter' if owner else 'parameter'
        self.message = f'{name}: unknown {what} in {source}{hint}'
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class ConfigFileError(FcevError):
    """A parameter file cannot be read or has the wrong layout (the message names the file)."""


class InputFileError(FcevError):
    """An input file (a bag, a delay trace) cannot be read or holds nothing usable.

    Parameters
    ----------
    path : str
        Path of the file or directory.
    reason : str
        What is wrong with it.

    Notes
    -----
    The message reads ``<what> <path>: <reason>``, ``what`` being the class attribute
    :attr:`what` (``file`` here; a subclass names its kind of file, e.g. ``bag``).
    """

    what = 'file'

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f'{self.what} {path}: {reason}')

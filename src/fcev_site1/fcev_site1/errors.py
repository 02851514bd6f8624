# SPDX-License-Identifier: Apache-2.0
"""Exceptions of the site-1 models (drive cycle, driver, ECU, fuel cell, battery).

The parameter errors are the platform's (:mod:`fcev_common.errors`), as site-1 types so
that ``except FcevSite1Error`` catches every site-1 input error;
:data:`CHECKS` raises them.
"""

from __future__ import annotations

from fcev_common import errors
from fcev_common.checks import Checks

__all__ = [
    'FcevSite1Error',
    'ParameterError',
    'UnknownParameterError',
    'ConfigFileError',
    'CycleError',
    'CHECKS',
]


class FcevSite1Error(errors.FcevError):
    """Base class of every error raised by :mod:`fcev_site1`."""


class ParameterError(FcevSite1Error, errors.ParameterError):
    """A site-1 parameter value outside its allowed range (see the base class)."""


class UnknownParameterError(FcevSite1Error, errors.UnknownParameterError):
    """A parameter file or override names a parameter site 1 does not have."""


class ConfigFileError(FcevSite1Error, errors.ConfigFileError):
    """A site-1 parameter file cannot be read or has the wrong layout."""


#: The parameter checks of :mod:`fcev_common.checks`, raising the site-1 errors.
CHECKS = Checks(ParameterError, UnknownParameterError, ConfigFileError, owner='site-1')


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
        where = f'{source}:{line}' if line is not None else source
        super().__init__(f'{where}: {reason}')

# SPDX-License-Identifier: Apache-2.0
"""Exceptions of the site-2 models (e-motors and vehicle).

The parameter errors are the platform's (:mod:`fcev_common.errors`), as site-2 types so
that ``except FcevSite2Error`` catches every site-2 input error;
:data:`CHECKS` raises them.
"""

from __future__ import annotations

from fcev_common import errors
from fcev_common.checks import Checks

__all__ = ['FcevSite2Error', 'ParameterError', 'UnknownParameterError', 'ConfigFileError', 'CHECKS']


class FcevSite2Error(errors.FcevError):
    """Base class of every error raised by :mod:`fcev_site2`."""


class ParameterError(FcevSite2Error, errors.ParameterError):
    """A site-2 parameter value outside its allowed range (see the base class)."""


class UnknownParameterError(FcevSite2Error, errors.UnknownParameterError):
    """A parameter file or override names a parameter site 2 does not have."""


class ConfigFileError(FcevSite2Error, errors.ConfigFileError):
    """A site-2 parameter file cannot be read or has the wrong layout."""


#: The parameter checks of :mod:`fcev_common.checks`, raising the site-2 errors.
CHECKS = Checks(ParameterError, UnknownParameterError, ConfigFileError, owner='site-2')

# SPDX-License-Identifier: Apache-2.0
"""Exceptions of the rig emulator.

The parameter errors are the platform's (:mod:`fcev_common.errors`), as rig types so that
``except FcevRigError`` catches every rig input error; :data:`CHECKS` raises them.
"""

from __future__ import annotations

from fcev_common import errors
from fcev_common.checks import Checks

__all__ = ['CHECKS', 'ConfigFileError', 'FcevRigError', 'ParameterError', 'UnknownParameterError']


class FcevRigError(errors.FcevError):
    """Base class of every error raised by :mod:`fcev_rig`."""


class ParameterError(FcevRigError, errors.ParameterError):
    """A rig parameter value outside its allowed range (see the base class)."""


class UnknownParameterError(FcevRigError, errors.UnknownParameterError):
    """Rig parameters name a parameter the rig does not have."""


class ConfigFileError(FcevRigError, errors.ConfigFileError):
    """A rig parameter file cannot be read or has the wrong layout."""


#: The parameter checks of :mod:`fcev_common.checks`, raising the rig errors.
CHECKS = Checks(ParameterError, UnknownParameterError, ConfigFileError, owner='rig')

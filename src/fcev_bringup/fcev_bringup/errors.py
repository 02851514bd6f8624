# SPDX-License-Identifier: Apache-2.0
"""Exceptions of the ``fcev_bringup`` package.

Every error raised on purpose by the engine, the experiment loader, the bag writer and the
command line derives from :class:`FcevBringupError`; command lines print its message on one
line and exit with code 2. :data:`CHECKS` raises the bringup :class:`ParameterError` (a
:class:`fcev_common.errors.ParameterError`, message ``step_s = -0.01: must be a number in
(0, 1] [s]``).
"""

from __future__ import annotations

from fcev_common import errors
from fcev_common.checks import Checks

__all__ = [
    'BagWriterError',
    'CHECKS',
    'ExperimentError',
    'FcevBringupError',
    'ParameterError',
]


class FcevBringupError(errors.FcevError):
    """Base class of the errors of ``fcev_bringup``."""


class ParameterError(FcevBringupError, errors.ParameterError):
    """A configuration value outside its allowed range (see the base class)."""


class ExperimentError(FcevBringupError):
    """An experiment file that cannot be read or resolved (syntax, missing file, unknown key)."""


class BagWriterError(FcevBringupError):
    """A bag that cannot be written (existing directory, unordered times, unknown topic)."""


#: The parameter checks of :mod:`fcev_common.checks`, raising the bringup errors.
CHECKS = Checks(ParameterError)

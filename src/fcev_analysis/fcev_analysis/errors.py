# SPDX-License-Identifier: Apache-2.0
"""Errors of the analysis package.

Every error the analysis raises for bad input derives from :class:`FcevAnalysisError`,
so that a command line can print its message on one line and exit with code 2. The
parameter and file errors are the platform's (:mod:`fcev_common.errors`) as analysis types.
"""

from __future__ import annotations

from fcev_common import errors

__all__ = [
    'BagError',
    'FcevAnalysisError',
    'ParameterError',
    'RunSetError',
    'StudyFileError',
    'TopicError',
]


class FcevAnalysisError(errors.FcevError):
    """Base class of all analysis errors."""


class ParameterError(FcevAnalysisError, errors.ParameterError):
    """An analysis parameter outside its allowed range (see the base class)."""


class BagError(FcevAnalysisError, errors.InputFileError):
    """A bag cannot be read (missing, corrupt, truncated or undecodable): ``BagError(bag, reason)``.

    The message reads ``bag <path>: <reason>``.
    """

    what = 'bag'


class TopicError(BagError):
    """A topic the analysis needs is missing from a bag or has unusable content.

    Parameters
    ----------
    bag : str
        Path of the bag directory.
    topic : str
        Topic name, e.g. ``/site2/vehicle/state``.
    reason : str
        What is wrong with it.
    """

    def __init__(self, bag: str, topic: str, reason: str) -> None:
        self.topic = topic
        super().__init__(bag, f'topic {topic}: {reason}')


class RunSetError(FcevAnalysisError):
    """Runs that do not belong together, or a study matrix with a missing run."""


class StudyFileError(FcevAnalysisError, errors.InputFileError):
    """The study's published tables cannot be read or have the wrong shape:
    ``StudyFileError(path, reason)``.

    The message reads ``study file <path>: <reason>``; the reason starts with the key at
    fault, e.g. ``p_n.battery_power: must be a list of 3 rows ...``.
    """

    what = 'study file'

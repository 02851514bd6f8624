"""Errors of the analysis package.

Every error the analysis raises for bad input derives from :class:`FcevAnalysisError`,
so that a command line can print its message on one line and exit with code 2.
"""

from __future__ import annotations

__all__ = [
    'BagError',
    'FcevAnalysisError',
    'ParameterError',
    'RunSetError',
    'TopicError',
]


class FcevAnalysisError(Exception):
    """Base class of all analysis errors."""


class ParameterError(FcevAnalysisError, ValueError):
    """A parameter is outside its allowed range.

    Parameters
    ----------
    name : str
        Parameter name, e.g. ``window_s``.
    value : object
        Offending value.
    unit : str
        Unit of the parameter, ``-`` when dimensionless.
    allowed : str
        Allowed range in words, e.g. ``a pair (start, stop) with 0 <= start < stop``.
    """

    def __init__(self, name: str, value: object, unit: str, allowed: str) -> None:
        self.name = name
        self.value = value
        self.unit = unit
        self.allowed = allowed
        super().__init__(f'{name} = {value!r}: must be {allowed} [{unit}]')


class BagError(FcevAnalysisError):
    """A bag cannot be read (missing, corrupt, truncated or undecodable).

    Parameters
    ----------
    bag : str
        Path of the bag directory or file.
    reason : str
        What is wrong with it.
    """

    def __init__(self, bag: str, reason: str) -> None:
        self.bag = bag
        self.reason = reason
        super().__init__(f'bag {bag}: {reason}')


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

"""Errors raised for bad input. Each message names the file and the element."""
from __future__ import annotations

__all__ = ["PatternError"]


class PatternError(ValueError):
    """A crease pattern that cannot be used, with where and why.

    Parameters
    ----------
    message : str
        What is wrong, in words an operator can act on.
    where : object, optional
        A :class:`~planner.crease_pattern.SourceRef` or a file name, put in front of the
        message.
    """

    def __init__(self, message: str, where: object = None):
        self.where = where
        self.reason = message
        super().__init__(f"{where}: {message}" if where is not None else message)

"""The errors of calibration, in the project's one error family.

Both are :class:`stringfold.planner.InputError` (so also :class:`ValueError`), exit code 2
on the command line (:data:`stringfold.planner.EXIT_BAD_INPUT`): a file, a measurement or
an image a user can fix. The CLI (:func:`stringfold.planner.cli.main`) turns them into one
line on stderr; calibration's commands do not catch them.

- :class:`CalibrationError`: a calibration file, option or measurement that cannot be used
  (a damaged ``camera.json``, too few board views, a fit the measurements contradict);
- :class:`TrackingError`: an image that cannot be matched to the plan (too few markers).
"""
from __future__ import annotations

from stringfold.planner import InputError

__all__ = ["CalibrationError", "TrackingError"]


class CalibrationError(InputError):
    """Calibration input that cannot be used, with where and why.

    Parameters
    ----------
    message : str
        What is wrong, in words an operator can act on.
    where : object, optional
        A file name (and field), put in front of the message.
    """

    def __init__(self, message: str, where: object = None):
        self.where = where
        self.reason = message
        super().__init__(f"{where}: {message}" if where is not None else message)


class TrackingError(CalibrationError):
    """The image cannot be matched to the plan (too few markers, ...)."""

"""The errors of calibration, in the project's one error family.

The first two are :class:`stringfold.planner.InputError` (so also :class:`ValueError`),
exit code 2 on the command line (:data:`stringfold.planner.EXIT_BAD_INPUT`): a file, a measurement or
an image a user can fix. The CLI (:func:`stringfold.planner.cli.main`) turns them into one
line on stderr; calibration's commands do not catch them.

- :class:`CalibrationError`: a calibration file, option or measurement that cannot be used
  (a damaged ``camera.json``, too few board views, a fit the measurements contradict);
- :class:`TrackingError`: an image that cannot be matched to the plan (too few markers);
- :class:`CalibrationInterrupted`: Ctrl-C during a winch procedure (exit code 130, the
  project's code for an interrupt), saying the servo is torque-off and nothing was written;
  a :class:`stringfold.planner.StringfoldError`, not an input error: nothing was wrong
  with the input.
"""
from __future__ import annotations

from stringfold.planner import EXIT_INTERRUPTED, InputError, StringfoldError

__all__ = ["CalibrationError", "CalibrationInterrupted", "TrackingError"]


class CalibrationError(InputError):
    """Calibration input that cannot be used: ``CalibrationError(message, where=None)``, the
    file name (and field) in front of the message."""


class TrackingError(CalibrationError):
    """The image cannot be matched to the plan (too few markers, ...)."""


class CalibrationInterrupted(StringfoldError):
    """Ctrl-C during a calibration: one line, exit code 130 (not a traceback)."""

    exit_code = EXIT_INTERRUPTED

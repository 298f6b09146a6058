"""The error family of stringfold, and the exit codes of its commands.

Every error a user can cause (a bad file, option or configuration; a fault of the rig's
hardware; a measurement that cannot be fitted) is a :class:`StringfoldError`, whatever the
package that raises it, and carries the exit code the ``stringfold`` command ends with.
The CLI (:func:`stringfold.planner.cli.main`) maps them to a one-line message and that code
in one place; anything else is a bug and keeps its traceback.

The base lives here because every package may import the planner and the planner none of
the others.

==========================  ====  ===================================================
exit code                   code  meaning
==========================  ====  ===================================================
:data:`EXIT_OK`             0     done
:data:`EXIT_ERROR`          1     an unexpected error (a bug: the traceback is shown)
:data:`EXIT_BAD_INPUT`      2     bad input, found before anything was written or moved
:data:`EXIT_VERDICT`        3     the work ran, and its verdict is "no" (a plan that does
                                  not validate with ``--require-valid``; a sheet that
                                  deviates from the plan)
:data:`EXIT_FAULT`          4     a hardware or run fault (the servos were made safe)
:data:`EXIT_INTERRUPTED`    130   Ctrl-C
==========================  ====  ===================================================
"""
from __future__ import annotations

__all__ = [
    "EXIT_BAD_INPUT", "EXIT_ERROR", "EXIT_FAULT", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_VERDICT",
    "InputError", "PatternError", "StringfoldError",
]

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_BAD_INPUT = 2
EXIT_VERDICT = 3
EXIT_FAULT = 4
EXIT_INTERRUPTED = 130


class StringfoldError(Exception):
    """Base of every error a user can cause; :attr:`exit_code` is what the CLI exits with."""

    exit_code: int = EXIT_ERROR


class InputError(StringfoldError, ValueError):
    """Bad input: a file, an option or a configuration that cannot be used as it is, with
    where and why.

    Parameters
    ----------
    message : str
        What is wrong, in words an operator can act on.
    where : object, optional
        Where: a file name (with a line or field), or a
        :class:`~stringfold.planner.patterns.model.SourceRef`; put in front of the message.
    """

    exit_code = EXIT_BAD_INPUT

    def __init__(self, message: str, where: object = None):
        self.where = where
        self.reason = message
        super().__init__(f"{where}: {message}" if where is not None else message)


class PatternError(InputError):
    """A crease pattern (or a file made from one) that cannot be used, with where and why."""

"""The rig's exceptions, in one place, in stringfold's error family.

``RigError`` is the base of all of them and a
:class:`~stringfold.planner.errors.StringfoldError` with exit code
:data:`~stringfold.planner.errors.EXIT_FAULT` (4): the CLI turns any of them into one line
and that code. Bus errors (:class:`CommError`, :class:`ServoStatusError`,
:class:`HardwareAlert`, :class:`PortError`) come from :mod:`rig.motors_bus`;
:class:`EnvelopeError` and :class:`RigInputError` are bad input found before anything moves
(also :class:`~stringfold.planner.errors.InputError`, exit 2), and so is a port that cannot
be opened; :class:`RunStopped` is a run that a fault stopped (the servos have been made
safe when it is raised); :class:`PortLostError` is the serial port gone during a run (an
adapter unplugged, the emulated bus killed: exit 4); :class:`OpenRunError` and
:class:`ResumeRefused` refuse to move a rig whose journal says its threads are reeled or
whose servos are not where the journal left them (exit 2, nothing moved).
"""
from __future__ import annotations

from collections.abc import Iterable

from stringfold.planner import EXIT_BAD_INPUT, EXIT_FAULT, InputError, StringfoldError

__all__ = [
    "CommError",
    "EnvelopeError",
    "HardwareAlert",
    "OpenRunError",
    "PortError",
    "PortLostError",
    "ResumeRefused",
    "RigError",
    "RigInputError",
    "RunStopped",
    "ServoStatusError",
]


def _ids_text(ids: Iterable[int]) -> str:
    ids = list(ids)
    return ("servo " if len(ids) == 1 else "servos ") + ", ".join(str(i) for i in ids)


class RigError(StringfoldError):
    """Base class of the rig's errors: a hardware or run fault (exit code 4)."""

    exit_code = EXIT_FAULT


class RigInputError(RigError, InputError):
    """Bad input (a config file, a schedule that does not fit the winches, ...): exit code 2.

    Also an :class:`~stringfold.planner.errors.InputError` (and so a ``ValueError``).
    """

    # set here: the MRO (RigError before InputError) would otherwise give EXIT_FAULT
    exit_code = EXIT_BAD_INPUT


class PortError(RigError):
    """The serial port cannot be opened or set to the baud rate (a wrong path or rate given
    by the operator: exit code 2)."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, port: str, why: str) -> None:
        self.port = port
        super().__init__(f"serial port {port}: {why}")


class CommError(RigError):
    """No valid reply after every try.

    Attributes
    ----------
    ids : list of int
        The servos that did not answer (for a sync read: the first silent one and those
        after it, whose replies the SDK could not tell apart).
    instruction : str
    tries : int
    sdk_message : str
    partial : dict
        For a sync read, servo ID -> data of the servos that did answer (last try).
    """

    def __init__(self, ids: Iterable[int], instruction: str, tries: int, sdk_message: str,
                 partial: dict | None = None) -> None:
        self.ids = list(ids)
        self.partial = dict(partial or {})  # what the servos before the silent one sent
        self.instruction = instruction
        self.tries = tries
        self.sdk_message = sdk_message
        super().__init__(f"{_ids_text(self.ids)}: {instruction} failed after {tries} "
                         f"tr{'y' if tries == 1 else 'ies'}: {sdk_message}")


class ServoStatusError(RigError):
    """A servo answered with an error number in its status packet.

    Attributes
    ----------
    servo_id : int
    instruction : str
    error : int
        The status packet's error byte.
    names : list of str
        Its bits by name (e.g. ``["access", "alert"]``).
    """

    def __init__(self, servo_id: int, instruction: str, error: int, names: list[str]) -> None:
        self.servo_id = servo_id
        self.instruction = instruction
        self.error = error
        self.names = names
        super().__init__(f"servo {servo_id}: {instruction} refused: status error "
                         f"0x{error:02x} ({', '.join(names)})")


class HardwareAlert(RigError):
    """The Alert bit was set in the status of these servos: read Hardware Error Status (70).

    The transaction itself succeeded: ``values`` holds what was read (servo ID -> value),
    empty for writes.
    """

    def __init__(self, ids: Iterable[int], instruction: str, values: dict | None = None) -> None:
        self.ids = sorted(ids)
        self.instruction = instruction
        self.values = dict(values or {})
        super().__init__(f"{_ids_text(self.ids)}: hardware error alert in the status of "
                         f"{instruction} (read Hardware Error Status, address 70)")


class EnvelopeError(RigInputError):
    """A schedule row or a command outside the safety envelope.

    Attributes
    ----------
    loop : str
        The loop (thread) name, e.g. ``"L2"``, or the winch.
    row : int or None
        Schedule row (None for a live command).
    time_s : float
    limit : str
        Which limit and its value.
    """

    def __init__(self, loop: str, row: int | None, time_s: float, limit: str, detail: str) -> None:
        self.loop = loop
        self.row = row
        self.time_s = time_s
        self.limit = limit
        where = f"row {row} (t = {time_s:.3f} s)" if row is not None else f"t = {time_s:.3f} s"
        super().__init__(f"{loop}, {where}: {detail} is beyond {limit}")


class RunStopped(RigError):
    """A run stopped by a fault; the servos have been made safe (torque off).

    Attributes
    ----------
    reason : str
    servo_ids : list of int
        The servos the fault concerns.
    run_log : rig.run_log.RunLog
        What was commanded and measured until the stop.
    """

    def __init__(self, reason: str, servo_ids: Iterable[int] = (), run_log=None) -> None:
        self.reason = reason
        self.servo_ids = list(servo_ids)
        self.run_log = run_log
        super().__init__(reason)


class PortLostError(RigError):
    """The serial port failed under a transaction (I/O error, adapter unplugged, the
    emulated bus gone): exit code 4. Nothing more can be sent; the servos' Bus Watchdog
    stops them.

    Attributes
    ----------
    port : str
    cause_text : str
        What the operating system said.
    """

    def __init__(self, port: str, cause_text: str) -> None:
        self.port = port
        self.cause_text = cause_text
        super().__init__(f"serial port {port} lost ({cause_text}): the adapter was unplugged "
                         "or the bus went away")


class OpenRunError(RigInputError):
    """``rig run`` refused: the journal holds a run of this rig that left its threads reeled
    (unfinished, or completed and holding them). Exit code 2, nothing moved.

    Attributes
    ----------
    run_id : int
    state : str
        ``"unfinished"`` or ``"holding"``.
    """

    def __init__(self, run_id: int, state: str, message: str) -> None:
        self.run_id = run_id
        self.state = state
        super().__init__(message)


class ResumeRefused(RigInputError):
    """``rig resume`` refused before anything moved: the run cannot be continued (finished,
    abandoned, another rig, or a servo not where the journal left it). Exit code 2."""

"""A Protocol 2.0 Dynamixel bus over dynamixel_sdk, with one lock and one error policy.

:class:`MotorsBus` wraps ``PortHandler``/``PacketHandler(2.0)`` and the group classes.
Every bus transaction (one instruction and its replies) runs under one
``threading.Lock``, so several threads (a control loop, an operator's stop) may share a
bus. Errors are decided in one place (:meth:`MotorsBus.transact`):

- no valid reply after ``num_retry + 1`` tries: :class:`~rig.errors.CommError` naming the
  servo IDs, the instruction, the number of tries and the SDK's message (after every
  failed try the input is drained, so a late reply is never taken for the next one's);
- an error number in a status packet: :class:`~rig.errors.ServoStatusError` naming the
  error bits (not retried: the servo heard and refused);
- the Alert bit (0x80) in a status: :class:`~rig.errors.HardwareAlert` with the servo IDs
  and the values read, unless ``allow_alert=True`` (then the IDs are only recorded in
  :attr:`MotorsBus.alerts`); callers then read Hardware Error Status (70);
- the port itself failing (``OSError`` such as EIO, ``termios.error``, pyserial's
  ``SerialException``: an adapter unplugged, the emulated bus killed):
  :class:`~rig.errors.PortLostError` at once (exit 4), and :attr:`MotorsBus.lost` is set, so
  every later transaction fails the same way at once instead of waiting for timeouts.

Registers are :class:`rig.registers.Reg` members or raw ``(address, size)`` pairs; values
of signed registers (present position, velocity, current, goals) are decoded as such.

The port is a device path (the bus makes the SDK's ``PortHandler``, with the waiting byte
I/O of :mod:`rig.waiting_port`) or a ``PortHandler``
already made (any subclass, e.g. an emulated bus's virtual wire); the SDK's
``PacketHandler`` and group classes run unmodified on either. The one wait of the bus,
the drain, is on its :attr:`MotorsBus.time_source` (:mod:`rig.time_source`), the clock a
:class:`~rig.fold_runner.FoldRunner` on this bus runs on too.
"""
from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Iterable, Mapping

from .errors import (
    CommError,
    HardwareAlert,
    PortError,
    PortLostError,
    RigInputError,
    ServoStatusError,
)
from .bus_groups import (
    ReadKind,
    addr_size,
    decode_value,
    encode_value,
    group_sync_read,
    group_sync_write,
    reg_name,
)
from .packet_speed import skip_stuffing, table_update_crc
from .registers import ALERT_BIT, FACTORY_BAUD, status_error_names
from .time_source import WALL_CLOCK, TimeSource, check_time_source
from .usb_latency import USB_SERIAL_SYSFS, check_latency_timer
from .waiting_port import waiting_port_handler

log = logging.getLogger(__name__)

__all__ = ["CommError", "HardwareAlert", "MotorsBus", "PORT_FAILURES", "PortError",
           "PortLostError", "ServoStatusError", "waiting_port_handler"]


def _port_failures() -> tuple[type[BaseException], ...]:
    """What a serial port raises when it goes away (termios.error is no OSError)."""
    kinds: list[type[BaseException]] = [OSError]
    try:
        import termios

        kinds.append(termios.error)
    except ImportError:  # not on a POSIX system
        pass
    try:
        import serial

        kinds.append(serial.SerialException)
    except ImportError:
        pass
    return tuple(kinds)


#: The exceptions that mean the port itself failed (:class:`PortLostError`).
PORT_FAILURES = _port_failures()


#: After a failed try, wait this long (s) and then discard what arrived: a late reply to
#: the failed request would otherwise be taken for the reply to the next one (Protocol 2.0
#: status packets carry no sequence number; same ID, same length: indistinguishable).
DRAIN_S = 0.03
BROADCAST_ID = 0xFE


class MotorsBus:
    """Dynamixel servos on one serial port (Protocol 2.0).

    Parameters
    ----------
    port : str or dynamixel_sdk.PortHandler, optional
        Device path (``/dev/ttyUSB0``, a pty ``/dev/pts/N``), or a ``PortHandler`` (an
        instance of it or of a subclass; opened by :meth:`connect` unless it is open
        already, and then closed by :meth:`disconnect` only if :meth:`connect` opened it).
    ids : iterable of int
        The servos this bus talks to by default (sync reads and writes).
    baud : int
        Line speed in bit/s (the servos' Baud Rate register must match).
    port_handler : dynamixel_sdk.PortHandler, optional
        The same as passing the handler as ``port`` (give one of the two).
    time_source : TimeSource
        Where the bus waits (the drain after a failed try; :mod:`rig.time_source`).
    usb_serial_sysfs : path
        Where :meth:`connect` looks for a device path's USB latency timer (Linux;
        :mod:`rig.usb_latency`; a test gives a fake folder).

    Raises
    ------
    RigInputError
        Servo IDs that repeat or lie outside 0..252, no port or two, or a port that is
        neither a path nor a ``PortHandler``.

    Examples
    --------
    >>> with MotorsBus("/dev/ttyUSB0", [1, 2], baud=1_000_000) as bus:  # doctest: +SKIP
    ...     bus.sync_read(Reg.PRESENT_POSITION)
    {1: 2048, 2: 6144}
    >>> with LockstepBus.from_ids([1, 2], baud=1_000_000) as sim:  # doctest: +SKIP
    ...     with MotorsBus(sim.port_handler(), [1, 2], baud=1_000_000,
    ...                    time_source=sim.clock) as bus:
    ...         bus.ping(1)
    1020
    """

    def __init__(self, port=None, ids: Iterable[int] | None = None, *,
                 baud: int = FACTORY_BAUD, port_handler=None,
                 time_source: TimeSource = WALL_CLOCK,
                 usb_serial_sysfs=USB_SERIAL_SYSFS) -> None:
        if (port is None) == (port_handler is None):
            raise RigInputError("give MotorsBus a port: a device path or a PortHandler "
                                "(one of the two)")
        if ids is None:
            raise RigInputError("give MotorsBus the servo IDs it talks to")
        handler = port_handler if port_handler is not None else port
        if isinstance(handler, (str, os.PathLike)):
            self.port = os.fspath(handler)
            self._given = None
        else:
            import dynamixel_sdk as sdk

            if not isinstance(handler, sdk.PortHandler):
                raise RigInputError(f"not a device path nor a dynamixel_sdk PortHandler: "
                                    f"{handler!r}")
            self.port = str(handler.getPortName())
            self._given = handler
        self.time_source = check_time_source(time_source)
        self.ids = [int(i) for i in ids]
        if len(set(self.ids)) != len(self.ids):
            raise RigInputError(f"servo IDs repeat: {self.ids}")
        bad = [i for i in self.ids if not 0 <= i <= 252]
        if bad:
            raise RigInputError(f"servo IDs outside 0..252: {bad}")
        self.baud = int(baud)
        self.lock = threading.Lock()
        self.alerts: dict[int, int] = {}  # servo ID -> last error byte carrying the Alert bit
        self.usb_serial_sysfs = usb_serial_sysfs
        #: The adapter's USB latency timer (ms) read at connect; None: none to read.
        self.latency_timer_ms: int | None = None
        self._port = None
        self._ph = None
        self._sdk = None
        self._opened = False  # whether connect() opened the port (so disconnect closes it)
        #: Why the port was lost (a :class:`PortLostError`), None while it works.
        self.lost: PortLostError | None = None

    # ------------------------------------------------------------------ life cycle

    @property
    def is_connected(self) -> bool:
        return self._port is not None

    def connect(self) -> MotorsBus:
        """Open the port at :attr:`baud`; for a device path on Linux, read its USB latency
        timer (:attr:`latency_timer_ms`, warned about above 1 ms, with the fix).

        Raises
        ------
        PortError
            The device does not exist or cannot be opened, or the SDK refuses the baud.
        """
        if self._port is not None:
            return self
        import dynamixel_sdk as sdk
        import serial

        port = self._given if self._given is not None else waiting_port_handler(sdk, self.port)
        opened = not port.is_open
        if opened:
            try:
                ok = port.openPort()
            except (serial.SerialException, OSError) as exc:
                raise PortError(self.port, f"cannot open it ({exc}); is the adapter plugged "
                                           "in and the path right?") from None
            if not ok:
                raise PortError(self.port, "the SDK could not open it")
        if not port.setBaudRate(self.baud):
            if opened:
                port.closePort()
            raise PortError(self.port, f"{self.baud} baud is not a rate dynamixel_sdk supports")
        self._sdk = sdk
        self._port = port
        self._opened = opened
        self._ph = sdk.PacketHandler(2.0)
        self._ph.updateCRC = table_update_crc  # the same CRC, from tables built once
        self._ph.addStuffing = skip_stuffing(self._ph.addStuffing)  # the same packets
        if self._given is None:
            self.latency_timer_ms = check_latency_timer(self.port, self.usb_serial_sysfs)
        log.info("bus %s open at %d baud, servos %s", self.port, self.baud, self.ids)
        return self

    def disconnect(self) -> None:
        """Close the port if :meth:`connect` opened it (servos are left as they are)."""
        if self._port is None:
            return
        with self.lock:
            try:
                if self._opened:
                    self._port.closePort()
            except PORT_FAILURES as exc:  # a port gone away: nothing left to close
                log.debug("closing %s: %s", self.port, exc)
            finally:
                self._port = None
                self._opened = False

    def __enter__(self) -> MotorsBus:  # noqa: PYI034 (not meant for subclassing)
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.disconnect()

    # ------------------------------------------------------------------ the one policy

    def _require(self):
        if self._port is None:
            raise PortError(self.port, "not connected (call connect() first)")
        return self._port, self._ph

    def handlers(self):
        """``(dynamixel_sdk, PortHandler, PacketHandler)`` of the open bus, for a
        transaction run through :meth:`transact` (:mod:`rig.bus_groups`).

        Raises
        ------
        PortError
            Not connected.
        """
        port, ph = self._require()
        return self._sdk, port, ph

    def transact(self, fn: Callable[[], tuple], instruction: str | Callable[[], str],
                 ids: list[int], num_retry: int, *, allow_alert: bool):
        """Run ``fn`` (returns ``(values, comm_result, errors, silent_ids)``) under the
        lock, retrying communication failures (``num_retry`` times, a drain after each);
        then apply the error policy (the module's docstring). ``instruction`` names the
        transaction in errors and the log (a callable: made only when needed, the control
        loop's transactions run hundreds of times a second)."""
        if num_retry < 0:
            raise ValueError("num_retry must be >= 0")
        port, ph = self._require()
        if self.lost is not None:
            raise PortLostError(self.lost.port, self.lost.cause_text)
        tries = 0
        message = ""
        silent: list[int] = ids
        values = None
        for attempt in range(num_retry + 1):
            tries = attempt + 1
            with self.lock:
                port.is_using = False  # an interrupted transaction may have left it set
                try:
                    values, result, errors, silent = fn()
                except PORT_FAILURES as exc:
                    if callable(instruction):
                        instruction = instruction()
                    kind = type(exc)
                    name = kind.__name__ if kind.__module__ == "builtins" else \
                        f"{kind.__module__}.{kind.__name__}"
                    self.lost = PortLostError(self.port, f"{instruction}: {name}: {exc}")
                    log.debug("port lost: %s", self.lost)
                    raise PortLostError(self.lost.port, self.lost.cause_text) from None
            if result == self._sdk.COMM_SUCCESS and not any(errors.values()):
                return values  # no error, no alert: what _outcome would return
            if callable(instruction):
                instruction = instruction()
            if result == self._sdk.COMM_SUCCESS:
                return self._outcome(instruction, values, errors, allow_alert)
            message = ph.getTxRxResult(result)
            log.debug("%s: %s (try %d of %d)", instruction, message, tries, num_retry + 1)
            self._drain(port)
        raise CommError(silent or ids, instruction, tries, message,
                        values if isinstance(values, dict) else None)

    def _drain(self, port) -> None:
        """Let a late reply arrive (:data:`DRAIN_S` on the time source), then drop it (and
        any noise) from the input buffer."""
        self.time_source.sleep(DRAIN_S)
        with self.lock:
            try:
                port.clearPort()
            except (*PORT_FAILURES, AttributeError) as exc:  # a port gone: the next try says so
                log.debug("could not clear %s: %s", self.port, exc)

    def _outcome(self, instruction: str, values, errors: Mapping[int, int], allow_alert: bool):
        for sid, err in errors.items():
            if err & 0x7F:
                raise ServoStatusError(sid, instruction, err, status_error_names(err))
        alerted = [sid for sid, err in errors.items() if err & ALERT_BIT]
        for sid in alerted:
            self.alerts[sid] = errors[sid]
        if alerted and not allow_alert:
            raise HardwareAlert(alerted, instruction,
                                values if isinstance(values, dict) else
                                ({alerted[0]: values} if values is not None else {}))
        return values

    # ------------------------------------------------------------------ single servos

    def ping(self, servo_id: int, *, num_retry: int = 0, allow_alert: bool = True) -> int:
        """Model number of ``servo_id`` (e.g. 1020 for XM430-W350)."""
        port, ph = self._require()

        def fn():
            model, result, error = ph.ping(port, servo_id)
            return model, result, {servo_id: error} if result == 0 else {}, [servo_id]

        return int(self.transact(fn, "ping", [servo_id], num_retry, allow_alert=allow_alert))

    def read(self, reg, servo_id: int, *, num_retry: int = 0, allow_alert: bool = False) -> int:
        """Value of one register of one servo (signed registers decoded)."""
        port, ph = self._require()
        address, size = addr_size(reg)

        def fn():
            data, result, error = ph.readTxRx(port, servo_id, address, size)
            if result != 0:
                return None, result, {}, [servo_id]
            return decode_value(reg, int.from_bytes(bytes(data[:size]), "little")), result, \
                {servo_id: error}, []

        return self.transact(fn, f"read of {reg_name(reg)}", [servo_id], num_retry,
                              allow_alert=allow_alert)

    def write(self, reg, servo_id: int, value: int, *, num_retry: int = 0,
              allow_alert: bool = False) -> None:
        """Write one register of one servo and check its status."""
        port, ph = self._require()
        address, size = addr_size(reg)
        data = list(encode_value(reg, value))

        def fn():
            result, error = ph.writeTxRx(port, servo_id, address, size, data)
            return None, result, {servo_id: error} if result == 0 else {}, [servo_id]

        self.transact(fn, f"write of {reg_name(reg)} = {value}", [servo_id], num_retry,
                       allow_alert=allow_alert)

    def broadcast_write(self, reg, value: int) -> None:
        """Write one register of every servo on the bus at once (no replies, unchecked)."""
        port, ph = self._require()
        address, size = addr_size(reg)
        data = list(encode_value(reg, value))

        def fn():
            result = ph.writeTxOnly(port, BROADCAST_ID, address, size, data)
            return None, result, {}, []

        self.transact(fn, f"broadcast write of {reg_name(reg)} = {value}", [BROADCAST_ID], 0,
                       allow_alert=True)

    def reboot(self, servo_id: int, *, num_retry: int = 0) -> None:
        """Reboot a servo (clears a latched hardware error; loses the multi-turn count)."""
        port, ph = self._require()

        def fn():
            result, error = ph.reboot(port, servo_id)
            return None, result, {servo_id: error & 0x7F} if result == 0 else {}, [servo_id]

        self.transact(fn, "reboot", [servo_id], num_retry, allow_alert=True)

    # ------------------------------------------------------------------ groups

    def sync_read(self, reg, ids: Iterable[int] | None = None, *, num_retry: int = 0,
                  allow_alert: bool = False) -> dict[int, int]:
        """One Sync Read of ``reg`` from ``ids`` (default :attr:`ids`).

        Returns
        -------
        dict
            Servo ID -> value (signed registers decoded).
        """
        ids = self.ids if ids is None else [int(i) for i in ids]
        def dec(raw):
            return {sid: decode_value(reg, int.from_bytes(b, "little")) for sid, b in raw.items()}

        try:
            return dec(group_sync_read(self, reg, ids, kind=ReadKind.SYNC, num_retry=num_retry,
                                       allow_alert=allow_alert))
        except (HardwareAlert, CommError) as exc:
            if isinstance(exc, HardwareAlert):
                exc.values = dec(exc.values)
            else:
                exc.partial = dec(exc.partial)
            raise

    def sync_read_bytes(self, address: int, size: int, ids: Iterable[int] | None = None, *,
                        num_retry: int = 0, allow_alert: bool = False,
                        kind: ReadKind = ReadKind.SYNC) -> dict[int, bytes]:
        """One Sync Read (or, ``kind=ReadKind.FAST_SYNC``, one Fast Sync Read: firmware
        v45 or later) of ``size`` raw bytes at ``address`` (e.g. an indirect block)."""
        ids = self.ids if ids is None else [int(i) for i in ids]
        return group_sync_read(self, (address, size), ids, kind=ReadKind(kind),
                               num_retry=num_retry, allow_alert=allow_alert)

    def sync_write(self, reg, values: Mapping[int, int], *, num_retry: int = 0) -> None:
        """One Sync Write of ``reg``: ``values`` maps servo ID -> value (no replies)."""
        group_sync_write(self, reg, {int(k): int(v) for k, v in values.items()},
                         num_retry=num_retry)

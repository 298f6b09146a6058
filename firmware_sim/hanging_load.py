"""A mass hanging from each winch's spool: ``stringfold sim-bus --load hanging:GRAMS``.

The load of a tension calibration rehearsal (``stringfold calibrate tension``): a thread
wound on the spool of radius ``r`` with a mass ``m`` hanging from it pulls the spool the
unreeling way (negative shaft angles: positive ones reel in, as with ``--plan``) with the
torque ``m g r``. A servo holding it reads Present Current ``m g r / Kt`` (Kt of
:data:`firmware_sim.control_table.MOTORS`, the emulator has no friction current), so a
calibration against it recovers the emulator's torque constant.

The masses can be changed while the bus serves, as an operator hangs the next weight:
:meth:`HangingMassPlant.hang` (``sim-bus`` reads lines ``GRAMS`` (every servo) or
``ID=GRAMS`` from its standard input, :func:`serve_mass_changes`).

``--load`` syntax (:func:`parse_hanging_load`): ``hanging:200`` (200 g on every servo) or
``hanging:1=200,2=50`` (per servo; servos not named hang nothing).
"""
from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Iterable, Mapping, Sequence

from .plant import ConstantLoadPlant

log = logging.getLogger(__name__)

__all__ = ["G", "HangingMassPlant", "LOAD_HELP", "parse_hanging_load", "parse_mass_line",
           "serve_mass_changes"]

#: Standard gravity (m/s^2).
G = 9.80665

LOAD_HELP = ("a mass hanging from every winch's spool (of --spool-radius; it pulls the "
             "unreeling way, negative shaft angles): 'hanging:GRAMS' on every servo, or "
             "'hanging:ID=GRAMS,ID=GRAMS' per servo. A holding servo then reads Present "
             "Current = g * mass * radius / Kt (Kt: 1.78 N m/A for the XM430-W350). To "
             "rehearse 'stringfold calibrate tension', type each mass it asks you to hang on "
             "sim-bus's standard input: 'GRAMS' (every servo) or 'ID=GRAMS', then Enter")


def _grams(text: str, where: str) -> float:
    try:
        g = float(text)
    except ValueError:
        raise ValueError(f"{where}: expected grams, got {text!r}") from None
    if not (math.isfinite(g) and g >= 0):
        raise ValueError(f"{where}: a mass must be 0 g or more, got {text!r}")
    return g


def parse_mass_line(text: str, servo_ids: Sequence[int]) -> dict[int, float]:
    """Grams per servo of ``"GRAMS"`` (every servo) or ``"ID=GRAMS,ID=GRAMS"``.

    Raises
    ------
    ValueError
        A malformed mass, a negative one, or an ID not on the bus.
    """
    text = text.strip()
    if "=" not in text:
        g = _grams(text, "mass")
        return {i: g for i in servo_ids}
    out: dict[int, float] = {}
    for part in text.split(","):
        sid, _, grams = part.partition("=")
        try:
            i = int(sid)
        except ValueError:
            raise ValueError(f"expected ID=GRAMS, got {part.strip()!r}") from None
        if i not in servo_ids:
            raise ValueError(f"servo {i} is not on this bus (servos {list(servo_ids)})")
        out[i] = _grams(grams, f"servo {i}")
    return out


def parse_hanging_load(spec: str, servo_ids: Sequence[int]) -> dict[int, float]:
    """Grams per servo of a ``--load`` value (``hanging:GRAMS`` or ``hanging:ID=GRAMS,...``).

    Every servo of ``servo_ids`` gets an entry (0 g where not named).

    Raises
    ------
    ValueError
        Another kind of load than ``hanging``, or a bad mass (:func:`parse_mass_line`).
    """
    kind, sep, rest = spec.partition(":")
    if kind.strip() != "hanging" or not sep or not rest.strip():
        raise ValueError(f"--load {spec!r}: expected hanging:GRAMS or hanging:ID=GRAMS,...")
    grams = {i: 0.0 for i in servo_ids}
    grams.update(parse_mass_line(rest, servo_ids))
    return grams


class HangingMassPlant(ConstantLoadPlant):
    """A mass hanging from each servo's spool (see the module docstring).

    Parameters
    ----------
    grams : mapping of int to float
        Mass on each servo's thread (g); servos not named hang nothing.
    spool_radius_mm : float
        Radius the thread leaves the spool at (mm).
    """

    def __init__(self, grams: Mapping[int, float], spool_radius_mm: float) -> None:
        if not spool_radius_mm > 0:
            raise ValueError(f"spool radius must be positive, got {spool_radius_mm}")
        self.spool_radius_mm = float(spool_radius_mm)
        self.grams: dict[int, float] = {}
        super().__init__({})
        self.hang(grams)

    def torque_of(self, grams: float) -> float:
        """Shaft torque of ``grams`` hanging (N m, negative: the unreeling sense)."""
        return -grams / 1000.0 * G * self.spool_radius_mm / 1000.0

    def hang(self, grams: Mapping[int, float]) -> None:
        """Hang these masses (g) on the named servos' threads from now on."""
        for i, g in grams.items():
            self.grams[int(i)] = float(g)
            # one dict item per assignment: the plant thread reads it without a lock
            self.torques_nm[int(i)] = self.torque_of(float(g))


def serve_mass_changes(plant: HangingMassPlant, servo_ids: Sequence[int],
                       lines: Iterable[str] | None = None) -> threading.Thread:
    """Read mass changes (:func:`parse_mass_line`) from ``lines`` (default stdin) on a
    daemon thread; each change is acknowledged on stderr, a bad line named there."""

    def serve() -> None:
        for line in (sys.stdin if lines is None else lines):
            if not line.strip():
                continue
            try:
                change = parse_mass_line(line, servo_ids)
            except ValueError as exc:
                print(f"sim-bus: {exc} (type GRAMS or ID=GRAMS)", file=sys.stderr, flush=True)
                continue
            plant.hang(change)
            done = ", ".join(f"servo {i} {g:g} g ({-plant.torque_of(g):.4f} N m)"
                             for i, g in sorted(change.items()))
            print(f"sim-bus: hanging {done}", file=sys.stderr, flush=True)

    thread = threading.Thread(target=serve, name="sim-bus masses", daemon=True)
    thread.start()
    return thread

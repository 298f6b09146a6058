"""The winch calibration files ``rig run --calibration`` reads: spool fits and tension fits.

``stringfold calibrate spool|tension -o FILE`` writes one file per winch (the rig reads
them by their JSON Schemas, shipped in ``rig/schemas/``; it never imports the calibration
package):

- a spool fit (:data:`SPOOL_SCHEMA`, ``rig/schemas/spool.json``): ``servo``, ``radius_mm``
  (the radius with no thread wound) and ``growth_mm_per_turn`` (the thread's build-up), so
  the winch converts mm of thread <-> ticks along the spool's growing radius;
- a tension fit (:data:`TENSION_SCHEMA`, ``rig/schemas/tension.json``): ``servo``,
  ``kt_nm_per_a`` (the torque constant at the spool), ``i0_a`` (the holding current with
  no load) and ``radius_mm``, so the envelope bounds newtons and the run reads tension
  from current.

:func:`load_calibration` reads a folder (every ``*.json`` in it that is a spool or a
tension fit; camera and marker files beside them are skipped) or one file;
:meth:`WinchCalibration.apply` puts the fits on the winches.
"""
from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import RigInputError
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["CalibrationFileError", "SpoolCalibration", "TensionCalibration",
           "WinchCalibration", "load_calibration", "read_spool_file", "read_tension_file",
           "schema", "spool_from_dict", "tension_from_dict"]

#: A tension fit's spool radius this far (relative) from the spool fit's is warned about.
RADIUS_MISMATCH = 0.05


class CalibrationFileError(RigInputError):
    """A calibration file that cannot be read or does not follow its schema (exit code 2):
    names the file and the field."""

    def __init__(self, source: str, field_path: str, why: str) -> None:
        self.source = source
        self.field = field_path
        super().__init__(f"{source}: {field_path + ': ' if field_path else ''}{why}")


@lru_cache(maxsize=None)
def schema(kind: str) -> dict:
    """The JSON Schema of a ``"spool"`` or ``"tension"`` fit (``rig/schemas/KIND.json``)."""
    text = resources.files(__package__).joinpath(f"schemas/{kind}.json").read_text("utf-8")
    return json.loads(text)


@dataclass(frozen=True)
class SpoolCalibration:
    """One winch's spool fit: ``radius_mm`` with no thread wound, ``growth_mm_per_turn``
    (mm of radius per turn), ``rms_mm`` the fit's residual, ``source`` its file."""

    servo_id: int
    radius_mm: float
    growth_mm_per_turn: float
    rms_mm: float | None = None
    source: str = ""


@dataclass(frozen=True)
class TensionCalibration:
    """One winch's tension fit: ``kt_nm_per_a`` (N m/A), ``holding_current_ma`` (mA, the
    file's ``i0_a`` x 1000), the ``radius_mm`` the fit used, ``rms_n`` its residual (N)."""

    servo_id: int
    kt_nm_per_a: float
    holding_current_ma: float
    radius_mm: float
    rms_n: float | None = None
    source: str = ""


def _validate(doc: Any, kind: str, source: str) -> None:
    import jsonschema

    sch = schema(kind)
    errors = sorted(jsonschema.Draft202012Validator(sch).iter_errors(doc),
                    key=lambda e: (len(e.absolute_path), [str(p) for p in e.absolute_path]))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        raise CalibrationFileError(source, where, f"not a {sch['$id']} file: {e.message}")


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise CalibrationFileError(str(path), "", f"cannot read it: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationFileError(f"{path}:{exc.lineno}", "", f"malformed JSON: {exc.msg}") from None


def spool_from_dict(doc: Any, source: str = "<spool fit>") -> SpoolCalibration:
    """A :class:`SpoolCalibration` from a loaded spool fit, checked against its schema.

    Raises
    ------
    CalibrationFileError
    """
    _validate(doc, "spool", source)
    return SpoolCalibration(int(doc["servo"]), float(doc["radius_mm"]),
                            float(doc["growth_mm_per_turn"]),
                            None if doc.get("rms_mm") is None else float(doc["rms_mm"]), source)


def tension_from_dict(doc: Any, source: str = "<tension fit>") -> TensionCalibration:
    """A :class:`TensionCalibration` from a loaded tension fit, checked against its schema.

    Raises
    ------
    CalibrationFileError
    """
    _validate(doc, "tension", source)
    return TensionCalibration(int(doc["servo"]), float(doc["kt_nm_per_a"]),
                              1000.0 * float(doc["i0_a"]), float(doc["radius_mm"]),
                              None if doc.get("rms_n") is None else float(doc["rms_n"]), source)


def read_spool_file(path: str | Path) -> SpoolCalibration:
    """Read a spool fit (``stringfold calibrate spool -o FILE``).

    Raises
    ------
    CalibrationFileError
        A missing file, malformed JSON (with the line) or a field off the schema.
    """
    return spool_from_dict(_read_json(Path(path)), str(path))


def read_tension_file(path: str | Path) -> TensionCalibration:
    """Read a tension fit (``stringfold calibrate tension -o FILE``).

    Raises
    ------
    CalibrationFileError
    """
    return tension_from_dict(_read_json(Path(path)), str(path))


def _kind(doc: Any, path: Path) -> str | None:
    """``"spool"``, ``"tension"`` or None (another kind of file) for a loaded document."""
    if isinstance(doc, dict):
        if "kt_nm_per_a" in doc or "i0_a" in doc:
            return "tension"
        if "growth_mm_per_turn" in doc:
            return "spool"
        if "schema" in doc:  # camera.json, markers.json ...
            return None
    for kind in ("spool", "tension"):
        if path.name.lower().startswith(kind):
            return kind
    return None


@dataclass(frozen=True)
class WinchCalibration:
    """The spool and tension fits of a rig's winches, by servo ID.

    Attributes
    ----------
    spools : mapping
        Servo ID -> :class:`SpoolCalibration`.
    tensions : mapping
        Servo ID -> :class:`TensionCalibration`.
    source : str
        The folder or file read.
    """

    spools: Mapping[int, SpoolCalibration] = field(default_factory=dict)
    tensions: Mapping[int, TensionCalibration] = field(default_factory=dict)
    source: str = ""

    def apply(self, winches: Sequence[Winch]) -> list[Winch]:
        """Copies of ``winches`` with their fits: the spool's radius and build-up, the
        tension's kt and holding current (a winch without a fit keeps its figures, with a
        warning).

        Returns
        -------
        list of Winch
        """
        out = []
        for w in winches:
            sid = w.servo_id
            spool, tension = self.spools.get(sid), self.tensions.get(sid)
            kw: dict[str, float] = {}
            if spool is not None:
                kw.update(spool_radius_mm=spool.radius_mm,
                          growth_mm_per_turn=spool.growth_mm_per_turn)
                log.info("servo %d: spool %.3f mm, build-up %.4f mm/turn (%s)", sid,
                         spool.radius_mm, spool.growth_mm_per_turn, spool.source)
            else:
                log.warning("servo %d: no spool fit in %s: a %g mm spool without build-up",
                            sid, self.source, w.spool_radius_mm)
            if tension is not None:
                kw.update(kt_nm_per_a=tension.kt_nm_per_a,
                          holding_current_ma=tension.holding_current_ma)
                radius = kw.get("spool_radius_mm", w.spool_radius_mm)
                if abs(tension.radius_mm - radius) > RADIUS_MISMATCH * radius:
                    log.warning("servo %d: the tension fit used a %g mm spool, the winch has "
                                "%g mm: recalibrate the tension with the spool's radius", sid,
                                tension.radius_mm, radius)
                log.info("servo %d: kt %.3f N m/A, holding %.1f mA (%s)", sid,
                         tension.kt_nm_per_a, tension.holding_current_ma, tension.source)
            else:
                log.warning("servo %d: no tension fit in %s: tension from the XM430's "
                            "torque constant", sid, self.source)
            out.append(replace(w, **kw))
        return out


def load_calibration(path: str | Path) -> WinchCalibration:
    """Read the spool and tension fits in a folder (or one fit file).

    In a folder, every ``*.json`` that is a spool fit (has ``growth_mm_per_turn``, or its
    name starts with ``spool``) or a tension fit (``kt_nm_per_a`` / ``i0_a``, or a name
    starting with ``tension``) is read; other files (``camera.json`` ...) are skipped.

    Raises
    ------
    CalibrationFileError
        A missing path, a folder with no fit, a file off its schema (naming the file and
        the field), or two fits of one kind for one servo.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.json"))
    elif path.is_file():
        files = [path]
    else:
        raise CalibrationFileError(str(path), "", "no such calibration folder or file")
    spools: dict[int, SpoolCalibration] = {}
    tensions: dict[int, TensionCalibration] = {}
    for f in files:
        doc = _read_json(f)
        kind = _kind(doc, f)
        if kind is None:
            log.debug("calibration: %s is not a spool or tension fit: skipped", f)
            continue
        fit = spool_from_dict(doc, str(f)) if kind == "spool" else tension_from_dict(doc, str(f))
        table: dict = spools if kind == "spool" else tensions
        if fit.servo_id in table:
            raise CalibrationFileError(str(f), "servo", f"a second {kind} fit of servo "
                                       f"{fit.servo_id} (the first: {table[fit.servo_id].source})")
        table[fit.servo_id] = fit
    if not spools and not tensions:
        raise CalibrationFileError(str(path), "", "no spool or tension fit found (files written "
                                   "by 'stringfold calibrate spool|tension -o FILE')")
    log.info("calibration %s: spools of servos %s, tensions of servos %s", path,
             sorted(spools), sorted(tensions))
    return WinchCalibration(spools, tensions, str(path))

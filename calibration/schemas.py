"""JSON Schemas of the calibration files, and reading and checking those files.

- ``camera.json`` (``"schema": "stringfold.camera/1"``): camera intrinsics, see
  :data:`CAMERA_SCHEMA` and :class:`calibration.camera_model.CameraModel`. ``K`` in pixels,
  ``dist`` OpenCV distortion coefficients (dimensionless, normalised image coordinates),
  ``image_size`` ``[width, height]`` in pixels.
- ``markers.json`` (``"schema": "stringfold.markers/1"``): the ArUco markers printed on the
  sheet, see :data:`MARKER_LAYOUT_SCHEMA` and :class:`calibration.marker_layout.MarkerLayout`.
  Positions in mm on the flat sheet (x right, y up from its lower-left corner).

:func:`validate_document` checks a loaded document and raises :class:`CalibrationError`
naming the file and the first offending field; :func:`read_json` reads one;
:class:`JsonDocument` gives a file's class its ``save`` and ``load``.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

from stringfold.planner import write_json_atomic

from .errors import CalibrationError

__all__ = [
    "CAMERA_SCHEMA",
    "CAMERA_SCHEMA_ID",
    "MARKER_LAYOUT_SCHEMA",
    "MARKER_LAYOUT_SCHEMA_ID",
    "JsonDocument",
    "read_json",
    "validate_document",
]

log = logging.getLogger(__name__)

CAMERA_SCHEMA_ID = "stringfold.camera/1"
MARKER_LAYOUT_SCHEMA_ID = "stringfold.markers/1"


_NUMBER = {"type": "number"}
_POINT2 = {"type": "array", "items": _NUMBER, "minItems": 2, "maxItems": 2}

CAMERA_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": CAMERA_SCHEMA_ID,
    "title": "stringfold camera intrinsics",
    "type": "object",
    "required": ["schema", "image_size", "K", "dist"],
    "properties": {
        "schema": {"const": CAMERA_SCHEMA_ID},
        "units": {"type": "object"},
        "image_size": {"description": "[width, height] in pixels", "type": "array",
                       "items": {"type": "integer", "minimum": 1}, "minItems": 2,
                       "maxItems": 2},
        "K": {"description": "3x3 camera matrix in pixels [[fx,0,cx],[0,fy,cy],[0,0,1]]",
              "type": "array", "minItems": 3, "maxItems": 3,
              "items": {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3}},
        "dist": {"description": "OpenCV distortion coefficients k1,k2,p1,p2[,k3[,k4,k5,k6]...]",
                 "type": "array", "items": _NUMBER, "minItems": 0, "maxItems": 14},
        "rms_px": {"type": ["number", "null"], "minimum": 0},
        "views": {"type": ["integer", "null"], "minimum": 0},
        "source": {"type": ["string", "null"]},
    },
    "additionalProperties": True,
}

MARKER_LAYOUT_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": MARKER_LAYOUT_SCHEMA_ID,
    "title": "stringfold marker layout (ArUco markers on the flat sheet, mm)",
    "type": "object",
    "required": ["schema", "dictionary", "marker_mm", "markers"],
    "properties": {
        "schema": {"const": MARKER_LAYOUT_SCHEMA_ID},
        "units": {"type": "string"},
        "dictionary": {"type": "string", "pattern": "^DICT_[A-Z0-9_a-z]+$"},
        "marker_mm": {"description": "side of the black square of every marker, mm",
                      "type": "number", "exclusiveMinimum": 0},
        "sheet_size_mm": {"type": "array", "items": _NUMBER, "minItems": 2, "maxItems": 2},
        "outline_mm": {"description": "sheet outline polygon on the flat sheet, mm",
                       "type": "array", "items": _POINT2},
        "mesh": {"type": ["object", "null"],
                 "properties": {"vertices": {"type": "integer", "minimum": 0},
                                "faces": {"type": "integer", "minimum": 0}}},
        "source": {"type": ["string", "null"]},
        "markers": {
            "type": "array", "minItems": 1,
            "items": {
                "type": "object", "required": ["id", "centre_mm", "face"],
                "properties": {
                    "id": {"type": "integer", "minimum": 0},
                    "centre_mm": _POINT2,
                    "face": {"type": "integer", "minimum": 0},
                    "region": {"type": "integer", "minimum": -1},
                },
            },
        },
    },
    "additionalProperties": True,
}


def validate_document(doc: object, schema: dict, where: str) -> None:
    """Check ``doc`` against ``schema``.

    Parameters
    ----------
    doc : object
        The loaded JSON.
    schema : dict
        :data:`CAMERA_SCHEMA` or :data:`MARKER_LAYOUT_SCHEMA`.
    where : str
        The file name, for the message.

    Raises
    ------
    CalibrationError
        Naming the file and the first field (as a JSON path such as ``K/1/2``) that does
        not follow the schema.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(doc), key=lambda e: [str(p) for p in e.absolute_path])
    if errors:
        e = errors[0]
        field = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        raise CalibrationError(f"not a {schema['$id']} file: field {field}: {e.message}", where)


def read_json(path: str | Path, what: str) -> dict:
    """The JSON document at ``path``.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is (``"camera"``, ``"marker layout"``), for the message.

    Raises
    ------
    CalibrationError
        A missing file, or malformed JSON (naming the file and the line).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"no such {what} file", str(path))
    try:
        return json.loads(path.read_text("utf-8"))
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"malformed JSON: {exc.msg}", f"{path}:{exc.lineno}") from None


class JsonDocument:
    """``save`` and ``load`` of a calibration file's class.

    The class defines ``to_dict()``, ``from_dict(doc, where)`` (which checks the document)
    and :attr:`file_kind`, the kind of file for messages (``"camera"``).
    """

    file_kind: str = "calibration"

    def save(self, path: str | Path) -> Path:
        """Write the file (atomically: through a temporary name); returns its path."""
        path = Path(path)
        write_json_atomic(path, self.to_dict())
        return path

    @classmethod
    def load(cls, path: str | Path):
        """Read the file.

        Raises
        ------
        CalibrationError
            A missing file, malformed JSON (with the line) or a field that does not follow
            the schema, naming the file and the field.
        """
        return cls.from_dict(read_json(path, cls.file_kind), str(path))

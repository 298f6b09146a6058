"""ArUco markers printed on the sheet: the layout, its file, a printable SVG, and where
the markers are on a posed sheet.

Where the markers go is chosen by :mod:`calibration.marker_placement`. Each marker is a
square of side ``marker_mm`` (the black square, border included), axis aligned on the flat
sheet, lying on one mesh face of one panel region (a set of faces joined by edges that do
not fold: panels and flat facet creases). Marker ``i`` has its corners, in ArUco's order
(top-left, top-right, bottom-right, bottom-left as the operator looks at the printed side
from +z, sheet +y up)::

    (cx - s/2, cy + s/2), (cx + s/2, cy + s/2), (cx + s/2, cy - s/2), (cx - s/2, cy - s/2)

On a posed sheet a marker follows the plane of its face: its centre and corners are
carried by the face's barycentric (affine) map from the flat sheet (:func:`marker_points`).

``markers.json`` (``"schema": "stringfold.markers/1"``, JSON Schema
:data:`calibration.schemas.MARKER_LAYOUT_SCHEMA`, checked on load), every length in mm on
the flat sheet (x right, y up from its lower-left corner)::

    {"schema": "stringfold.markers/1", "units": "mm, flat sheet, x right, y up",
     "dictionary": "DICT_4X4_50", "marker_mm": 16.0, "border_bits": 1,
     "sheet_size_mm": [150, 150], "outline_mm": [[x, y], ...],
     "creases_mm": [[[x0, y0], [x1, y1]], ...], "mesh": {"vertices": n, "faces": f},
     "source": "...",
     "markers": [{"id": 0, "centre_mm": [x, y], "face": 12, "region": 1,
                  "face_mm": [[x, y], [x, y], [x, y]]}, ...]}

``face_mm`` is the flat triangle of the marker's face, so a layout can place its markers on
any pose of the same mesh without the rest of the mesh.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from .aruco_dictionaries import aruco_dictionary, marker_bits
from .errors import CalibrationError
from .schemas import MARKER_LAYOUT_SCHEMA, MARKER_LAYOUT_SCHEMA_ID, JsonDocument, validate_document

__all__ = ["MarkerLayout", "barycentric", "marker_points"]

log = logging.getLogger(__name__)


@dataclass
class MarkerLayout(JsonDocument):
    """Markers on the flat sheet.

    Attributes
    ----------
    ids : ndarray, shape (m,), int
        ArUco ids.
    centres : ndarray, shape (m, 2)
        Marker centres on the flat sheet, mm.
    faces : ndarray, shape (m,), int
        Mesh face holding each centre.
    face_uv : ndarray, shape (m, 3, 2)
        The flat triangle of that face, mm.
    marker_mm : float
        Side of the black square, mm.
    dictionary : str
        ArUco dictionary name.
    regions : ndarray, shape (m,), int
        Panel region of each marker (-1 unknown).
    outline : ndarray, shape (k, 2)
        Sheet outline on the flat sheet, mm (for the SVG).
    creases : ndarray, shape (c, 2, 2)
        Folding crease segments on the flat sheet, mm (for the SVG).
    sheet_size : tuple of float
        Width and height of the sheet's bounding box from the origin, mm.
    mesh_counts : tuple of int
        (vertices, faces) of the mesh the layout was made for.
    border_bits : int
        Black border of each marker in cells.
    source : str, optional
        What the layout was made from.

    ``save(path)`` and ``load(path)`` write and read ``markers.json``
    (:class:`~calibration.schemas.JsonDocument`).
    """

    ids: np.ndarray
    centres: np.ndarray
    faces: np.ndarray
    face_uv: np.ndarray
    marker_mm: float
    dictionary: str = "DICT_4X4_50"
    regions: np.ndarray | None = None
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    creases: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    sheet_size: tuple[float, float] | None = None
    mesh_counts: tuple[int, int] | None = None
    border_bits: int = 1
    source: str | None = None

    file_kind = "marker layout"

    def __post_init__(self):
        self.ids = np.asarray(self.ids, dtype=int).ravel()
        m = len(self.ids)
        self.centres = np.asarray(self.centres, dtype=float).reshape(m, 2)
        self.faces = np.asarray(self.faces, dtype=int).reshape(m)
        self.face_uv = np.asarray(self.face_uv, dtype=float).reshape(m, 3, 2)
        self.regions = (np.full(m, -1) if self.regions is None
                        else np.asarray(self.regions, dtype=int).reshape(m))
        self.outline = np.asarray(self.outline, dtype=float).reshape(-1, 2)
        self.creases = np.asarray(self.creases, dtype=float).reshape(-1, 2, 2)
        self.marker_mm = float(self.marker_mm)
        if self.sheet_size is None:
            pts = self.outline if len(self.outline) else self.centres
            self.sheet_size = (float(pts[:, 0].max()), float(pts[:, 1].max()))
        if len(set(self.ids.tolist())) != m:
            raise CalibrationError("marker ids must be distinct", "markers")

    def __len__(self) -> int:
        return len(self.ids)

    def corners(self) -> np.ndarray:
        """Marker corners on the flat sheet in ArUco order (TL, TR, BR, BL), shape (m, 4, 2), mm."""
        h = self.marker_mm / 2
        off = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        return self.centres[:, None, :] + off[None]

    def index_of(self) -> dict[int, int]:
        """ArUco id -> row in this layout."""
        return {int(i): k for k, i in enumerate(self.ids)}

    # ---------------------------------------------------------------- files

    def to_dict(self) -> dict:
        """The ``markers.json`` object (mm on the flat sheet)."""
        return {
            "schema": MARKER_LAYOUT_SCHEMA_ID,
            "units": "mm, flat sheet, x right, y up from the lower-left corner",
            "dictionary": self.dictionary,
            "marker_mm": self.marker_mm,
            "border_bits": self.border_bits,
            "sheet_size_mm": [float(v) for v in self.sheet_size],
            "outline_mm": self.outline.round(6).tolist(),
            "creases_mm": self.creases.round(6).tolist(),
            "mesh": (None if self.mesh_counts is None else
                     {"vertices": int(self.mesh_counts[0]), "faces": int(self.mesh_counts[1])}),
            "source": self.source,
            "markers": [{"id": int(i), "centre_mm": [float(c[0]), float(c[1])], "face": int(f),
                         "region": int(r), "face_mm": uv.round(9).tolist()}
                        for i, c, f, r, uv in zip(self.ids, self.centres, self.faces,
                                                  self.regions, self.face_uv)],
        }

    @classmethod
    def from_dict(cls, doc: object, where: str = "markers.json") -> MarkerLayout:
        """Build from a ``markers.json`` object, checked against the schema.

        Raises
        ------
        CalibrationError
            Naming ``where`` and the first bad field.
        """
        validate_document(doc, MARKER_LAYOUT_SCHEMA, where)
        aruco_dictionary(doc["dictionary"])
        ms = doc["markers"]
        for k, mk in enumerate(ms):
            if "face_mm" not in mk or np.asarray(mk["face_mm"]).shape != (3, 2):
                raise CalibrationError(f"field markers/{k}/face_mm: the flat triangle of the "
                                       "marker's face, three [x, y] points in mm", where)
        try:
            mesh = doc.get("mesh")
            return cls(ids=[mk["id"] for mk in ms], centres=[mk["centre_mm"] for mk in ms],
                       faces=[mk["face"] for mk in ms], face_uv=[mk["face_mm"] for mk in ms],
                       marker_mm=doc["marker_mm"], dictionary=doc["dictionary"],
                       regions=[mk.get("region", -1) for mk in ms],
                       outline=doc.get("outline_mm", []), creases=doc.get("creases_mm", []),
                       sheet_size=doc.get("sheet_size_mm"),
                       mesh_counts=None if mesh is None else (mesh["vertices"], mesh["faces"]),
                       border_bits=doc.get("border_bits", 1), source=doc.get("source"))
        except CalibrationError as exc:
            raise CalibrationError(f"field markers/id: {exc.reason}", where) from None

    def svg(self, draw_creases: bool = True) -> str:
        """The printable 1:1 SVG (see :meth:`write_layout_svg`) as text."""
        W, H = self.sheet_size
        cell = self.marker_mm / (aruco_dictionary(self.dictionary).markerSize
                                 + 2 * self.border_bits)
        head = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{W:.4f}mm" '
                f'height="{H:.4f}mm" viewBox="0 0 {W:.4f} {H:.4f}">')
        title = (f"<title>{escape(self.source or 'stringfold markers')}: {len(self)} ArUco "
                 f"markers {self.dictionary}, {self.marker_mm:g} mm, 1:1 (units mm, y up on "
                 "the sheet is up on the page)</title>")
        out = [head, title]
        if len(self.outline):
            pts = " ".join(f"{x:.4f},{H - y:.4f}" for x, y in self.outline)
            out.append(f'<polygon id="outline" points="{pts}" fill="none" stroke="#000" '
                       'stroke-width="0.2"/>')
        if draw_creases and len(self.creases):
            out.append('<g id="creases" stroke="#999" stroke-width="0.15" '
                       'stroke-dasharray="1,1" fill="none">')
            for (x0, y0), (x1, y1) in self.creases:
                out.append(f'<line x1="{x0:.4f}" y1="{H - y0:.4f}" x2="{x1:.4f}" '
                           f'y2="{H - y1:.4f}"/>')
            out.append("</g>")
        for i, (cx, cy) in zip(self.ids, self.centres):
            bits = marker_bits(self.dictionary, int(i), self.border_bits)
            x0, ytop = cx - self.marker_mm / 2, H - (cy + self.marker_mm / 2)
            out.append(f'<g id="marker-{int(i)}" class="aruco" data-id="{int(i)}" '
                       f'data-centre-mm="{cx:.4f} {cy:.4f}" fill="#000" stroke="none">')
            for r, c in zip(*np.nonzero(bits)):
                # a hair of overlap so that printers leave no seams between cells
                out.append(f'<rect x="{x0 + c * cell:.4f}" y="{ytop + r * cell:.4f}" '
                           f'width="{cell + 0.001:.4f}" height="{cell + 0.001:.4f}"/>')
            out.append("</g>")
        out.append("</svg>")
        return "\n".join(out) + "\n"

    def write_layout_svg(self, path: str | Path, draw_creases: bool = True) -> Path:
        """Write a printable SVG of the sheet at 1:1 (width/height in mm, viewBox in mm).

        The outline in black, folding creases dashed grey, each marker a ``<g
        id="marker-ID" data-id data-centre-mm="x y">`` of black ``<rect>`` cells. The page's
        y axis points down, so a sheet point (x, y) mm is drawn at (x, H - y).
        """
        path = Path(path)
        path.write_text(self.svg(draw_creases), "utf-8")
        return path


# --------------------------------------------------------------------------- posed sheets


def barycentric(uv: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points in flat triangles.

    Parameters
    ----------
    uv : ndarray, shape (..., q, 2)
        Points, mm.
    tri : ndarray, shape (..., 3, 2)
        Triangles, mm (broadcast against ``uv``'s leading axes).

    Returns
    -------
    ndarray, shape (..., q, 3)
        Weights of the triangle's corners (summing to 1; all >= 0 inside).
    """
    a = tri[..., 0, :]
    M = np.stack([tri[..., 1, :] - a, tri[..., 2, :] - a], axis=-1)  # (..., 2, 2)
    rhs = uv - a[..., None, :]
    l12 = np.linalg.solve(M[..., None, :, :], rhs[..., None])[..., 0]
    return np.concatenate([1.0 - l12.sum(-1, keepdims=True), l12], axis=-1)


def marker_points(vertices: np.ndarray, faces: np.ndarray, layout: MarkerLayout
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Marker centres and corners on a posed sheet, following each marker's face plane.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3) or (p, n, 3)
        Sheet pose(s), mm.
    faces : ndarray, shape (f, 3)
        Triangles.
    layout : MarkerLayout

    Returns
    -------
    centres : ndarray, shape (m, 3) or (p, m, 3)
        mm, in the frame of ``vertices``.
    corners : ndarray, shape (m, 4, 3) or (p, m, 4, 3)
        ArUco corner order (TL, TR, BR, BL), mm.
    """
    V = np.asarray(vertices, dtype=float)
    pts = np.concatenate([layout.centres[:, None, :], layout.corners()], axis=1)  # (m, 5, 2)
    w = barycentric(pts, layout.face_uv)  # (m, 5, 3)
    tri = V[..., np.asarray(faces)[layout.faces], :]  # (..., m, 3, 3)
    P = np.einsum("mqk,...mkd->...mqd", w, tri)
    return P[..., 0, :], P[..., 1:, :]

"""ArUco markers printed on the sheet: where they go, their file and a printable SVG.

Each marker is a square of side ``marker_mm`` (the black square, border included), axis
aligned on the flat sheet, lying on one mesh face of one panel region (a set of faces
joined by edges that do not fold: panels and flat facet creases). Marker ``i`` has its
corners, in ArUco's order (top-left, top-right, bottom-right, bottom-left as the operator
looks at the printed side from +z, sheet +y up)::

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

import cv2
import numpy as np

from .camera import aruco_dictionary
from .schemas import (
    MARKER_LAYOUT_SCHEMA,
    MARKER_LAYOUT_SCHEMA_ID,
    CalibrationError,
    read_json,
    validate_document,
)

from stringfold.planner.formats.atomic import write_json_atomic

__all__ = [
    "FOLDING_ASSIGNMENTS",
    "MarkerLayout",
    "layout_for_plan",
    "make_marker_layout",
    "marker_bits",
    "marker_points",
    "panel_regions",
]

log = logging.getLogger(__name__)

#: FOLD assignments of edges a marker must not cross (mountain, valley, unassigned, hinge)
FOLDING_ASSIGNMENTS = ("M", "V", "U", "J")


def marker_bits(dictionary: str, marker_id: int, border_bits: int = 1) -> np.ndarray:
    """The marker's cells, row 0 at the top: True is black.

    Returns
    -------
    ndarray, shape (b + 2 border_bits, b + 2 border_bits), bool
        ``b`` the dictionary's marker size (4 for DICT_4X4_*).
    """
    d = aruco_dictionary(dictionary)
    cells = d.markerSize + 2 * border_bits
    img = cv2.aruco.generateImageMarker(d, int(marker_id), cells, borderBits=border_bits)
    return img < 128


@dataclass
class MarkerLayout:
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

    def save(self, path: str | Path) -> Path:
        """Write ``markers.json``; returns the path."""
        path = Path(path)
        write_json_atomic(path, self.to_dict())
        return path

    @classmethod
    def load(cls, path: str | Path) -> MarkerLayout:
        """Read a ``markers.json``.

        Raises
        ------
        CalibrationError
            Missing file, malformed JSON (with the line) or a bad field, naming the file.
        """
        return cls.from_dict(read_json(path, "marker layout"), str(path))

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


# --------------------------------------------------------------------------- geometry


def _barycentric(uv: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points in flat triangles.

    uv (..., q, 2) points; tri (..., 3, 2) -> (..., q, 3).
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
    w = _barycentric(pts, layout.face_uv)  # (m, 5, 3)
    tri = V[..., np.asarray(faces)[layout.faces], :]  # (..., m, 3, 3)
    P = np.einsum("mqk,...mkd->...mqd", w, tri)
    return P[..., 0, :], P[..., 1:, :]


def panel_regions(faces: np.ndarray, edges: np.ndarray, edge_assignment: np.ndarray,
                  folding: tuple[str, ...] = FOLDING_ASSIGNMENTS) -> np.ndarray:
    """Panel region of every face: faces joined across edges that do not fold.

    Returns
    -------
    ndarray, shape (f,), int
        Region labels 0..r-1, numbered by their lowest face.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces)
    key = {(int(min(a, b)), int(max(a, b))): k for k, (a, b) in enumerate(np.asarray(edges))}
    folds = np.isin(np.asarray(edge_assignment), list(folding))
    owner: dict[int, int] = {}
    rows, cols = [], []
    for fi, (a, b, c) in enumerate(faces):
        for u, v in ((a, b), (b, c), (c, a)):
            k = key.get((int(min(u, v)), int(max(u, v))))
            if k is None or folds[k]:
                continue
            if k in owner:
                rows.append(owner[k])
                cols.append(fi)
            else:
                owner[k] = fi
    n = len(faces)
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels


def _face_at(points: np.ndarray, rest2: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = rest2[faces]  # (f, 3, 2)
    w = _barycentric(np.broadcast_to(points[None], (len(faces),) + points.shape), tri)
    inside = (w >= -1e-9).all(-1)  # (f, q)
    hit = inside.argmax(0)
    hit[~inside.any(0)] = -1
    return hit


def make_marker_layout(rest_vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray,
                       edge_assignment: np.ndarray, marker_mm: float = 16.0,
                       margin_mm: float = 3.0, gap_mm: float = 8.0, count: int | None = None,
                       dictionary: str = "DICT_4X4_50", step_mm: float = 1.0,
                       source: str | None = None) -> MarkerLayout:
    """Place markers on the flat sheet, spread by farthest-point sampling.

    Every marker square (with ``margin_mm`` around it) lies inside one panel region, so
    off the folding creases and the sheet's edge. First one marker per region (the spot
    farthest from the region's edge, largest regions first), then farthest-point sampling
    over all regions while a marker fits at least ``marker_mm + gap_mm`` (Chebyshev,
    centre to centre: squares at least ``gap_mm`` apart) from every chosen one.

    Parameters
    ----------
    rest_vertices : ndarray, shape (n, 3) or (n, 2)
        Flat sheet, mm (z ignored).
    faces : ndarray, shape (f, 3)
    edges : ndarray, shape (e, 2)
    edge_assignment : ndarray, shape (e,)
        FOLD assignment per edge; edges in :data:`FOLDING_ASSIGNMENTS` split regions.
    marker_mm : float
        Marker side, mm.
    margin_mm : float
        Clearance from creases and the sheet edge, mm.
    gap_mm : float
        Least gap between two markers, mm.
    count : int, optional
        Most markers; default as many as fit (at most the dictionary's size).
    dictionary : str
        ArUco dictionary (default DICT_4X4_50).
    step_mm : float
        Grid step of candidate centres, mm.
    source : str, optional
        Free text stored in the layout.

    Returns
    -------
    MarkerLayout
        Ids 0..m-1 in the order chosen.

    Raises
    ------
    CalibrationError
        When no marker fits anywhere (markers too large for the panels).
    """
    import shapely

    rest2 = np.asarray(rest_vertices, dtype=float)[:, :2]
    faces = np.asarray(faces, dtype=int)
    edges = np.asarray(edges, dtype=int)
    assign = np.asarray(edge_assignment)
    dict_size = aruco_dictionary(dictionary).bytesList.shape[0]
    limit = dict_size if count is None else min(int(count), dict_size)
    labels = panel_regions(faces, edges, assign)
    tris = shapely.polygons(rest2[faces])
    sheet = shapely.union_all(tris).buffer(0)
    h = marker_mm / 2
    cand, cand_region, clearance = [], [], []
    region_order = []
    for r in range(labels.max() + 1):
        region = shapely.union_all(tris[labels == r]).buffer(1e-9).buffer(-1e-9)
        inner = region.buffer(-margin_mm, join_style="mitre")
        if inner.is_empty:
            continue
        x0, y0, x1, y1 = inner.bounds
        xs = np.arange(np.ceil((x0 + h) / step_mm) * step_mm, x1 - h + 1e-9, step_mm)
        ys = np.arange(np.ceil((y0 + h) / step_mm) * step_mm, y1 - h + 1e-9, step_mm)
        if len(xs) == 0 or len(ys) == 0:
            continue
        gx, gy = np.meshgrid(xs, ys)
        c = np.column_stack([gx.ravel(), gy.ravel()])
        boxes = shapely.box(c[:, 0] - h, c[:, 1] - h, c[:, 0] + h, c[:, 1] + h)
        shapely.prepare(inner)
        ok = shapely.contains(inner, boxes)
        if not ok.any():
            continue
        c = c[ok]
        cand.append(c)
        cand_region.append(np.full(len(c), r))
        clearance.append(shapely.distance(region.boundary, shapely.points(c)))
        region_order.append((region.area, r))
    if not cand:
        raise CalibrationError(f"no {marker_mm:g} mm marker fits inside any panel with a "
                               f"{margin_mm:g} mm margin: use smaller markers", "markers")
    C = np.concatenate(cand)
    Creg = np.concatenate(cand_region)
    Ccl = np.concatenate(clearance)
    need = marker_mm + gap_mm
    chosen: list[int] = []
    dmin = np.full(len(C), np.inf)
    cheb = np.full(len(C), np.inf)

    def take(k: int) -> None:
        chosen.append(k)
        d = C - C[k]
        np.minimum(dmin, np.hypot(d[:, 0], d[:, 1]), out=dmin)
        np.minimum(cheb, np.abs(d).max(1), out=cheb)

    for _, r in sorted(region_order, key=lambda a: (-a[0], a[1])):
        if len(chosen) >= limit:
            break
        mask = (Creg == r) & (cheb >= need - 1e-9)
        if mask.any():
            take(int(np.flatnonzero(mask)[np.argmax(Ccl[mask])]))
    while len(chosen) < limit:
        mask = cheb >= need - 1e-9
        if not mask.any():
            break
        take(int(np.flatnonzero(mask)[np.argmax(dmin[mask])]))
    if count is not None and len(chosen) < count:
        log.warning("only %d of %d markers of %g mm fit (gap %g mm, margin %g mm)",
                    len(chosen), count, marker_mm, gap_mm, margin_mm)
    centres = C[chosen]
    face_idx = _face_at(centres, rest2, faces)
    if (face_idx < 0).any():  # cannot happen for points inside the sheet; keep it loud
        raise CalibrationError("a marker centre fell outside every face", "markers")
    crease_mask = np.isin(assign, list(FOLDING_ASSIGNMENTS))
    creases = rest2[edges[crease_mask]]
    outline = np.asarray(sheet.exterior.coords) if sheet.geom_type == "Polygon" else \
        np.asarray(max(sheet.geoms, key=lambda g: g.area).exterior.coords)
    bx = rest2.max(0)
    log.info("%d markers of %g mm on %d panel regions", len(chosen), marker_mm,
             labels.max() + 1)
    return MarkerLayout(ids=np.arange(len(chosen)), centres=centres, faces=face_idx,
                        face_uv=rest2[faces[face_idx]], marker_mm=marker_mm,
                        dictionary=dictionary, regions=Creg[chosen], outline=outline[:-1],
                        creases=creases, sheet_size=(float(bx[0]), float(bx[1])),
                        mesh_counts=(len(rest2), len(faces)), source=source)


def layout_for_plan(record, marker_mm: float = 16.0, margin_mm: float = 3.0,
                    gap_mm: float = 8.0, count: int | None = None,
                    dictionary: str = "DICT_4X4_50", step_mm: float = 1.0) -> MarkerLayout:
    """:func:`make_marker_layout` on a plan's mesh.

    Parameters
    ----------
    record : planner.plan_document.PlanRecord or path
        A plan (or its folder, read with :func:`planner.plan_document.read_plan`).

    Other parameters as :func:`make_marker_layout`.
    """
    if not hasattr(record, "arrays"):
        from stringfold.planner.formats.plan_files import read_plan
        record = read_plan(record)
    z = record.arrays
    src = record.doc.get("source") if isinstance(record.doc, dict) else None
    return make_marker_layout(z["rest_vertices"], z["faces"], z["edges"], z["edge_assignment"],
                              marker_mm=marker_mm, margin_mm=margin_mm, gap_mm=gap_mm,
                              count=count, dictionary=dictionary, step_mm=step_mm,
                              source=src)

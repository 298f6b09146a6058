"""Where the ArUco markers go on a plan's sheet: on its panels, off the creases and apart.

A panel region is a set of mesh faces joined by edges that do not fold (panels and flat
facet creases, :func:`panel_regions`). :func:`make_marker_layout` puts every marker square
(with a margin, mm) inside one region, one per region first, then spread over all of them
by farthest-point sampling; :func:`layout_for_plan` does it on a plan's mesh. The result
is a :class:`calibration.marker_layout.MarkerLayout` (its file and SVG live there).
"""
from __future__ import annotations

import logging

import numpy as np

from .aruco_dictionaries import aruco_dictionary
from .errors import CalibrationError
from .marker_layout import MarkerLayout, barycentric

__all__ = ["FOLDING_ASSIGNMENTS", "face_at", "layout_for_plan", "make_marker_layout",
           "panel_regions"]

log = logging.getLogger(__name__)

#: FOLD assignments of edges a marker must not cross (mountain, valley, unassigned, hinge)
FOLDING_ASSIGNMENTS = ("M", "V", "U", "J")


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


def face_at(points: np.ndarray, rest2: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The face holding each point on the flat sheet.

    Parameters
    ----------
    points : ndarray, shape (q, 2)
        Points on the flat sheet, mm.
    rest2 : ndarray, shape (n, 2)
        The flat sheet's vertices, mm.
    faces : ndarray, shape (f, 3)
        Triangles.

    Returns
    -------
    ndarray, shape (q,), int
        Face index, the lowest of those holding the point; -1 for a point on none.
    """
    tri = rest2[faces]  # (f, 3, 2)
    w = barycentric(np.broadcast_to(points[None], (len(faces),) + points.shape), tri)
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
    face_idx = face_at(centres, rest2, faces)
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
    record : stringfold.planner.PlanRecord or path
        A plan (or its folder, read with :func:`stringfold.planner.read_plan`).

    Other parameters as :func:`make_marker_layout`.
    """
    if not hasattr(record, "arrays"):
        from stringfold.planner import read_plan

        record = read_plan(record)
    z = record.arrays
    src = record.doc.get("source") if isinstance(record.doc, dict) else None
    return make_marker_layout(z["rest_vertices"], z["faces"], z["edges"], z["edge_assignment"],
                              marker_mm=marker_mm, margin_mm=margin_mm, gap_mm=gap_mm,
                              count=count, dictionary=dictionary, step_mm=step_mm,
                              source=src)

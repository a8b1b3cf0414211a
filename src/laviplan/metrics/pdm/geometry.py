"""Geometry: ego boxes, points in polygons (drivable area, lanes, intersections), red-light
polygons, and the relative angle of nuPlan's ahead / behind tests.

The ego box is the Pacifica around the rear axle (:mod:`laviplan.metrics.pdm.constants`). "Inside a
polygon" is strict (boundary points are outside), as shapely's ``contains``; "touching" a polygon
counts, as shapely's ``intersects``.

Points in polygons are tested by compiled code (:mod:`~laviplan.metrics.pdm._geometry_kernel`) on a
:class:`PolygonIndex` built once per scene (:func:`scene_cached`): a grid settles the points away
from every boundary, an exact crossing test (orientations trusted only beyond their rounding
bound) the others, and shapely the few that lie on an edge or within rounding of one; the answers
are shapely's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from laviplan.metrics.pdm.constants import CENTER_OFFSET, HALF_L, HALF_W

__all__ = ["ego_geometry", "ego_boxes", "scene_cached", "PolygonArrays", "PolygonIndex", "polygon_index", "inside_any", "all_inside_any",
           "inside_each", "in_several_lanes", "intersection_index", "in_intersection", "relative_angle", "boxes_touch_polygon"]


def ego_geometry(poses: np.ndarray, c: np.ndarray | None = None, s: np.ndarray | None = None,
                 speed: np.ndarray | None = None):
    """Box centres (..., 3), corners (..., 4, 2) (front-left, rear-left, rear-right, front-right)
    and the boxes as the contact test reads them (..., 6) (centre, heading cosine and sine,
    velocity; :func:`laviplan.metrics.pdm.collisions.first_contacts`) of ego rear-axle poses
    (..., 3) with their heading cosines and sines ``c, s`` (computed unless given) and ``speed``
    (0 unless given). Compiled."""
    from laviplan.metrics.pdm._geometry_kernel import ego_frames

    poses = np.asarray(poses, dtype=np.float64)
    shape = poses.shape[:-1]
    flat = np.ascontiguousarray(poses.reshape(-1, shape[-1] if shape else 1, 3))
    cos_p, sin_p = np.cos(flat[..., 2]), np.sin(flat[..., 2])
    c = cos_p if c is None else np.ascontiguousarray(c, dtype=np.float64).reshape(flat.shape[:2])
    s = sin_p if s is None else np.ascontiguousarray(s, dtype=np.float64).reshape(flat.shape[:2])
    speed = np.zeros(flat.shape[:2]) if speed is None else np.ascontiguousarray(speed, dtype=np.float64).reshape(flat.shape[:2])
    centers, corners, boxes = np.empty(flat.shape), np.empty(flat.shape[:2] + (4, 2)), np.empty(flat.shape[:2] + (6,))
    ego_frames(flat, c, s, cos_p, sin_p, speed, CENTER_OFFSET, HALF_L, HALF_W, centers, corners, boxes)
    return centers.reshape(shape + (3,)), corners.reshape(shape + (4, 2)), boxes.reshape(shape + (6,))


def ego_boxes(states) -> np.ndarray:
    """Ego box centre poses (..., 3) from rear-axle states (..., 3)."""
    return ego_geometry(states)[0]


def scene_cached(scene, name: str, build):
    """``build(scene)``, computed once per scene object and kept beside its cached properties (the
    scorer's per-scene geometry: polygon indexes, agent tracks). Like those, it assumes the scene
    is not modified after it was first scored."""
    store = scene.__dict__.setdefault("_pdm_cache", {})
    if name not in store:
        store[name] = build(scene)
    return store[name]


class PolygonArrays(NamedTuple):
    """The arrays of the compiled point-in-polygon test (:func:`polygon_index`).

    - ``xy`` (V, 2): each polygon's rings, closed, stacked; edge e runs from ``xy[e]`` to
      ``xy[e + 1]``, and ``edges`` (E,) lists every e.
    - Slabs: each polygon is cut into slabs across its longer side (about one per edge);
      ``slab_edges[slab_ptr[j]:slab_ptr[j + 1]]`` are the edges that reach slab j. ``info`` (P, 3):
      whether the slabs run along x (coordinates swapped), the number of slabs, the polygon's first
      slab; ``bounds`` (P, 6): bounding box, the slabs' origin and width.
    - A grid over the polygons' bounding box (``grid_box``: origin x, y and cell size): each cell 1
      (inside a polygon), 0 (outside all) or 2 (a boundary passes near: test the point itself).
    """

    xy: np.ndarray
    edges: np.ndarray
    slab_edges: np.ndarray
    slab_ptr: np.ndarray
    info: np.ndarray
    bounds: np.ndarray
    grid: np.ndarray
    grid_box: np.ndarray


class PolygonIndex(NamedTuple):
    """Polygons (shapely, possibly prepared) with their :class:`PolygonArrays`."""

    polygons: list
    arrays: PolygonArrays


_MAX_SLABS = 1024
_GRID_CELL = 0.5  # m
_GRID_MAX_CELLS = 1 << 17  # the cell grows beyond this


def _slabs(pts: np.ndarray, e: np.ndarray):
    """One polygon's slabs: (swap, count, origin, width) and, per slab, its edges (e: edge starts
    in ``pts``)."""
    x0, y0 = pts.min(0)
    x1, y1 = pts.max(0)
    swap = bool(x1 - x0 > y1 - y0)  # slabs across the longer side
    axis = 0 if swap else 1
    lo, width = (x0, x1 - x0) if swap else (y0, y1 - y0)
    n_slabs = int(min(max(len(e), 1), _MAX_SLABS)) if width > 0 else 1
    step = width / n_slabs if width > 0 else 1.0
    a, b = pts[e, axis], pts[e + 1, axis]
    s0 = np.clip(np.floor((np.minimum(a, b) - lo) / step), 0, n_slabs - 1).astype(np.int64)
    s1 = np.clip(np.floor((np.maximum(a, b) - lo) / step), 0, n_slabs - 1).astype(np.int64)
    span = s1 - s0 + 1
    slab = np.repeat(s0, span) + (np.arange(span.sum()) - np.repeat(np.cumsum(span) - span, span))
    order = np.argsort(slab, kind="stable")
    return (swap, n_slabs, lo, step), np.repeat(e, span)[order], np.bincount(slab, minlength=n_slabs)


def polygon_index(polygons: list, grid: bool = True) -> PolygonIndex:
    """The :class:`PolygonIndex` of shapely polygons (their rings' coordinates as shapely holds
    them); ``grid=False`` leaves the grid empty (for :func:`inside_each`, which does not read it)."""
    import shapely

    from laviplan.metrics.pdm._geometry_kernel import fill_grid

    xy, edges, slab_edges, counts, info, bounds = [], [], [], [], [], []
    n_vertices = n_slabs_total = 0
    for poly in polygons:
        rings = [shapely.get_coordinates(r) for r in (poly.exterior, *poly.interiors)]
        pts = np.concatenate(rings)
        starts = np.cumsum([0] + [len(r) for r in rings])
        e = np.concatenate([np.arange(a, b - 1) for a, b in zip(starts[:-1], starts[1:])])
        (swap, n_slabs, lo, step), per_slab, count = _slabs(pts, e)
        edges.append(e + n_vertices)
        slab_edges.append(per_slab + n_vertices)
        counts.append(count)
        info.append((int(swap), n_slabs, n_slabs_total))
        bounds.append((*pts.min(0), *pts.max(0), lo, step))
        xy.append(pts)
        n_vertices += len(pts)
        n_slabs_total += n_slabs

    def stacked(parts, shape, dtype):
        return np.ascontiguousarray(np.concatenate(parts) if parts else np.zeros(shape), dtype=dtype)

    xy = stacked(xy, (0, 2), np.float64)
    slab_ptr = np.concatenate([[0], np.cumsum(stacked(counts, (0,), np.int64))]).astype(np.int64)
    lo, hi = (xy.min(0), xy.max(0)) if len(xy) else (np.zeros(2), np.zeros(2))
    cell = max(_GRID_CELL, float(np.sqrt((hi - lo).prod() / _GRID_MAX_CELLS)))
    origin = lo - cell
    nx, ny = (np.floor((hi - origin) / cell).astype(np.int64) + 2) if len(xy) and grid else (0, 0)
    arrays = PolygonArrays(xy, stacked(edges, (0,), np.int64), stacked(slab_edges, (0,), np.int64), slab_ptr,
                           np.asarray(info, dtype=np.int64).reshape(-1, 3),
                           np.asarray(bounds, dtype=np.float64).reshape(-1, 6), np.zeros((ny, nx), dtype=np.int8),
                           np.array([origin[0], origin[1], cell]))
    fill_grid(arrays)
    return PolygonIndex(list(polygons), arrays)


def inside_any(index: PolygonIndex, points: np.ndarray) -> np.ndarray:
    """(...,) bool: is each point (..., 2) strictly inside at least one polygon of ``index``?
    (Boundary points are outside, as shapely's ``contains``.)

    Compiled: the grid settles the points far from every boundary, the crossing test the others
    that doubles can decide exactly; the few it cannot (on an edge, or within rounding of one) are
    left to shapely.
    """
    return all_inside_any(index, points[..., None, :])


def all_inside_any(index: PolygonIndex, points: np.ndarray) -> np.ndarray:
    """(...,) bool: are all G points of each group (..., G, 2) strictly inside polygons of
    ``index`` (each inside one, as :func:`inside_any`)?"""
    from laviplan.metrics.pdm._geometry_kernel import points_in_polygons

    shape, group = points.shape[:-2], points.shape[-2]
    if not index.polygons:
        return np.zeros(shape, dtype=bool)
    flat = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    state = np.empty(len(flat) // group if group else 0, dtype=np.int8)
    points_in_polygons(index.arrays, flat, group, state)
    out = state == 1
    undecided = np.nonzero(state < 0)[0]
    if undecided.size:
        pts = flat.reshape(-1, group, 2)[undecided].reshape(-1, 2)
        out[undecided] = _inside_any_shapely(index.polygons, pts[:, 0], pts[:, 1]).reshape(-1, group).all(-1)
    return out.reshape(shape)


def _inside_any_shapely(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    import shapely

    out = np.zeros(x.shape, dtype=bool)
    for poly in polygons:
        out |= shapely.contains_xy(poly, x, y)
    return out


def inside_each(index: PolygonIndex, points: np.ndarray) -> np.ndarray:
    """(..., P) bool: is each point (..., 2) strictly inside each polygon of ``index``? (Compiled,
    the undecided points left to shapely, as :func:`inside_any`.)"""
    from laviplan.metrics.pdm._geometry_kernel import points_in_each

    shape = points.shape[:-1]
    flat = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    state = np.empty((len(flat), len(index.polygons)), dtype=np.int8)
    points_in_each(index.arrays, flat, state)
    out = state == 1
    for j, p in zip(*np.nonzero(state < 0)):
        out[j, p] = _inside_any_shapely([index.polygons[p]], flat[j, :1], flat[j, 1:])[0]
    return out.reshape(shape + (len(index.polygons),))


def in_several_lanes(scene, corners: np.ndarray) -> np.ndarray:
    """'Ego in several lanes' for boxes (M, 4, 2): corners strictly inside more than one lane
    polygon, and no lane polygon holding all four corners."""
    m = len(corners)
    if m == 0 or not scene.lanes:
        return np.zeros(m, dtype=bool)
    inside = inside_each(scene_cached(scene, "lanes", lambda s: polygon_index(s.lane_polygons, grid=False)), corners)
    touched = inside.any(1).sum(-1) > 1  # inside: (M, 4 corners, lanes)
    whole = inside.all(1).any(-1)
    return touched & ~whole


def intersection_index(scene) -> PolygonIndex:
    """The :class:`PolygonIndex` of the scene's intersections (cached)."""
    return scene_cached(scene, "intersections", lambda s: polygon_index(s.intersection_polygons))


def in_intersection(scene, points: np.ndarray) -> np.ndarray:
    """(...,) bool: is each point (..., 2) strictly inside an intersection polygon?"""
    return inside_any(intersection_index(scene), points)


def relative_angle(ego_pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) between the ego heading and the direction from the ego reference
    point to ``point``, as nuPlan's ``get_agent_relative_angle`` computes it (arccos of the dot
    product with the normalised direction): NaN when the points coincide or the dot product
    rounds past 1, and NaN is neither ahead nor behind."""
    dx = point[..., 0] - ego_pose[..., 0]
    dy = point[..., 1] - ego_pose[..., 1]
    norm = np.sqrt(dx * dx + dy * dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.cos(ego_pose[..., 2]) * (dx / norm) + np.sin(ego_pose[..., 2]) * (dy / norm)
        return np.arccos(cos)



def boxes_touch_polygon(polygon, corners: np.ndarray) -> np.ndarray:
    """Does each box (M, 4, 2) touch (intersect) the shapely ``polygon``? Boxes whose bounding box
    misses the polygon's are settled without a shapely call."""
    import shapely

    corners = np.asarray(corners, dtype=np.float64)
    out = np.zeros(len(corners), dtype=bool)
    if len(corners) == 0:
        return out
    x0, y0, x1, y1 = polygon.bounds
    cx, cy = corners[..., 0], corners[..., 1]
    near = np.nonzero((cx.max(-1) >= x0) & (cx.min(-1) <= x1) & (cy.max(-1) >= y0) & (cy.min(-1) <= y1))[0]
    if near.size:
        out[near] = shapely.intersects(polygon, shapely.polygons(corners[near]))
    return out

"""Geometry: ego boxes, points in polygons (drivable area, lanes, intersections), red-light
polygons, and the relative angle of nuPlan's ahead / behind tests.

The ego box is the Pacifica around the rear axle (:mod:`laviplan.metrics.pdm.constants`). "Inside a
polygon" is strict (boundary points are outside), as shapely's ``contains``; "touching" a polygon
counts, as shapely's ``intersects``.
"""

from __future__ import annotations

import numpy as np

from laviplan.metrics.pdm.constants import CENTER_OFFSET, HALF_L, HALF_W

__all__ = ["ego_geometry", "ego_boxes", "inside_any", "in_several_lanes", "in_intersection", "relative_angle",
           "boxes_touch_polygon"]


def ego_geometry(poses: np.ndarray, c: np.ndarray | None = None, s: np.ndarray | None = None):
    """Box centres (..., 3), corners (..., 4, 2) (front-left, rear-left, rear-right, front-right)
    and heading cosines and sines (...) of ego rear-axle poses (..., 3) (cosines and sines are
    computed unless given)."""
    if c is None or s is None:
        c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    centers = np.empty(poses.shape)
    cx = centers[..., 0] = poses[..., 0] + CENTER_OFFSET * c
    cy = centers[..., 1] = poses[..., 1] + CENTER_OFFSET * s
    centers[..., 2] = poses[..., 2]
    lc, ls, wc, ws = HALF_L * c, HALF_L * s, HALF_W * c, HALF_W * s
    corners = np.empty(poses.shape[:-1] + (4, 2))
    corners[..., 0, 0], corners[..., 0, 1] = cx + lc - ws, cy + ls + wc
    corners[..., 1, 0], corners[..., 1, 1] = cx - lc - ws, cy - ls + wc
    corners[..., 2, 0], corners[..., 2, 1] = cx - lc + ws, cy - ls - wc
    corners[..., 3, 0], corners[..., 3, 1] = cx + lc + ws, cy + ls - wc
    return centers, corners, c, s


def ego_boxes(states) -> np.ndarray:
    """Ego box centre poses (..., 3) from rear-axle states (..., 3)."""
    s = np.asarray(states, dtype=np.float64)
    c = s.copy()
    c[..., 0] += CENTER_OFFSET * np.cos(s[..., 2])
    c[..., 1] += CENTER_OFFSET * np.sin(s[..., 2])
    return c



def inside_any(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Is each point (x, y) strictly inside at least one of the (prepared) polygons? (boundary
    points are outside, as shapely's ``contains``).

    Many points (the DAC test of K x 41 x 4 corners) go through :func:`_inside_any_grid`, which
    settles the points far from every polygon boundary on a grid and tests the rest exactly.
    """
    if x.size >= _GRID_MIN_POINTS:
        return _inside_any_grid(polygons, x, y)
    return _inside_any_exact(polygons, x, y)


def _inside_any_exact(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    import shapely

    if len(polygons) == 1:
        return shapely.contains_xy(polygons[0], x, y)
    out = np.zeros(x.shape, dtype=bool)
    for poly in polygons:
        x0, y0, x1, y1 = poly.bounds
        idx = np.nonzero(~out & (x > x0) & (x < x1) & (y > y0) & (y < y1))[0]
        if idx.size:
            out[idx] = shapely.contains_xy(poly, x[idx], y[idx])
    return out


_GRID_MIN_POINTS = 4000
_GRID_CELL = 0.25  # m
_GRID_MAX_CELLS = 400_000


def _inside_any_grid(polygons: list, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`_inside_any_exact`'s answer, with most points settled on a grid of 0.25 m cells.

    Every polygon boundary is sampled at most one cell apart (both ends of each edge included), so
    each boundary point lies in a cell next to (or holding) a sample; the cells holding samples,
    dilated by two cells, are "dirty". A clean cell is then at least one cell width away from every
    boundary, so all of it lies on one side: each run of clean cells along a grid row is settled by
    one exact test of its first cell's centre. Points in clean cells take their run's answer;
    points in dirty cells (within about 0.75 m of a boundary) are tested exactly.
    """
    x0, y0 = float(x.min()) - 3 * _GRID_CELL, float(y.min()) - 3 * _GRID_CELL
    nx = int((float(x.max()) - x0) / _GRID_CELL) + 4
    ny = int((float(y.max()) - y0) / _GRID_CELL) + 4
    if nx * ny > _GRID_MAX_CELLS:
        return _inside_any_exact(polygons, x, y)
    # Boundary samples -> dirty cells.
    dirty = np.zeros((ny, nx), dtype=bool)
    x1, y1 = x0 + nx * _GRID_CELL, y0 + ny * _GRID_CELL
    for poly in polygons:
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)[:, :2]
            a, b = pts[:-1], pts[1:]
            near = ((np.minimum(a[:, 0], b[:, 0]) <= x1) & (np.maximum(a[:, 0], b[:, 0]) >= x0)
                    & (np.minimum(a[:, 1], b[:, 1]) <= y1) & (np.maximum(a[:, 1], b[:, 1]) >= y0))
            a, d = a[near], (b - a)[near]
            if not len(a):
                continue
            n = np.ceil(np.hypot(d[:, 0], d[:, 1]) / _GRID_CELL).astype(int) + 1  # samples per edge
            seg = np.repeat(np.arange(len(d)), n)
            t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
            sx = np.floor((a[seg, 0] + t * d[seg, 0] - x0) / _GRID_CELL).astype(int)
            sy = np.floor((a[seg, 1] + t * d[seg, 1] - y0) / _GRID_CELL).astype(int)
            keep = (sx >= 0) & (sx < nx) & (sy >= 0) & (sy < ny)
            dirty[sy[keep], sx[keep]] = True
    for _ in range(2):  # dilate by one cell (8-neighbourhood), twice
        grown = dirty.copy()
        grown[1:] |= dirty[:-1]
        grown[:-1] |= dirty[1:]
        dirty = grown.copy()
        dirty[:, 1:] |= grown[:, :-1]
        dirty[:, :-1] |= grown[:, 1:]
    # Runs of clean cells along rows, each settled by its first cell.
    clean = ~dirty
    first = clean.copy()
    first[:, 1:] &= dirty[:, :-1]
    first, clean = first.ravel(), clean.ravel()
    starts = np.nonzero(first)[0]
    run = np.cumsum(first) - 1
    cx = x0 + (starts % nx + 0.5) * _GRID_CELL
    cy = y0 + (starts // nx + 0.5) * _GRID_CELL
    cell = np.full(clean.size, -1, dtype=np.int8)  # -1 dirty, 0 outside, 1 inside
    cell[clean] = _inside_any_exact(polygons, cx, cy)[run[clean]]
    # Points.
    ix = np.floor((x - x0) / _GRID_CELL).astype(int)
    iy = np.floor((y - y0) / _GRID_CELL).astype(int)
    where = cell[iy * nx + ix]
    out = where == 1
    near = np.nonzero(where < 0)[0]
    if near.size:
        out[near] = _inside_any_exact(polygons, x[near], y[near])
    return out


def in_several_lanes(scene, corners: np.ndarray) -> np.ndarray:
    """'Ego in several lanes' for boxes (M, 4, 2): corners strictly inside more than one lane
    polygon, and no lane polygon holding all four corners."""
    import shapely

    m = len(corners)
    if m == 0 or not scene.lanes:
        return np.zeros(m, dtype=bool)
    flat = corners.reshape(-1, 2)
    inside = np.stack([shapely.contains_xy(p, flat[:, 0], flat[:, 1]) for p in scene.lane_polygons])
    inside = inside.reshape(len(scene.lanes), m, 4)
    touched = inside.any(-1).sum(0) > 1
    whole = inside.all(-1).any(0)
    return touched & ~whole


def in_intersection(scene, points: np.ndarray) -> np.ndarray:
    """Is each point (M, 2) strictly inside an intersection polygon?"""
    if len(points) == 0 or not scene.intersections:
        return np.zeros(len(points), dtype=bool)
    return inside_any(scene.intersection_polygons, points[:, 0], points[:, 1])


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

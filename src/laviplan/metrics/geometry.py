"""Vectorised BEV geometry in numpy: oriented boxes, separating-axis tests, polylines (the polyline
projection and distance tests compiled with numba, imported at their first call).

Boxes are given by centre ``(x, y)``, ``heading`` and half extents ``(hl, hw)`` (half length
along the heading, half width across it); every function broadcasts over leading axes.

>>> import numpy as np
>>> a = np.array([0.0, 0.0, 0.0]); b = np.array([3.9, 0.0, np.pi / 2])
>>> bool(boxes_overlap(a, (2.0, 1.0), b, (1.0, 1.0)))   # 2 + 1 > 3.9? no: 3.9 > 3.0
False
>>> bool(boxes_overlap(a, (2.0, 1.0), b - [1.0, 0, 0], (1.0, 1.0)))
True
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle",
    "box_corners",
    "boxes_overlap",
    "segment_box_overlap",
    "agent_states_at",
    "agent_speeds_at",
    "polyline_project",
    "polyline_distance",
    "polyline_within",
    "resample_polyline",
    "polyline_headings",
]


def wrap_angle(a):
    """Angles to (-pi, pi]."""
    return np.arctan2(np.sin(a), np.cos(a))


def box_corners(pose, half_length, half_width, forward_offset=0.0):
    """Corners (..., 4, 2) in the order front-left, rear-left, rear-right, front-right.

    ``pose`` (..., 3) is a reference point and heading; the box centre lies ``forward_offset``
    metres ahead of it along the heading (for the ego: rear axle -> box centre).
    """
    pose = np.asarray(pose, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    cx = pose[..., 0] + forward_offset * c
    cy = pose[..., 1] + forward_offset * s
    hl = np.asarray(half_length, dtype=np.float64)
    hw = np.asarray(half_width, dtype=np.float64)
    signs_l = np.array([1.0, -1.0, -1.0, 1.0])
    signs_w = np.array([1.0, 1.0, -1.0, -1.0])
    dl = hl[..., None] * signs_l
    dw = hw[..., None] * signs_w
    x = cx[..., None] + dl * c[..., None] - dw * s[..., None]
    y = cy[..., None] + dl * s[..., None] + dw * c[..., None]
    return np.stack([x, y], axis=-1)


def _extent_on(ux, uy, c, s, hl, hw):
    """Half extent of a box (axis cos/sin c, s; half sizes hl, hw) projected on unit axis u."""
    return hl * np.abs(ux * c + uy * s) + hw * np.abs(-ux * s + uy * c)


def boxes_overlap(pose_a, half_a, pose_b, half_b):
    """Separating-axis test of two oriented boxes (touching counts); broadcasts, returns bool.

    ``pose_*`` (..., 3) are box centres and headings; ``half_*`` (..., 2) or a pair are
    (half length, half width).
    """
    pa = np.asarray(pose_a, dtype=np.float64)
    pb = np.asarray(pose_b, dtype=np.float64)
    ha = np.asarray(half_a, dtype=np.float64)
    hb = np.asarray(half_b, dtype=np.float64)
    dx = pb[..., 0] - pa[..., 0]
    dy = pb[..., 1] - pa[..., 1]
    ca, sa = np.cos(pa[..., 2]), np.sin(pa[..., 2])
    cb, sb = np.cos(pb[..., 2]), np.sin(pb[..., 2])
    hla, hwa, hlb, hwb = ha[..., 0], ha[..., 1], hb[..., 0], hb[..., 1]
    out = None
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        sep = np.abs(dx * ux + dy * uy) > _extent_on(ux, uy, ca, sa, hla, hwa) + _extent_on(
            ux, uy, cb, sb, hlb, hwb
        )
        out = sep if out is None else (out | sep)
    return ~out


def segment_box_overlap(p0, p1, pose_b, half_b):
    """Does segment p0-p1 (..., 2) touch the oriented box (centre pose (..., 3), half sizes)?"""
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    pb = np.asarray(pose_b, dtype=np.float64)
    hb = np.asarray(half_b, dtype=np.float64)
    mx, my = (p0[..., 0] + p1[..., 0]) / 2, (p0[..., 1] + p1[..., 1]) / 2
    hx, hy = (p1[..., 0] - p0[..., 0]) / 2, (p1[..., 1] - p0[..., 1]) / 2
    dx, dy = pb[..., 0] - mx, pb[..., 1] - my
    cb, sb = np.cos(pb[..., 2]), np.sin(pb[..., 2])
    n = np.hypot(hx, hy)
    nx, ny = -hy / np.maximum(n, 1e-12), hx / np.maximum(n, 1e-12)
    out = None
    for ux, uy in ((cb, sb), (-sb, cb), (nx, ny)):
        r_seg = np.abs(hx * ux + hy * uy)
        r_box = _extent_on(ux, uy, cb, sb, hb[..., 0], hb[..., 1])
        sep = np.abs(dx * ux + dy * uy) > r_seg + r_box
        out = sep if out is None else (out | sep)
    return ~out


def agent_states_at(poses, times, dt: float = 0.1):
    """Agent poses (N, T0, 3) sampled at ``dt`` from t=0, evaluated at ``times`` (M,) -> (N, M, 3).

    Linear interpolation inside the log (headings interpolated along the short arc); past the end
    the agent keeps its last velocity and heading (constant-velocity extrapolation, as NAVSIM's TTC
    needs poses up to 4.9 s); before t=0 it is held at its first pose.
    """
    poses = np.asarray(poses, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    n, t0 = poses.shape[:2]
    if n == 0:
        return np.zeros((0, len(times), 3))
    u = np.clip(times / dt, 0.0, None)
    last = t0 - 1
    i = np.minimum(np.floor(u).astype(int), last - 1) if t0 > 1 else np.zeros(len(u), int)
    if t0 == 1:
        return np.repeat(poses[:, :1], len(times), axis=1)
    w = (u - i)[None, :]  # > 1 beyond the end: linear extrapolation of the last segment
    a = poses[:, i]
    b = poses[:, i + 1]
    xy = a[..., :2] + (b[..., :2] - a[..., :2]) * w[..., None]
    dh = wrap_angle(b[..., 2] - a[..., 2])
    h = np.where(w <= 1.0, a[..., 2] + dh * np.minimum(w, 1.0), b[..., 2])
    return np.concatenate([xy, wrap_angle(h)[..., None]], axis=-1)


def agent_speeds_at(poses, times, dt: float = 0.1):
    """Agent speeds (N, M) in m/s at ``times``, from the segment that contains each time."""
    poses = np.asarray(poses, dtype=np.float64)
    n, t0 = poses.shape[:2]
    if n == 0 or t0 < 2:
        return np.zeros((n, len(times)))
    seg = np.hypot(*np.diff(poses[..., :2], axis=1).transpose(2, 0, 1)) / dt  # (N, T0-1)
    i = np.clip(np.floor(np.asarray(times) / dt).astype(int), 0, t0 - 2)
    return seg[:, i]


def _polyline_and_points(line, points):
    return np.ascontiguousarray(line, dtype=np.float64), np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)


def _project(line, points):
    from laviplan.metrics.pdm._geometry_kernel import polyline_project as kernel

    line, pts = _polyline_and_points(line, points)
    if line.ndim != 2 or len(line) < 2:
        raise ValueError(f"a polyline needs at least 2 points (S, 2), got shape {line.shape}")
    along, dist2 = np.empty(len(pts)), np.empty(len(pts))
    kernel(line, pts, along, dist2)
    return along, dist2


def polyline_project(line, points):
    """Arc length (M,) of the closest point on polyline ``line`` (S, 2) to each point (M, 2)
    (shapely's ``LineString.project``: ends clamp, the first of equally close segments wins).
    Compiled (numba)."""
    return _project(line, points)[0]


def polyline_distance(line, points):
    """Distance (M,) of each point (M, 2) to polyline ``line`` (S, 2) (shapely's ``distance``).

    >>> polyline_distance([[0, 0], [10, 0], [10, 10]], [[5, 2], [12, 5], [-3, -4]]).tolist()
    [2.0, 2.0, 5.0]
    """
    return np.sqrt(_project(line, points)[1])


def polyline_within(line, points, distance: float, chunk: int = 4):
    """Is each point (M, 2) within ``distance`` of polyline ``line`` (S, 2)? (distance <= bound, as
    shapely's ``dwithin``.) Segments are grouped in chunks of ``chunk``; a point is tested exactly
    only against the chunks whose bounding box, grown by ``distance``, holds it. Compiled (numba).

    >>> polyline_within([[0, 0], [10, 0], [10, 10]], [[5, 0.5], [5, 0.6], [10.4, 5]], 0.5).tolist()
    [True, False, True]
    """
    from laviplan.metrics.pdm._geometry_kernel import polyline_within as kernel

    line, pts = _polyline_and_points(line, points)
    out = np.zeros(len(pts), dtype=bool)
    if len(pts) and len(line) > 1:
        kernel(line, pts, float(distance), int(chunk), out)
    return out


def resample_polyline(line, step: float):
    """Points every ``step`` metres along a polyline (both ends kept)."""
    line = np.asarray(line, dtype=np.float64)
    seg = np.hypot(*np.diff(line, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.append(np.arange(0.0, cum[-1], step), cum[-1])
    return np.stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])], 1)


def polyline_headings(line):
    """Heading (S,) of a polyline at each vertex (forward difference, last repeated)."""
    line = np.asarray(line, dtype=np.float64)
    d = np.diff(line, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.append(h, h[-1])

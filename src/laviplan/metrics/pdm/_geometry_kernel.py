"""The scorer's map and agent tests, compiled with numba: points in polygons, ego / agent box
contacts, distances to a polyline.

Kept apart (as :mod:`~laviplan.metrics.pdm._tracker_kernel`) so that importing
:mod:`laviplan.metrics.pdm` does not import numba; the first call compiles (cached on disk
afterwards). Each kernel computes what the numpy code it replaced computed, operation for
operation (the same sums in the same order, no fused multiply-adds), so its answers are the same
to the bit; trigonometric functions are evaluated by numpy beforehand and passed in.
"""

from __future__ import annotations

import numba
import numpy as np

# Shewchuk's bound on the rounding error of a 2D orientation determinant evaluated in doubles
# ("Adaptive precision floating-point arithmetic and fast robust geometric predicates", 1997).
_ORIENT_BOUND = (3.0 + 16.0 * 2.0**-53) * 2.0**-53
_TINY = 1e-280  # below this the products may be subnormal and the bound does not hold


@numba.njit(cache=True, nogil=True, inline="always")
def _in_polygon(xy, slab_edges, slab_ptr, info, bounds, p, px, py):  # pragma: no cover
    """1 when (px, py) is strictly inside polygon ``p`` (arrays of a
    :class:`~laviplan.metrics.pdm.geometry.PolygonArrays`), 0 when it is outside or on its
    boundary for certain, -1 when doubles cannot tell (the point lies on, or within rounding of,
    an edge).

    A crossing count along a ray in +x (+y for polygons with slabs along x: coordinates swapped,
    which mirrors the plane and keeps insideness), over the edges of the point's slab. The
    orientation of the point against an edge whose bounding box holds it is trusted only beyond
    its error bound, so every decided answer is exact.
    """
    if not (px > bounds[p, 0] and px < bounds[p, 2] and py > bounds[p, 1] and py < bounds[p, 3]):
        return 0
    swap = info[p, 0] == 1
    if swap:
        px, py = py, px
    s = int(np.floor((py - bounds[p, 4]) / bounds[p, 5]))
    slab = info[p, 2] + min(max(s, 0), info[p, 1] - 1)
    crossings = 0
    for i in range(slab_ptr[slab], slab_ptr[slab + 1]):
        e = slab_edges[i]
        ax, ay, bx, by = xy[e, 0], xy[e, 1], xy[e + 1, 0], xy[e + 1, 1]
        if swap:
            ax, ay, bx, by = ay, ax, by, bx
        if py < min(ay, by) or py > max(ay, by) or px > max(ax, bx):
            continue
        straddles = (ay > py) != (by > py)
        if px < min(ax, bx):
            crossings += straddles
            continue
        left = (bx - ax) * (py - ay)
        right = (by - ay) * (px - ax)
        det = left - right
        size = abs(left) + abs(right)
        if not abs(det) > _ORIENT_BOUND * size or size < _TINY:
            return -1
        if straddles and (det > 0.0) == (by > ay):
            crossings += 1
    return crossings & 1


@numba.njit(cache=True, nogil=True, inline="always")
def _in_any(xy, slab_edges, slab_ptr, info, bounds, px, py):  # pragma: no cover
    """1 when strictly inside one of the polygons, 0 when inside none, -1 when inside none for
    certain but undecided for one."""
    state = 0
    for p in range(info.shape[0]):
        s = _in_polygon(xy, slab_edges, slab_ptr, info, bounds, p, px, py)
        if s == 1:
            return 1
        if s < 0:
            state = -1
    return state


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(grid_box, v, axis):  # pragma: no cover
    """The grid index of coordinate v along axis (0: x, 1: y); monotone in v."""
    return int(np.floor((v - grid_box[axis]) / grid_box[2]))


@numba.njit(cache=True, nogil=True)
def points_in_polygons(arr, points, group, out):  # pragma: no cover
    """Per group of ``group`` consecutive points (M * group, 2): 1 when each is strictly inside one
    of the polygons, 0 when one is inside none, -1 when doubles cannot tell (:func:`_in_any`, the
    grid first); writes ``out`` (M,) int8."""
    xy, slab_edges, slab_ptr, info, bounds, grid, grid_box = (arr.xy, arr.slab_edges, arr.slab_ptr, arr.info,
                                                              arr.bounds, arr.grid, arr.grid_box)
    ny, nx = grid.shape
    for g in range(out.shape[0]):
        state = 1
        for j in range(g * group, (g + 1) * group):
            px, py = points[j, 0], points[j, 1]
            ix, iy = _cell(grid_box, px, 0), _cell(grid_box, py, 1)
            s = 2
            if ix >= 0 and ix < nx and iy >= 0 and iy < ny:
                s = grid[iy, ix]
            if s == 2:
                s = _in_any(xy, slab_edges, slab_ptr, info, bounds, px, py)
            if s == 0:
                state = 0
                break
            if s < 0:
                state = -1
        out[g] = state


@numba.njit(cache=True, nogil=True)
def points_in_each(arr, points, out):  # pragma: no cover
    """Per point (M, 2) and polygon (P): :func:`_in_polygon`; writes ``out`` (M, P) int8."""
    xy, slab_edges, slab_ptr, info, bounds = arr.xy, arr.slab_edges, arr.slab_ptr, arr.info, arr.bounds
    for j in range(points.shape[0]):
        for p in range(info.shape[0]):
            out[j, p] = _in_polygon(xy, slab_edges, slab_ptr, info, bounds, p, points[j, 0], points[j, 1])


@numba.njit(cache=True, nogil=True)
def fill_grid(arr):  # pragma: no cover
    """Fill ``arr.grid``. Cells that a boundary may reach (each edge cut into pieces of at most a
    cell, their bounding boxes grown by 1e-6 m, far beyond rounding) are 2; every other cell holds
    no boundary point, nor does a run of them along a row: the cells map to rectangles (the cell
    index is monotone in each coordinate), so the run's union is connected and lies on one side of
    every boundary, and one exact test of a cell centre settles it."""
    xy, slab_edges, slab_ptr, info, bounds, grid, grid_box = (arr.xy, arr.slab_edges, arr.slab_ptr, arr.info,
                                                              arr.bounds, arr.grid, arr.grid_box)
    ny, nx = grid.shape
    cell = grid_box[2]
    grow = 1e-6
    grid[:] = 0
    for e in arr.edges:
        ax, ay, bx, by = xy[e, 0], xy[e, 1], xy[e + 1, 0], xy[e + 1, 1]
        n = int(np.hypot(bx - ax, by - ay) / cell) + 1
        for i in range(n):
            t0, t1 = i / n, (i + 1) / n
            x0, x1 = ax + t0 * (bx - ax), ax + t1 * (bx - ax)
            y0, y1 = ay + t0 * (by - ay), ay + t1 * (by - ay)
            i0, i1 = max(_cell(grid_box, min(x0, x1) - grow, 0), 0), min(_cell(grid_box, max(x0, x1) + grow, 0), nx - 1)
            j0, j1 = max(_cell(grid_box, min(y0, y1) - grow, 1), 0), min(_cell(grid_box, max(y0, y1) + grow, 1), ny - 1)
            for jy in range(j0, j1 + 1):
                for ix in range(i0, i1 + 1):
                    grid[jy, ix] = 2
    for jy in range(ny):
        ix = 0
        while ix < nx:
            if grid[jy, ix] == 2:
                ix += 1
                continue
            end = ix
            while end < nx and grid[jy, end] != 2:
                end += 1
            cx = grid_box[0] + (ix + 0.5) * cell
            cy = grid_box[1] + (jy + 0.5) * cell
            state = _in_any(xy, slab_edges, slab_ptr, info, bounds, cx, cy)
            if state < 0 or _cell(grid_box, cx, 0) != ix or _cell(grid_box, cy, 1) != jy:
                state = 2
            for i in range(ix, end):
                grid[jy, i] = state
            ix = end


@numba.njit(cache=True, nogil=True)
def ego_frames(poses, c, s, cos_p, sin_p, speed, offset, half_l, half_w, centers, corners, boxes):  # pragma: no cover
    """Ego boxes of rear-axle poses (K, T, 3) with the heading's cosine and sine ``c, s`` (K, T):
    writes the box ``centers`` (K, T, 3) (``offset`` ahead), ``corners`` (K, T, 4, 2)
    (front-left, rear-left, rear-right, front-right) and ``boxes`` (K, T, 6) as
    :func:`box_contacts` reads them (centre, ``cos_p, sin_p``, velocity ``c * speed, s * speed``)."""
    for k in range(poses.shape[0]):
        for t in range(poses.shape[1]):
            ck, sk = c[k, t], s[k, t]
            cx = poses[k, t, 0] + offset * ck
            cy = poses[k, t, 1] + offset * sk
            centers[k, t, 0], centers[k, t, 1], centers[k, t, 2] = cx, cy, poses[k, t, 2]
            lc, ls, wc, ws = half_l * ck, half_l * sk, half_w * ck, half_w * sk
            corners[k, t, 0, 0], corners[k, t, 0, 1] = cx + lc - ws, cy + ls + wc
            corners[k, t, 1, 0], corners[k, t, 1, 1] = cx - lc - ws, cy - ls + wc
            corners[k, t, 2, 0], corners[k, t, 2, 1] = cx - lc + ws, cy - ls - wc
            corners[k, t, 3, 0], corners[k, t, 3, 1] = cx + lc + ws, cy + ls - wc
            boxes[k, t, 0], boxes[k, t, 1], boxes[k, t, 2], boxes[k, t, 3] = cx, cy, cos_p[k, t], sin_p[k, t]
            boxes[k, t, 4], boxes[k, t, 5] = ck * speed[k, t], sk * speed[k, t]


@numba.njit(cache=True, nogil=True)
def _separated(dx, dy, ca, sa, hla, hwa, cb, sb, hlb, hwb):  # pragma: no cover
    """The separating-axis test of two boxes (centre offset dx, dy; axis cosines and sines; half
    sizes), as :func:`laviplan.metrics.geometry.boxes_overlap` evaluates it: True when separated."""
    for a in range(4):
        if a == 0:
            ux, uy = ca, sa
        elif a == 1:
            ux, uy = -sa, ca
        elif a == 2:
            ux, uy = cb, sb
        else:
            ux, uy = -sb, cb
        ext_a = hla * abs(ux * ca + uy * sa) + hwa * abs(-ux * sa + uy * ca)
        ext_b = hlb * abs(ux * cb + uy * sb) + hwb * abs(-ux * sb + uy * cb)
        if abs(dx * ux + dy * uy) > ext_a + ext_b:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def box_contacts(ego, ego_half, erow, shift, speed, min_speed, agents, arow, half, radius, keep, key, chunk,
                 first, touch):  # pragma: no cover
    """Contacts of ego boxes with agent boxes over M rows (a row: an ego step, possibly projected
    forward, against the agents at a step).

    ``ego`` (K, T, 6): box centre x, y, heading cosine and sine, velocity x, y; row r takes ego
    step ``erow[r]`` moved by ``shift[r]`` seconds of that velocity; the ego steps count where
    ``speed`` (K, T) is at least ``min_speed``. ``agents`` (N, TA, 4): centre x, y, heading
    cosine and sine; row r takes agent step ``arow[r]``; ``half`` (N, 2) half lengths and widths,
    ``radius`` (N,) the two boxes' circumradii summed, ``keep`` (N,) the agents that count.
    Touching counts.

    Pre-filters, as before: the rows are cut into chunks of ``chunk``; a chunk of a (trajectory,
    agent) pair is examined only when the swept bounding boxes come within ``radius``, a row
    only when the centres do; then the separating-axis test. Writes ``first`` (K, N), the
    smallest ``key[r]`` of a contact (-1: none), and, when ``touch`` is (K, M), any contact per
    row.
    """
    n_traj, n_ag, m = ego.shape[0], agents.shape[0], erow.shape[0]
    n_chunks = (m + chunk - 1) // chunk
    hla, hwa = ego_half[0], ego_half[1]
    rows = touch.shape[0] > 0
    a_box = np.empty((n_ag, n_chunks, 4))  # agents' swept boxes: min x, max x, min y, max y
    for n in range(n_ag):
        for c in range(n_chunks):
            x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
            for r in range(c * chunk, min((c + 1) * chunk, m)):
                gx, gy = agents[n, arow[r], 0], agents[n, arow[r], 1]
                x0, x1, y0, y1 = min(x0, gx), max(x1, gx), min(y0, gy), max(y1, gy)
            a_box[n, c, 0], a_box[n, c, 1], a_box[n, c, 2], a_box[n, c, 3] = x0, x1, y0, y1
    ex = np.empty(m)
    ey = np.empty(m)
    e_box = np.empty((n_chunks, 4))
    for k in range(n_traj):
        for r in range(m):
            t = erow[r]
            ex[r] = ego[k, t, 0] + ego[k, t, 4] * shift[r]
            ey[r] = ego[k, t, 1] + ego[k, t, 5] * shift[r]
        for c in range(n_chunks):
            x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
            for r in range(c * chunk, min((c + 1) * chunk, m)):
                x0, x1, y0, y1 = min(x0, ex[r]), max(x1, ex[r]), min(y0, ey[r]), max(y1, ey[r])
            e_box[c, 0], e_box[c, 1], e_box[c, 2], e_box[c, 3] = x0, x1, y0, y1
        for n in range(n_ag):
            best = -1
            if keep[n]:
                rad = radius[n]
                rad2 = rad * rad
                for c in range(n_chunks):
                    if not (e_box[c, 0] <= a_box[n, c, 1] + rad and e_box[c, 1] >= a_box[n, c, 0] - rad
                            and e_box[c, 2] <= a_box[n, c, 3] + rad and e_box[c, 3] >= a_box[n, c, 2] - rad):
                        continue
                    for r in range(c * chunk, min((c + 1) * chunk, m)):
                        t, ta = erow[r], arow[r]
                        if not speed[k, t] >= min_speed:
                            continue
                        dx = agents[n, ta, 0] - ex[r]
                        dy = agents[n, ta, 1] - ey[r]
                        if not dx * dx + dy * dy <= rad2:
                            continue
                        if _separated(dx, dy, ego[k, t, 2], ego[k, t, 3], hla, hwa,
                                      agents[n, ta, 2], agents[n, ta, 3], half[n, 0], half[n, 1]):
                            continue
                        if rows:
                            touch[k, r] = True
                        if best < 0 or key[r] < best:
                            best = key[r]
            first[k, n] = best


@numba.njit(cache=True, nogil=True)
def segments_touch_boxes(p0, p1, boxes, half, out):  # pragma: no cover
    """Does segment ``p0[i]``-``p1[i]`` (M, 2) touch box i (``boxes`` (M, 4): centre x, y, heading
    cosine and sine; ``half`` (M, 2))? The separating-axis test of
    :func:`laviplan.metrics.geometry.segment_box_overlap`, as it evaluates it; writes ``out`` (M,)."""
    for i in range(p0.shape[0]):
        mx, my = (p0[i, 0] + p1[i, 0]) / 2, (p0[i, 1] + p1[i, 1]) / 2
        hx, hy = (p1[i, 0] - p0[i, 0]) / 2, (p1[i, 1] - p0[i, 1]) / 2
        dx, dy = boxes[i, 0] - mx, boxes[i, 1] - my
        cb, sb = boxes[i, 2], boxes[i, 3]
        n = max(np.hypot(hx, hy), 1e-12)
        nx, ny = -hy / n, hx / n
        touch = True
        for a in range(3):
            if a == 0:
                ux, uy = cb, sb
            elif a == 1:
                ux, uy = -sb, cb
            else:
                ux, uy = nx, ny
            r_seg = abs(hx * ux + hy * uy)
            r_box = half[i, 0] * abs(ux * cb + uy * sb) + half[i, 1] * abs(-ux * sb + uy * cb)
            if abs(dx * ux + dy * uy) > r_seg + r_box:
                touch = False
                break
        out[i] = touch


@numba.njit(cache=True, nogil=True)
def _closest(line, a, b, px, py):  # pragma: no cover
    """The segment from vertex a to vertex b of ``line``: the position along it in [0, 1] of the
    closest point to (px, py) and the squared distance (as the numpy code computed them)."""
    ax, ay = line[a, 0], line[a, 1]
    dx, dy = line[b, 0] - ax, line[b, 1] - ay
    rx, ry = px - ax, py - ay
    t = min(max((rx * dx + ry * dy) / max(dx * dx + dy * dy, 1e-300), 0.0), 1.0)
    ex, ey = rx - t * dx, ry - t * dy
    return t, ex * ex + ey * ey


@numba.njit(cache=True, nogil=True)
def polyline_project(line, points, along, dist2):  # pragma: no cover
    """Arc length of the closest point of ``line`` (S, 2) to each point (M, 2) (the first of
    equally close segments) and the squared distance to it; writes ``along`` and ``dist2`` (M,)."""
    n_seg = line.shape[0] - 1
    cum = np.empty(n_seg + 1)
    seg_len = np.empty(n_seg)
    cum[0] = 0.0
    for s in range(n_seg):
        dx, dy = line[s + 1, 0] - line[s, 0], line[s + 1, 1] - line[s, 1]
        seg_len[s] = np.sqrt(dx * dx + dy * dy)
        cum[s + 1] = cum[s] + seg_len[s]
    for j in range(points.shape[0]):
        best, best_t, best_s = np.inf, 0.0, 0
        for s in range(n_seg):
            t, d2 = _closest(line, s, s + 1, points[j, 0], points[j, 1])
            if d2 < best:
                best, best_t, best_s = d2, t, s
        along[j] = cum[best_s] + best_t * seg_len[best_s]
        dist2[j] = best


@numba.njit(cache=True, nogil=True)
def polyline_within(line, points, distance, chunk, out):  # pragma: no cover
    """Is each point (M, 2) within ``distance`` of ``line`` (S, 2)? Segments are grouped in chunks
    of ``chunk`` (the last padded with 0-length segments at the end vertex); a point is tested
    only against the chunks whose bounding box, grown by ``distance``, holds it. Writes ``out``
    (M,) bool."""
    n_seg = line.shape[0] - 1
    n_chunks = (n_seg + chunk - 1) // chunk
    lo = np.empty((n_chunks, 2))
    hi = np.empty((n_chunks, 2))
    for c in range(n_chunks):
        for d in range(2):
            v0, v1 = np.inf, -np.inf
            for i in range(c * chunk, min(c * chunk + chunk, n_seg) + 1):
                v0, v1 = min(v0, line[i, d]), max(v1, line[i, d])
            lo[c, d], hi[c, d] = v0 - distance, v1 + distance
    bound = distance * distance
    for j in range(points.shape[0]):
        px, py = points[j, 0], points[j, 1]
        near = False
        for c in range(n_chunks):
            if not (px >= lo[c, 0] and px <= hi[c, 0] and py >= lo[c, 1] and py <= hi[c, 1]):
                continue
            for s in range(c * chunk, c * chunk + chunk):
                if _closest(line, min(s, n_seg), min(s + 1, n_seg), px, py)[1] <= bound:
                    near = True
                    break
            if near:
                break
        out[j] = near

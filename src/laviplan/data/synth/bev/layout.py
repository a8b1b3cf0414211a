"""The maps of synth-bev: a straight or curved road (1-3 lanes in the ego direction, 0-2
oncoming, an optional parking strip) and a 4-way intersection (the route's command, the crossing
box, its stop line and connector lane), each as a :class:`_Layout` of drivable area, lanes (the
scene's ``lanes`` with NAVSIM v2's ``on_route`` and ``kind``) and the paths the agents and the
ego drive. :meth:`_Layout.moved` re-expresses a map in a later frame of the drive.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from laviplan.data.synth.bev.paths import DS, LANE_W, Path2D, _into, _road_reference


@dataclass
class _Layout:
    kind: str
    drivable: list[np.ndarray]
    lanes: list[dict[str, Any]]
    ego_path: Path2D  # the ego lane (or the route through the intersection)
    lane_paths: dict[str, Path2D] = field(default_factory=dict)  # same-direction lanes by offset key
    oncoming: list[Path2D] = field(default_factory=list)
    parking: Path2D | None = None
    cross: list[Path2D] = field(default_factory=list)  # cross-road lanes (intersection)
    stop_s: float | None = None  # stop line arc on ego_path
    box_s: float | None = None  # intersection entry arc on ego_path
    command: str = "straight"
    n_same: int = 1
    ego_lane: int = 0
    curve: float = 0.0
    x0: float = 0.0  # intersection centre distance (along x)
    intersections: list[np.ndarray] = field(default_factory=list)  # INTERSECTION polygons (the box)
    center: np.ndarray | None = None  # the intersection's centre point
    stop_lines: list[np.ndarray] = field(default_factory=list)  # at the box entry, across the ego-direction lanes

    def moved(self, pose) -> _Layout:
        """The same map in the frame of ``pose`` (x, y, heading in this frame): a later frame of the
        drive. Arcs along the paths (stop line, box entry) stay as they are."""
        def ring(pts):
            return np.round(_into(pose, pts), 3).tolist()

        paths = {k: p.moved(pose) for k, p in self.lane_paths.items()}
        ego = next((paths[k] for k, p in self.lane_paths.items() if p is self.ego_path), None)
        center = None if self.center is None else _into(pose, self.center)
        return dataclasses.replace(
            self, drivable=[_into(pose, a) for a in self.drivable],
            lanes=[lane | {"polygon": ring(lane["polygon"]), "centerline": ring(lane["centerline"])} for lane in self.lanes],
            ego_path=ego or self.ego_path.moved(pose), lane_paths=paths,
            oncoming=[p.moved(pose) for p in self.oncoming], cross=[p.moved(pose) for p in self.cross],
            parking=None if self.parking is None else self.parking.moved(pose),
            intersections=[_into(pose, a) for a in self.intersections],
            stop_lines=[_into(pose, a) for a in self.stop_lines],
            center=center, x0=0.0 if center is None else float(center[0]))


def _lane_dict(lid: str, path: Path2D, lo: float, hi: float, on_route: bool, kind: str = "lane") -> dict[str, Any]:
    """A lane of the scene: its polygon, its centerline and NAVSIM v2's ``on_route`` and ``kind``."""
    keep = (path.cum >= lo) & (path.cum <= hi)
    band = Path2D(path.pts[keep])
    band.h = path.h[keep]
    step = max(1, len(band.pts) // 40)
    idx = np.unique(np.append(np.arange(0, len(band.pts), step), len(band.pts) - 1))
    return {
        "id": lid,
        "polygon": np.round(_decimate_ring(band), 3).tolist(),
        "centerline": np.round(band.pts[idx], 3).tolist(),
        "on_route": on_route,
        "kind": kind,
    }


def _decimate_ring(band: Path2D) -> np.ndarray:
    step = max(1, len(band.pts) // 40)
    idx = np.unique(np.append(np.arange(0, len(band.pts), step), len(band.pts) - 1))
    sub = Path2D(band.pts[idx])
    sub.h = band.h[idx]
    return sub.polygon(LANE_W / 2, -LANE_W / 2)


def _road_layout(rng: np.random.Generator, kind: str) -> _Layout:
    n_same = int(rng.choice([1, 2, 2, 3]))
    n_opp = int(rng.choice([0, 1, 1, 2]))
    e = int(rng.integers(n_same))
    curvature = 0.0
    d0 = 0.0
    if kind == "curve":
        curvature = float(rng.choice([-1, 1]) / rng.uniform(30, 120))
        d0 = float(rng.uniform(0, 25))
    ref = _road_reference(d0, curvature)
    parking = n_same == 1 or rng.random() < 0.35
    right = -LANE_W * e - LANE_W / 2 - (2.5 if parking else 0.0)
    left = LANE_W * (n_same + n_opp - 1 - e) + LANE_W / 2
    drivable = [ref.polygon(left, right)[::2]]
    lanes, lane_paths, oncoming = [], {}, []
    for j in range(n_same):
        p = Path2D(ref.offset(LANE_W * (j - e)))
        p.h = ref.h
        lane_paths[j - e] = p
        lanes.append(_lane_dict(f"lane_{j}", p, 0, p.length, on_route=True))
    for i in range(n_opp):
        p = Path2D(ref.offset(LANE_W * (n_same - e + i))[::-1])
        oncoming.append(p)
        lanes.append(_lane_dict(f"oncoming_{i}", p, 0, p.length, on_route=False))
    park = None
    if parking:
        park = Path2D(ref.offset(-LANE_W * e - LANE_W / 2 - 1.25))
        park.h = ref.h
    ego = lane_paths[0]
    return _Layout(kind, drivable, lanes, ego, lane_paths, oncoming, park, n_same=n_same, ego_lane=e,
                   curve=curvature)


def _box(x0, x1, y0, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _straight_path(p0, p1) -> Path2D:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = max(2, int(np.hypot(*(p1 - p0)) / DS) + 1)
    return Path2D(np.linspace(p0, p1, n))


def _arc(center, radius, a0, a1) -> np.ndarray:
    n = max(3, int(abs(a1 - a0) * radius / DS) + 1)
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], 1)


def _intersection_layout(rng: np.random.Generator, stop: bool = False, turn: bool = False) -> _Layout:
    import shapely

    n_same = int(rng.choice([1, 1, 2]))
    n_cross = int(rng.choice([1, 1, 2]))
    a_ego, a_cross, c = LANE_W * n_same, LANE_W * n_cross, 9.0
    command = str(rng.choice(["left", "right"] if turn else ["left", "straight", "right"]))
    e = n_same - 1 if command == "left" else 0 if command == "right" else int(rng.integers(n_same))
    yc = LANE_W * (n_same - 1 - e) + LANE_W / 2  # road centre line
    x0 = float(rng.uniform(8, 25) if stop else rng.uniform(0, 5) if turn else rng.uniform(1, 16)) + a_cross
    back, far = -40.0, 70.0
    xe = x0 - a_cross  # box entry
    # Drivable area: both roads, plus the four corner fillets.
    geoms = [shapely.box(back, yc - a_ego, x0 + a_cross + far, yc + a_ego),
             shapely.box(x0 - a_cross, yc - a_ego - far, x0 + a_cross, yc + a_ego + far)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = x0 + sx * (a_cross + c), yc + sy * (a_ego + c)
            sq = shapely.box(min(cx, cx - sx * c), min(cy, cy - sy * c), max(cx, cx - sx * c), max(cy, cy - sy * c))
            geoms.append(sq.difference(shapely.Point(cx, cy).buffer(c, quad_segs=8)))
    area = shapely.set_precision(shapely.union_all(geoms).simplify(0.01), 0.001)
    if area.geom_type != "Polygon":
        area = max(area.geoms, key=lambda g: g.area)
    drivable = [np.asarray(area.exterior.coords)[:-1]]
    # Lanes outside the box (ego direction, oncoming, both cross directions).
    lanes, lane_paths, oncoming, cross = [], {}, [], []
    for j in range(n_same):
        y = LANE_W * (j - e)
        lane_paths[j - e] = _straight_path((back, y), (xe, y))
        lanes.append(_lane_dict(f"in_{j}", lane_paths[j - e], 0, 1e9, on_route=True))
        lanes.append(_lane_dict(f"out_{j}", _straight_path((x0 + a_cross, y), (x0 + a_cross + far, y)), 0, 1e9,
                                on_route=command == "straight"))
        yo = yc + LANE_W / 2 + LANE_W * j
        p = _straight_path((x0 + a_cross + far, yo), (x0 + a_cross, yo))
        oncoming.append(_straight_path((x0 + a_cross + far, yo), (back, yo)))
        lanes.append(_lane_dict(f"oncoming_{j}", p, 0, 1e9, on_route=False))
        lanes.append(_lane_dict(f"oncoming_out_{j}", _straight_path((xe, yo), (back, yo)), 0, 1e9, on_route=False))
    for j in range(n_cross):
        xu = x0 + LANE_W / 2 + LANE_W * j  # heading +y
        xd = x0 - LANE_W / 2 - LANE_W * j  # heading -y
        lo, hi = yc - a_ego, yc + a_ego
        # The route leaves by the exit lanes of its command: north (+y) for left, south for right.
        for name, p, exit_of in ((f"north_in_{j}", _straight_path((xu, lo - far), (xu, lo)), None),
                                 (f"north_out_{j}", _straight_path((xu, hi), (xu, hi + far)), "left"),
                                 (f"south_in_{j}", _straight_path((xd, hi + far), (xd, hi)), None),
                                 (f"south_out_{j}", _straight_path((xd, lo), (xd, lo - far)), "right")):
            lanes.append(_lane_dict(name, p, 0, 1e9, on_route=command == exit_of))
        cross.append(_straight_path((xu, lo - far), (xu, hi + far)))
        cross.append(_straight_path((xd, hi + far), (xd, lo - far)))
    # The route through the box, and its connector lane.
    y0 = 0.0
    if command == "straight":
        pts = np.array([[back, y0], [x0 + a_cross + far, y0]])
        ego = _straight_path(*pts)
        conn = _straight_path((xe, y0), (x0 + a_cross, y0))
    elif command == "left":
        c_l = 4.0  # the arc starts a little before the box, for a wider radius
        r = a_cross + LANE_W / 2 + c_l  # into the nearest +y lane
        arc = _arc((xe - c_l, y0 + r), r, -np.pi / 2, 0.0)
        pts = np.vstack([_straight_path((back, y0), (xe - c_l, y0)).pts[:-1], arc,
                         _straight_path(arc[-1], (arc[-1][0], yc + a_ego + far)).pts[1:]])
        ego = Path2D(pts)
        arc_end = (xe - c_l - back) + r * np.pi / 2
    else:
        r = c + LANE_W / 2
        xs = xe - c
        arc = _arc((xs, y0 - r), r, np.pi / 2, 0.0)
        pts = np.vstack([_straight_path((back, y0), (xs, y0)).pts[:-1], arc,
                         _straight_path(arc[-1], (arc[-1][0], yc - a_ego - far)).pts[1:]])
        ego = Path2D(pts)
        arc_end = (xs - back) + r * np.pi / 2
    stop_s = xe - back - 1.0  # the stop line, 1 m before the box along the route
    if command != "straight":
        # A turn's connector runs along the route from the stop line to the end of the arc: a car
        # stopped at the line touches no connector (its red light is then the light it waits at).
        conn = Path2D(ego.pts[(ego.cum >= stop_s) & (ego.cum <= arc_end)])
    lanes.append(_lane_dict("connector", conn, 0, 1e9, on_route=True, kind="lane_connector"))
    lay = _Layout("intersection", drivable, lanes, ego, lane_paths, oncoming, None, cross, command=command,
                  n_same=n_same, ego_lane=e, x0=x0,
                  intersections=[_box(x0 - a_cross, x0 + a_cross, yc - a_ego, yc + a_ego)],
                  center=np.array([x0, yc]))
    lay.box_s = xe - back  # the route starts at x = back
    lay.stop_s = stop_s
    # The stop line at the box entry, across the ego-direction lanes (the approach is along x).
    x = float(ego.at(lay.stop_s)[0])
    lay.stop_lines = [_box(x - 1.0, x, -LANE_W * e - LANE_W / 2, LANE_W * (n_same - 1 - e) + LANE_W / 2)]
    return lay

"""Convert NAVSIM v1.1 metric caches (and, optionally, devkit scenes) into our BEV scene schema.

:func:`convert_metric_cache` reads a loaded ``MetricCache`` object by attribute access only, so
it needs no import of the devkit; reading a cache folder (:func:`convert_cache_dir`) needs the
``navsim`` devkit (and ``nuplan-devkit``) importable, and building a metric cache needs NAVSIM's
``run_metric_caching.py`` and the nuPlan maps. ``data_cards/navsim.md`` says how to install them
and run the conversion.

What is taken from a metric cache (one per scene token), as NAVSIM v1.1 defines its fields:

- ``ego_state`` (nuPlan ``EgoState``): the t=0 rear-axle pose (the frame of the scene), the
  rear-axle velocity and acceleration, and the tire steering angle;
- ``observation`` (``PDMObservation``): ``observation[t]`` is the occupancy map (``PDMOccupancyMap``)
  of step t at 0.1 s, whose ``tokens`` name box polygons looked up by token (``occupancy[token]``);
  each polygon is an oriented box with corners front-left, rear-left, rear-right, front-right, so
  every step gives the agent's centre and heading. ``unique_objects[token]`` (the tracked object
  as it first appears) gives the type and the box length and width. Steps 0 .. 40 become the 41
  poses; a token missing at a step holds its nearest known pose there. Types: vehicle,
  pedestrian and bicycle keep their type, everything else is ``static``;
- ``drivable_area_map`` (``PDMDrivableMap``): its ``tokens`` and ``map_types`` name polygons
  looked up by token. LANE and LANE_CONNECTOR polygons become ``lanes`` (a lane's centerline is the
  long axis of its minimum rotated rectangle); ROADBLOCK, DRIVABLE_AREA and CARPARK_AREA polygons
  become ``drivable_area``; INTERSECTION polygons become ``intersections`` and are added to
  ``drivable_area`` too (NAVSIM's drivable-area test uses ROADBLOCK, INTERSECTION, DRIVABLE_AREA and
  CARPARK_AREA). Polygons are taken by their exterior ring (holes are filled);
- ``centerline`` (``PDMPath``): its ``discrete_path`` -> ``route``;
- ``trajectory`` (the PDM-Closed ``InterpolatedTrajectory``): its rear-axle poses at 0.5 .. 4 s ->
  ``reference`` (NAVSIM's EP normalises by it);
- the expert: the human future from a devkit ``Scene`` when one is given
  (``scene.get_future_trajectory(8)``), else the PDM-Closed trajectory.

The driving command comes from the devkit scene's ego status when given, else ``unknown``.

NAVSIM v2 fields (for EPDMS), filled where the cache has them:

- ``lanes[].on_route``: the lane's token is in ``route_lane_ids``; ``lanes[].kind``: LANE ->
  ``lane``, LANE_CONNECTOR -> ``lane_connector``;
- ``traffic_lights``: the observation's red-light pseudo-objects (tokens ``red_light_<lane
  connector id>``, only on-route connectors), read at steps 0, 5, .., 40 (t = 0, 0.5, .., 4 s);
- ``log_name``, ``timestamp_us`` (``timepoint``), ``scene_type`` (``SceneFrameType`` name);
- ``history.ego``: ``past_human_trajectory`` at -1.5, -1.0, -0.5 s before its end (t = 0): the
  rear-axle pose in the scene frame and the rear-axle velocity and acceleration (the ego's own
  frame at that time, as nuPlan's dynamic car state);
- the expert: ``human_trajectory.poses`` when no devkit scene is given;
- ``prev_token``: :func:`link_frames` links each frame to the previous one of its log (original
  frames, sorted by time, at most 0.55 s apart), as NAVSIM's one-stage run pairs frames.

With a devkit ``Scene`` the past is filled too (:func:`scene_history`, the schema's ``history``):
its history frames (``scene_metadata.num_history_frames``, NAVSIM's 4 at 2 Hz: t = -1.5 .. 0 s)
give the ego rows (``ego_status.ego_pose`` in the map frame, moved into the scene's frame;
``ego_velocity`` and ``ego_acceleration`` as the log measured them, in the ego's frame of that
time) and the agent rows (``annotations.boxes`` x, y and heading, in the ego frame of their frame
as NAVSIM's feature builders read them, by ``annotations.track_tokens``, the ids of the cache's
tracked objects). Without a devkit scene, a v2 cache's ``past_human_trajectory`` gives the ego rows (above); a
v1.1 metric cache alone holds no past: ``history`` is then left out.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from laviplan.metrics.geometry import wrap_angle

__all__ = [
    "navsim_available",
    "to_local",
    "polygon_pose",
    "box_pose",
    "agent_tracks",
    "convert_metric_cache",
    "convert_cache_dir",
    "link_frames",
    "scene_history",
]

_COMMANDS = ("left", "straight", "right", "unknown")
_TYPES = {"vehicle": "vehicle", "pedestrian": "pedestrian", "bicycle": "bicycle"}
_LANE_LAYERS = ("LANE", "LANE_CONNECTOR")
_DRIVABLE_LAYERS = ("ROADBLOCK", "DRIVABLE_AREA", "CARPARK_AREA")
_INTERSECTION_LAYER = "INTERSECTION"
_RED_LIGHT = "red_light"  # PDMObservation's token prefix of red-light pseudo-objects
_N_STEPS = 41
_LIGHT_STEPS = range(0, _N_STEPS, 5)  # t = 0, 0.5, .., 4 s
_HISTORY_S = (-1.5, -1.0, -0.5)
_MAX_GAP_S = 0.55


def navsim_available() -> bool:
    """True when the NAVSIM devkit can be imported."""
    try:
        import navsim  # noqa: F401
    except ImportError:
        return False
    return True


def _require_navsim() -> None:
    if not navsim_available():
        raise ImportError(
            "the NAVSIM adapter needs the navsim devkit: pip install "
            "'git+https://github.com/autonomousvision/navsim.git@v1.1' (see data_cards/navsim.md)"
        )


def to_local(poses, origin) -> np.ndarray:
    """Global poses (..., 3) or points (..., 2) -> the frame of ``origin`` = (x, y, heading).

    >>> to_local([[11.0, 2.0, np.pi / 2]], (10.0, 2.0, np.pi / 2)).round(6).tolist()
    [[0.0, -1.0, 0.0]]
    """
    p = np.asarray(poses, dtype=np.float64)
    ox, oy, oh = (float(v) for v in origin)
    c, s = np.cos(oh), np.sin(oh)
    dx, dy = p[..., 0] - ox, p[..., 1] - oy
    out = [c * dx + s * dy, -s * dx + c * dy]
    if p.shape[-1] >= 3:
        out.append(wrap_angle(p[..., 2] - oh))
    return np.stack(out, axis=-1)


def polygon_pose(coords) -> tuple[float, float, float, float, float]:
    """Centre, heading (of the long side, ambiguous by pi), length and width of a polygon's
    minimum rotated rectangle."""
    import shapely

    rect = shapely.Polygon(coords).minimum_rotated_rectangle
    pts = np.asarray(rect.exterior.coords)[:4]
    e1, e2 = pts[1] - pts[0], pts[2] - pts[1]
    long_, short = (e1, e2) if np.hypot(*e1) >= np.hypot(*e2) else (e2, e1)
    c = pts.mean(0)
    return float(c[0]), float(c[1]), float(np.arctan2(long_[1], long_[0])), float(np.hypot(*long_)), float(np.hypot(*short))


def box_pose(coords) -> tuple[float, float, float]:
    """Centre and heading of a nuPlan box polygon, whose ring is front-left, rear-left, rear-right,
    front-right (``OrientedBox.geometry``).

    >>> box_pose([[2, 1], [-2, 1], [-2, -1], [2, -1], [2, 1]])   # heading 0, centre at the origin
    (0.0, 0.0, 0.0)
    >>> round(box_pose([[-1, 2], [-1, -2], [1, -2], [1, 2]])[2], 6)   # nose towards +y
    1.570796
    """
    pts = np.asarray(coords, dtype=np.float64)[:4]
    front, rear = (pts[0] + pts[3]) / 2, (pts[1] + pts[2]) / 2
    c = pts.mean(0)
    return float(c[0]), float(c[1]), float(np.arctan2(front[1] - rear[1], front[0] - rear[0]))


def agent_tracks(steps: list[dict[str, np.ndarray]], n: int = _N_STEPS) -> dict[str, np.ndarray]:
    """Per-token (n, 3) pose tracks from per-step ``{token: (x, y, heading)}`` dicts.

    A token missing at some steps holds its nearest known pose there.

    >>> agent_tracks([{"a": np.array([0.0, 0, 0])}, {}, {"a": np.array([2.0, 0, 1.0])}], n=3)["a"].tolist()
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 1.0]]
    """
    tokens = sorted({t for st in steps[:n] for t in st})
    tracks = {}
    for tok in tokens:
        known = np.array([i for i in range(min(n, len(steps))) if tok in steps[i]])
        arr = np.empty((n, 3))
        for i in range(n):
            arr[i] = steps[int(known[np.argmin(np.abs(known - i))])][tok]
        tracks[tok] = arr
    return tracks


def _xyh(state) -> tuple[float, float, float]:
    return float(state.x), float(state.y), float(state.heading)


def _layer_name(layer) -> str:
    return str(getattr(layer, "name", layer)).upper()


def _rings(geom, origin) -> list[np.ndarray]:
    """Exterior rings (local frame, closing point dropped) of a polygon or multipolygon."""
    import shapely

    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    out = []
    for g in getattr(geom, "geoms", [geom]):
        if g.geom_type != "Polygon" or g.area <= 1e-9:
            continue
        ring = to_local(np.asarray(g.exterior.coords)[:-1, :2], origin)
        if len(ring) >= 3 and shapely.Polygon(ring).is_valid:
            out.append(ring)
    return out


def _lane_centerline(ring: np.ndarray) -> list[list[float]]:
    import shapely

    rect = np.asarray(shapely.Polygon(ring).minimum_rotated_rectangle.exterior.coords)[:4]
    e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
    if np.hypot(*e1) >= np.hypot(*e2):
        line = [(rect[0] + rect[3]) / 2, (rect[1] + rect[2]) / 2]
    else:
        line = [(rect[0] + rect[1]) / 2, (rect[2] + rect[3]) / 2]
    return np.asarray(line).tolist()


def _agents(obs, origin) -> list[dict[str, Any]]:
    steps: list[dict[str, np.ndarray]] = []
    sizes: dict[str, tuple[float, float]] = {}
    kinds: dict[str, str] = {}
    for t in range(_N_STEPS):
        occupancy = obs[t]
        step = {}
        for tok in occupancy.tokens:
            if _RED_LIGHT in tok:
                continue
            coords = np.asarray(occupancy[tok].exterior.coords)
            obj = obs.unique_objects.get(tok)
            if len(coords) == 5:  # an oriented box: front-left, rear-left, rear-right, front-right
                x, y, h = box_pose(coords)
                length, width = float(np.hypot(*(coords[0] - coords[1]))), float(np.hypot(*(coords[0] - coords[3])))
            else:
                x, y, h, length, width = polygon_pose(coords)
            if obj is not None:
                length, width = float(obj.box.length), float(obj.box.width)
            step[tok] = to_local([x, y, h], origin)
            sizes.setdefault(tok, (length, width))
            kind = getattr(getattr(obj, "tracked_object_type", None), "fullname", "static")
            kinds.setdefault(tok, _TYPES.get(str(kind).lower(), "static"))
        steps.append(step)
    return [
        {"id": tok, "type": kinds[tok], "length": sizes[tok][0], "width": sizes[tok][1], "poses": track.tolist()}
        for tok, track in agent_tracks(steps).items()
    ]


def _map_polygons(dmap, origin, route_ids=()) -> tuple[list, list, list]:
    drivable, lanes, intersections = [], [], []
    seen: dict[str, int] = {}
    for tok, layer in zip(dmap.tokens, dmap.map_types):
        name = _layer_name(layer)
        if name not in _LANE_LAYERS + _DRIVABLE_LAYERS + (_INTERSECTION_LAYER,):
            continue
        for ring in _rings(dmap[tok], origin):
            if name in _LANE_LAYERS:
                lane_id = str(tok) if str(tok) not in seen else f"{tok}#{seen[str(tok)]}"
                seen[str(tok)] = seen.get(str(tok), 0) + 1
                lanes.append({"id": lane_id, "polygon": ring.tolist(), "centerline": _lane_centerline(ring),
                              "on_route": str(tok) in route_ids,
                              "kind": "lane" if name == "LANE" else "lane_connector"})
            elif name == _INTERSECTION_LAYER:
                intersections.append(ring.tolist())
                drivable.append(ring.tolist())
            else:
                drivable.append(ring.tolist())
    return drivable, lanes, intersections


def scene_history(devkit_scene: Any, origin) -> dict[str, Any]:
    """The schema's ``history`` from a devkit ``Scene``'s history frames, in the frame of ``origin``
    (the t=0 rear-axle pose in the map frame): ego rows ``[t, x, y, heading, vx, vy, ax, ay]`` and
    agent rows ``[t, x, y, heading]`` by track token, t = (frame - present frame) * 0.5 s."""
    n = int(devkit_scene.scene_metadata.num_history_frames)
    ego_rows, agents = [], {}
    for i, frame in enumerate(devkit_scene.frames[:n]):
        t = (i - (n - 1)) * 0.5
        status = frame.ego_status
        pose = np.asarray(status.ego_pose, dtype=np.float64)
        x, y, h = to_local(pose[None], origin)[0]
        vel, acc = np.asarray(status.ego_velocity, float), np.asarray(status.ego_acceleration, float)
        ego_rows.append([t, x, y, h, vel[0], vel[1], acc[0], acc[1]])
        boxes = np.asarray(frame.annotations.boxes, dtype=np.float64).reshape(-1, 7)
        c, s_ = np.cos(pose[2]), np.sin(pose[2])
        world = np.stack([pose[0] + c * boxes[:, 0] - s_ * boxes[:, 1], pose[1] + s_ * boxes[:, 0] + c * boxes[:, 1],
                          pose[2] + boxes[:, 6]], 1)  # BoundingBoxIndex: x, y, z, length, width, height, heading
        for tok, row in zip(frame.annotations.track_tokens, to_local(world, origin)):
            agents.setdefault(str(tok), []).append([t, *row.tolist()])
    return {"ego": ego_rows, "agents": agents}


def convert_metric_cache(cache, token: str, devkit_scene: Any = None) -> dict[str, Any]:
    """One NAVSIM v1.1 ``MetricCache`` (and optional devkit ``Scene``) -> a scene dict of our schema."""
    ego = cache.ego_state
    origin = _xyh(ego.rear_axle)
    vel = ego.dynamic_car_state.rear_axle_velocity_2d
    acc = ego.dynamic_car_state.rear_axle_acceleration_2d
    route_ids = {str(t) for t in getattr(cache, "route_lane_ids", None) or []}
    drivable, lanes, intersections = _map_polygons(cache.drivable_area_map, origin, route_ids)
    route = to_local(np.array([_xyh(s)[:2] for s in cache.centerline.discrete_path]), origin)
    t0 = cache.trajectory.start_time  # a nuPlan TimePoint
    reference = np.asarray([
        to_local(_xyh(cache.trajectory.get_state_at_time(type(t0)(int(t0.time_us + 500_000 * k))).rear_axle), origin)
        for k in range(1, 9)
    ])
    command = "unknown"
    if devkit_scene is not None:
        expert = np.asarray(devkit_scene.get_future_trajectory(num_trajectory_frames=8).poses, dtype=np.float64)
        status = devkit_scene.frames[devkit_scene.scene_metadata.num_history_frames - 1].ego_status
        onehot = np.asarray(status.driving_command)
        if onehot.size == 4 and onehot.max() > 0:
            command = _COMMANDS[int(np.argmax(onehot))]
    elif getattr(cache, "human_trajectory", None) is not None:
        expert = np.asarray(cache.human_trajectory.poses, dtype=np.float64)[:8]
    else:
        expert = reference
    scene = {
        "token": token,
        "dt": 0.1,
        "horizon": 4.0,
        "ego": {"velocity": [float(vel.x), float(vel.y)], "acceleration": [float(acc.x), float(acc.y)],
                "steering_angle": float(getattr(ego, "tire_steering_angle", 0.0))},
        "command": command,
        "drivable_area": drivable,
        "lanes": lanes,
        "route": route.tolist(),
        "intersections": intersections,
        "agents": _agents(cache.observation, origin),
        "expert": expert.tolist(),
        "reference": reference.tolist(),
    }
    scene.update(_v2_fields(cache, origin, lanes))
    if devkit_scene is not None:  # the log's own history frames: ego and agents
        scene["history"] = scene_history(devkit_scene, origin)
    return scene


def _v2_fields(cache, origin, lanes: list[dict]) -> dict[str, Any]:
    """The NAVSIM v2 fields a metric cache carries (see the module docstring); absent ones are left out."""
    out: dict[str, Any] = {}
    lane_ids = {lane["id"] for lane in lanes}
    red: dict[str, list[bool]] = {}
    for i, step in enumerate(_LIGHT_STEPS):
        for tok in cache.observation[step].tokens:
            if str(tok).startswith(_RED_LIGHT + "_"):
                lane = str(tok)[len(_RED_LIGHT) + 1:]
                if lane in lane_ids:
                    red.setdefault(lane, [False] * len(_LIGHT_STEPS))[i] = True
    if red:
        out["traffic_lights"] = [{"lane_id": lane, "red": flags} for lane, flags in sorted(red.items())]
    if getattr(cache, "log_name", None) is not None:
        out["log_name"] = str(cache.log_name)
    if getattr(cache, "timepoint", None) is not None:
        out["timestamp_us"] = int(cache.timepoint.time_us)
    if getattr(cache, "scene_type", None) is not None:
        out["scene_type"] = str(getattr(cache.scene_type, "name", cache.scene_type)).lower()
    past = getattr(cache, "past_human_trajectory", None)
    if past is not None:
        end = past.end_time
        rows = []
        for dt in _HISTORY_S:
            state = past.get_state_at_time(type(end)(int(end.time_us + dt * 1e6)))
            x, y, h = to_local(_xyh(state.rear_axle), origin)
            vel = state.dynamic_car_state.rear_axle_velocity_2d
            acc = state.dynamic_car_state.rear_axle_acceleration_2d
            rows.append([dt, float(x), float(y), float(h), float(vel.x), float(vel.y), float(acc.x), float(acc.y)])
        out["history"] = {"ego": rows, "agents": {}}
    return out


def link_frames(scenes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Set ``prev_token`` on scene dicts: within each ``log_name``, original frames sorted by
    ``timestamp_us`` are linked to the one before when at most 0.55 s apart (NAVSIM's one-stage
    pairing for the two-frame extended comfort). Scenes without both fields are left as they are.

    >>> s = [{"token": t, "log_name": "l", "timestamp_us": us} for t, us in (("b", 500_000), ("a", 0), ("c", 1_100_000))]
    >>> [x.get("prev_token") for x in link_frames(s)]
    ['a', None, None]
    """
    by_log: dict[str, list[dict[str, Any]]] = {}
    for s in scenes:
        if s.get("log_name") is not None and s.get("timestamp_us") is not None and s.get("scene_type") != "synthetic":
            by_log.setdefault(s["log_name"], []).append(s)
    for frames in by_log.values():
        frames.sort(key=lambda f: f["timestamp_us"])
        for prev, cur in zip(frames, frames[1:]):
            if 0 < (cur["timestamp_us"] - prev["timestamp_us"]) / 1e6 <= _MAX_GAP_S:
                cur["prev_token"] = prev["token"]
    return scenes


def convert_cache_dir(cache_dir: str | os.PathLike, out: str | os.PathLike, tokens: Iterable[str] | None = None,
                      scene_loader: Any = None) -> Path:
    """Convert every (or the listed) token of a NAVSIM metric cache folder into ``out`` (JSONL)."""
    _require_navsim()
    from navsim.common.dataloader import MetricCacheLoader

    from laviplan.data.scenes import write_scenes

    loader = MetricCacheLoader(Path(cache_dir))
    chosen = list(tokens) if tokens is not None else list(loader.tokens)
    scenes = []
    for tok in chosen:
        devkit_scene = scene_loader.get_scene_from_token(tok) if scene_loader is not None else None
        scenes.append(convert_metric_cache(loader.get_from_token(tok), tok, devkit_scene))
    return write_scenes(out, link_frames(scenes))

"""Convert NAVSIM v1.1 metric caches (and, optionally, devkit scenes) into our BEV scene schema.

This is an optional extra: it needs the ``navsim`` devkit (and ``nuplan-devkit``) importable, and
a metric cache built with NAVSIM's ``run_metric_caching.py`` (that step needs the nuPlan maps).
``data_cards/navsim.md`` says how to install them and run the conversion. Without the devkit,
:func:`convert_metric_cache` raises a clear error; the geometric helpers here are pure numpy.

What is taken from a metric cache (``MetricCache``; one per scene token):

- ``ego_state``: the t=0 rear-axle pose (the frame of the scene), velocity and acceleration;
- ``observation``: the PDM observation (occupancy maps at 0.1 s): every tracked object's box
  polygon per step -> an agent with 41 centre poses (steps where it is missing hold the nearest
  known pose); traffic-light pseudo-objects are dropped (we have no traffic lights);
- ``drivable_area_map``: its polygons (lanes, lane connectors, car parks) -> ``drivable_area``
  and ``lanes`` (a lane's centerline is the long axis of its minimum rotated rectangle);
- ``centerline``: the route centerline -> ``route``;
- ``trajectory``: the PDM-Closed trajectory -> ``reference`` (as in NAVSIM's EP);
- the expert: the human future from a devkit ``Scene`` when one is given
  (``scene.get_future_trajectory(8)``), else the PDM-Closed trajectory.

The driving command comes from the devkit scene's ego status when given, else ``unknown``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from laviplan.metrics.geometry import wrap_angle

__all__ = ["navsim_available", "to_local", "polygon_pose", "agent_tracks", "convert_metric_cache", "convert_cache_dir"]

_COMMANDS = ("left", "straight", "right", "unknown")
_TYPES = {"vehicle": "vehicle", "pedestrian": "pedestrian", "bicycle": "bicycle"}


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
    """Centre, heading (of the long side), length and width of a box polygon's exterior."""
    import shapely

    rect = shapely.Polygon(coords).minimum_rotated_rectangle
    pts = np.asarray(rect.exterior.coords)[:4]
    e1, e2 = pts[1] - pts[0], pts[2] - pts[1]
    long_, short = (e1, e2) if np.hypot(*e1) >= np.hypot(*e2) else (e2, e1)
    c = pts.mean(0)
    return float(c[0]), float(c[1]), float(np.arctan2(long_[1], long_[0])), float(np.hypot(*long_)), float(np.hypot(*short))


def agent_tracks(steps: list[dict[str, np.ndarray]], n: int = 41) -> dict[str, np.ndarray]:
    """Per-token (n, 3) pose tracks from per-step ``{token: (x, y, heading)}`` dicts.

    A token missing at some steps holds its nearest known pose there; headings are kept continuous
    (a box heading is ambiguous by pi, so each step picks the branch closest to the previous one).

    >>> agent_tracks([{"a": np.array([0.0, 0, 0])}, {}, {"a": np.array([2.0, 0, np.pi])}], n=3)["a"][:, 0].tolist()
    [0.0, 0.0, 2.0]
    """
    tokens = sorted({t for st in steps[:n] for t in st})
    tracks = {}
    for tok in tokens:
        known = [i for i in range(min(n, len(steps))) if tok in steps[i]]
        arr = np.empty((n, 3))
        for i in range(n):
            j = min(known, key=lambda k: abs(k - i))
            arr[i] = steps[j][tok]
        h = arr[:, 2].copy()
        for i in range(1, n):
            d = wrap_angle(h[i] - h[i - 1])
            if abs(d) > np.pi / 2:
                h[i] = h[i] - np.pi * np.sign(d)
        arr[:, 2] = wrap_angle(h)
        tracks[tok] = arr
    return tracks


def _xy(state) -> tuple[float, float, float]:
    return float(state.x), float(state.y), float(state.heading)


def convert_metric_cache(cache, token: str, devkit_scene: Any = None) -> dict[str, Any]:
    """One NAVSIM ``MetricCache`` (and optional devkit ``Scene``) -> a scene dict of our schema."""
    _require_navsim()
    import shapely

    ego = cache.ego_state
    origin = _xy(ego.rear_axle)
    vel = ego.dynamic_car_state.rear_axle_velocity_2d
    acc = ego.dynamic_car_state.rear_axle_acceleration_2d
    obs = cache.observation
    steps, sizes, kinds = [], {}, {}
    for t in range(41):
        occ = obs[t]
        step = {}
        for i, tok in enumerate(occ.tokens):
            if "red_light" in tok:
                continue
            x, y, h, length, width = polygon_pose(np.asarray(occ[i].exterior.coords))
            obj = obs.unique_objects.get(tok)
            if obj is not None:  # the box heading is unambiguous
                h = float(obj.box.center.heading)
                length, width = float(obj.box.length), float(obj.box.width)
            step[tok] = to_local([x, y, h], origin)
            sizes[tok] = (length, width)
            name = str(getattr(getattr(obj, "tracked_object_type", None), "fullname", "static")).lower()
            kinds[tok] = _TYPES.get(name, "static")
        steps.append(step)
    agents = [
        {"id": tok, "type": kinds[tok], "length": sizes[tok][0], "width": sizes[tok][1], "poses": track.tolist()}
        for tok, track in agent_tracks(steps).items()
    ]
    polys = []
    dmap = cache.drivable_area_map
    for i, tok in enumerate(dmap.tokens):
        geom = dmap[i]
        for g in getattr(geom, "geoms", [geom]):
            ring = to_local(np.asarray(g.exterior.coords)[:-1], origin)
            if shapely.Polygon(ring).is_valid and len(ring) >= 3:
                polys.append((str(tok), ring))
    lanes = []
    for tok, ring in polys:
        rect = np.asarray(shapely.Polygon(ring).minimum_rotated_rectangle.exterior.coords)[:4]
        e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
        if np.hypot(*e1) >= np.hypot(*e2):
            line = [(rect[0] + rect[3]) / 2, (rect[1] + rect[2]) / 2]
        else:
            line = [(rect[0] + rect[1]) / 2, (rect[2] + rect[3]) / 2]
        lanes.append({"id": tok, "polygon": ring.tolist(), "centerline": np.asarray(line).tolist()})
    route = to_local(np.array([_xy(s)[:2] for s in cache.centerline.discrete_path]), origin)
    t0 = cache.trajectory.start_time  # a nuPlan TimePoint
    ref = []
    for k in range(1, 9):
        st = cache.trajectory.get_state_at_time(type(t0)(int(t0.time_us + 500_000 * k)))
        ref.append(to_local(_xy(st.rear_axle), origin))
    reference = np.asarray(ref)
    command = "unknown"
    if devkit_scene is not None:
        expert = np.asarray(devkit_scene.get_future_trajectory(num_trajectory_frames=8).poses, dtype=np.float64)
        status = devkit_scene.frames[devkit_scene.scene_metadata.num_history_frames - 1].ego_status
        onehot = np.asarray(status.driving_command)
        if onehot.size == 4 and onehot.max() > 0:
            command = _COMMANDS[int(np.argmax(onehot))]
    else:
        expert = reference
    return {
        "token": token,
        "dt": 0.1,
        "horizon": 4.0,
        "ego": {"velocity": [float(vel.x), float(vel.y)], "acceleration": [float(acc.x), float(acc.y)]},
        "command": command,
        "drivable_area": [ring.tolist() for _, ring in polys],
        "lanes": lanes,
        "route": route.tolist(),
        "agents": agents,
        "expert": expert.tolist(),
        "reference": reference.tolist(),
    }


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
    return write_scenes(out, scenes)

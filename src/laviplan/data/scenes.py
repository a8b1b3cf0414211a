"""BEV scenes: the project's JSONL scene schema as strict pydantic models.

All coordinates are metres in the ego rear-axle frame at t=0 (x forward, y left, heading in
radians, counter-clockwise). One scene per line::

    {"token": "synth-000001", "dt": 0.1, "horizon": 4.0,
     "ego": {"velocity": [8.0, 0.0], "acceleration": [0.0, 0.0]},
     "command": "straight",
     "drivable_area": [[[-20, -5], [80, -5], [80, 5], [-20, 5]]],
     "lanes": [{"id": "l0", "polygon": [...], "centerline": [[-20, 0], [80, 0]]}],
     "route": [[-20, 0], [80, 0]],
     "intersections": [],
     "agents": [{"id": "a0", "type": "vehicle", "length": 4.5, "width": 1.9,
                 "poses": [[20, 0, 0], ... 41 rows at t = 0, 0.1, ..., 4.0]}],
     "expert": [[4, 0, 0], ... 8 rows at t = 0.5, ..., 4.0],
     "reference": null}

``expert`` is the logged trajectory (NAVSIM's human log; synth-bev's human-like driver): what a
planner imitates and the label is read from. ``reference`` (optional, null: the expert) is the
trajectory EP is normalised by (NAVSIM's PDM-Closed; synth-bev's rule-based planner).

``intersections`` (optional, default ``[]``) holds the polygons of the map's INTERSECTION layer:
they count as drivable area (as in NAVSIM, whose drivable layers are ROADBLOCK, INTERSECTION,
DRIVABLE_AREA and CARPARK_AREA) and switch on the PDM score's intersection rule for TTC.
``ego.steering_angle`` (optional, radians, default 0) is the front-wheel angle at t=0: a model
input, and the initial steering of v1.1 PDMS's tracker (NAVSIM v1.1's metric cache keeps the logged
state); v2's EPDMS starts every scene at steering 0, as NAVSIM v2 does, and never reads it. Files
written before these fields existed load and score unchanged.

Optional fields for NAVSIM v2's EPDMS (``laviplan.metrics.pdm``, ``version="v2"``):
``lanes[].on_route`` (the lane is on the ego's route: DDC, TLC; when no lane sets it, every lane
counts as on route), ``lanes[].kind`` (``lane`` or ``lane_connector``), ``traffic_lights``
(``[{"lane_id", "red": [bool x 9 at t = 0, 0.5, .., 4 s]}]``), ``log_name``, ``timestamp_us`` and
``prev_token`` (the previous frame of the same drive, for the two-frame extended comfort),
``scene_type`` (``original`` or ``synthetic``; synthetic frames skip the human filter) and
``history`` (``{"ego": [[t, x, y, heading, vx, vy, ax, ay], ...] at t = -1.5, -1.0, -0.5 (and 0)
s, "agents": {id: [[t, x, y, heading], ...]}}``; the ego rows feed the history comfort).

The past and the map's rules (optional; v1.1's PDMS reads none of them, v2's EPDMS reads the ego
history for its history comfort and the lights for traffic-light compliance):

- ``history`` (:class:`History`): ``{"ego": [[t, x, y, heading, vx, vy, ax, ay], ...], "agents":
  {id: [[t, x, y, heading], ...]}}``, rows at t <= 0 s in increasing time (NAVSIM gives 4 frames:
  t = -1.5, -1.0, -0.5, 0), poses in the ego frame at t=0; the ego's velocity and acceleration are
  in its own frame at that time, as odometry measures them (so the t = 0 row is ``ego``). Model
  inputs take the agents' present velocities from here (:func:`present_velocities`), never from
  their future poses;
- ``stop_lines``: polygons of the map's stop lines;
- ``speed_limit``: the ego lane's speed limit (m/s), as a map gives it;
- ``traffic_lights`` (read by :func:`laviplan.data.raster.render_bev` when present):
  ``[{"lane_id": str, "red": [bool at t = 0, 0.5, ..., 4 s]}]``, the state of the light of a lane.

Validation: finite numbers; 41 agent poses at 0.1 s; 8 expert (and reference) poses; polygons with
at least 3 points that are valid (shapely) and non-degenerate; polylines of at least 2 points;
unique agent and lane ids. Generator extras are optional typed fields (``image``, ``primitive``,
``qa``, ``split``); other unknown keys are kept as they are (readers ignore what they do not use).

>>> s = Scene.model_validate(example_scene_dict())
>>> s.agents_at(0.05)[0]["x"]  # half way between the first two poses
20.25
>>> [lane.id for lane in s.lanes_at(10.0, 0.0)]
['l0']
"""

from __future__ import annotations

import json
import math
import os
from collections import OrderedDict
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from laviplan.config import write_text_atomic

__all__ = [
    "AGENT_TYPES",
    "COMMANDS",
    "N_AGENT_POSES",
    "N_TRAJ_POSES",
    "SceneError",
    "EgoStatus",
    "History",
    "HISTORY_EGO_COLUMNS",
    "HISTORY_AGENT_COLUMNS",
    "present_velocities",
    "red_lanes",
    "expert_action",
    "Lane",
    "Agent",
    "QAPair",
    "TrafficLight",
    "History",
    "Scene",
    "read_scenes",
    "write_scenes",
    "iter_scene_lines",
    "example_scene_dict",
]

AGENT_TYPES = ("vehicle", "pedestrian", "bicycle", "static")
COMMANDS = ("left", "straight", "right", "unknown")
N_AGENT_POSES = 41  # t = 0, 0.1, ..., 4.0
N_TRAJ_POSES = 8  # t = 0.5, ..., 4.0
SCENE_DT = 0.1
SCENE_HORIZON = 4.0
TRAJ_DT = 0.5


class SceneError(ValueError):
    """A scene file or record that does not follow the schema; the message names line and token."""


class _Model(BaseModel):
    # Readers ignore what they do not use: unknown keys of nested records are dropped, not errors.
    model_config = ConfigDict(extra="ignore", protected_namespaces=())


def _finite_array(value: Any, name: str, cols: int | None = None) -> list:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or (cols is not None and arr.shape[1] != cols):
        want = f"(N, {cols})" if cols else "(N, D)"
        raise ValueError(f"{name} must be a list of {want} numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr.tolist()


def _polygon(value: Any, name: str) -> list:
    pts = _finite_array(value, name, 2)
    if len(pts) < 3:
        raise ValueError(f"{name} needs at least 3 points, got {len(pts)}")
    import shapely

    poly = shapely.Polygon(pts)
    if not poly.is_valid:
        raise ValueError(f"{name} is not a valid polygon ({shapely.is_valid_reason(poly)})")
    if poly.area <= 1e-9:
        raise ValueError(f"{name} has zero area")
    return pts


def _polyline(value: Any, name: str) -> list:
    pts = _finite_array(value, name, 2)
    if len(pts) < 2:
        raise ValueError(f"{name} needs at least 2 points, got {len(pts)}")
    if np.hypot(*np.diff(np.asarray(pts), axis=0).T).sum() <= 1e-9:
        raise ValueError(f"{name} has zero length")
    return pts


class EgoStatus(_Model):
    """Ego state at t=0 in its own frame: velocity, acceleration (m/s, m/s^2) and steering angle."""

    velocity: tuple[float, float] = Field(description="[vx, vy] in m/s")
    acceleration: tuple[float, float] = Field((0.0, 0.0), description="[ax, ay] in m/s^2")
    steering_angle: float = Field(0.0, description="front-wheel angle at t=0 in radians (optional): a model input "
                                  "and v1.1 PDMS's initial tracker steering; v2 EPDMS starts at 0")

    @field_validator("velocity", "acceleration")
    @classmethod
    def _finite(cls, v):
        if not all(math.isfinite(x) for x in v):
            raise ValueError("must be finite")
        return v

    @field_validator("steering_angle")
    @classmethod
    def _finite_angle(cls, v):
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @property
    def speed(self) -> float:
        return float(math.hypot(*self.velocity))


# --------------------------------------------------------------------------- the past (history)

HISTORY_EGO_COLUMNS = ("t", "x", "y", "heading", "vx", "vy", "ax", "ay")
HISTORY_AGENT_COLUMNS = ("t", "x", "y", "heading")


def _history_rows(value: Any, name: str, columns: tuple[str, ...]) -> list:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name} must be a list of rows [{', '.join(columns)}], got {type(value).__name__}")
    if len(value) == 0:
        return []
    arr = np.asarray(_finite_array(value, name, len(columns)))
    t = arr[:, 0]
    if (t > 1e-9).any():
        raise ValueError(f"{name}: history times must be <= 0 s, got t = {float(t.max())}")
    if (np.diff(t) <= 0).any():
        raise ValueError(f"{name}: history times must increase strictly, got {t.tolist()}")
    return arr.tolist()


class History(_Model):
    """The past of the scene: ego rows ``[t, x, y, heading, vx, vy, ax, ay]`` and, per agent id,
    rows ``[t, x, y, heading]`` (box centre), at t <= 0 s in increasing time, in the ego frame at t=0.
    The ego's velocity and acceleration are in its own frame at time t (as odometry measures them)."""

    ego: list[list[float]] = Field(default_factory=list, description="rows [t, x, y, heading, vx, vy, ax, ay]")
    agents: dict[str, list[list[float]]] = Field(default_factory=dict, description="id -> rows [t, x, y, heading]")

    @field_validator("ego", mode="before")
    @classmethod
    def _ego(cls, v):
        return _history_rows(v, "ego", HISTORY_EGO_COLUMNS)

    @field_validator("agents", mode="before")
    @classmethod
    def _agents(cls, v):
        if not isinstance(v, dict):
            raise ValueError(f"agents must map agent ids to rows [t, x, y, heading], got {type(v).__name__}")
        return {str(k): _history_rows(rows, f"agents['{k}']", HISTORY_AGENT_COLUMNS) for k, rows in v.items()}


def present_velocities(scene: Any) -> np.ndarray:
    """(N, 2) velocity of each agent at t=0 (m/s, ego frame), measured from the past: its box moved
    from its latest history row before t = 0 to its pose at t = 0. Zero where the history holds no
    earlier row of it (or the scene has no history). Never reads a future pose.

    >>> d = example_scene_dict() | {"history": {"agents": {"lead": [[-0.5, 17.5, 0.0, 0.0]]}}}
    >>> present_velocities(Scene.model_validate(d)).tolist()
    [[5.0, 0.0]]
    """
    agents = scene.agents
    out = np.zeros((len(agents), 2))
    rows = scene.history.agents if scene.history is not None else {}
    for i, a in enumerate(agents):
        past = [r for r in rows.get(a.id, []) if r[0] < -1e-9]
        if past:
            t, x, y = past[-1][:3]
            out[i] = (np.asarray(a.poses[0][:2]) - (x, y)) / -t
    return out


def red_lanes(scene: Any, t: float = 0.0) -> list[str]:
    """Ids of the lanes whose light is red at time ``t`` (s) in the scene's ``traffic_lights``
    (``[{"lane_id", "red": [bool at 0, 0.5, ..., 4 s]}]``; dicts or objects), nearest sample."""
    out = []
    lights = getattr(scene, "traffic_lights", None) or []
    for light in lights:
        lane = light["lane_id"] if isinstance(light, dict) else light.lane_id
        red = light["red"] if isinstance(light, dict) else light.red
        if red and bool(red[min(len(red) - 1, max(0, int(round(t / TRAJ_DT))))]):
            out.append(str(lane))
    return out


def expert_action(scene: Any):
    """The expert's motion primitive, the scene's label, read from the logged trajectory (the
    ``expert`` field: in synth-bev a human-like driver's, never the rule-based ``reference``; in
    converted NAVSIM the human's): its ``primitive`` text when it has one (synth-bev writes the
    log's), else its ``expert`` poses read against its ``route``
    (:func:`laviplan.actions.classify_on_route`, the reading that r_align uses on a scene)."""
    from laviplan.actions import classify_on_route, parse_action

    action = parse_action(scene.primitive)
    if action is None:
        action = classify_on_route(scene.expert_array, scene.route_array, dt=TRAJ_DT, v0=scene.ego.speed)
    return action


class Lane(_Model):
    """A lane: its area (for 'ego in several lanes') and centerline."""

    id: str = Field(min_length=1)
    polygon: list[list[float]]
    centerline: list[list[float]]
    # Optional, for NAVSIM v2's EPDMS (see the v2 block below).
    on_route: bool | None = Field(None, description="on the ego's route (DDC, TLC); unset: unknown")
    kind: Literal["lane", "lane_connector"] | None = Field(None, description="unset: a lane")

    @field_validator("polygon")
    @classmethod
    def _poly(cls, v):
        return _polygon(v, "polygon")

    @field_validator("centerline")
    @classmethod
    def _line(cls, v):
        return _polyline(v, "centerline")


class Agent(_Model):
    """Another road user or a static object: a box (centre pose) at t = 0, 0.1, ..., 4.0 s."""

    id: str = Field(min_length=1)
    type: Literal["vehicle", "pedestrian", "bicycle", "static"]
    length: float = Field(gt=0)
    width: float = Field(gt=0)
    poses: list[list[float]]

    @field_validator("poses")
    @classmethod
    def _poses(cls, v):
        v = _finite_array(v, "poses", 3)
        if len(v) != N_AGENT_POSES:
            raise ValueError(f"expected {N_AGENT_POSES} poses (t = 0 .. 4 s at 0.1 s), got {len(v)}")
        return v


class QAPair(_Model):
    """A templated question/answer pair for SIP."""

    family: Literal["semantic", "driving"]
    question: str = Field(min_length=1)
    answer: str = Field(min_length=1)


# --------------------------------------------------------------------------- NAVSIM v2 (EPDMS) fields
# Optional and additive: files without them load and score as before.

N_LIGHT_STATES = 9  # red or not at t = 0, 0.5, ..., 4.0 s


class TrafficLight(_Model):
    """The red status of the light controlling one lane (in NAVSIM a lane connector), at 2 Hz."""

    lane_id: str = Field(min_length=1)
    red: list[bool] = Field(description="red at t = 0, 0.5, ..., 4.0 s (9 values)")

    @field_validator("red")
    @classmethod
    def _nine(cls, v):
        if len(v) != N_LIGHT_STATES:
            raise ValueError(f"expected {N_LIGHT_STATES} values (t = 0, 0.5, .., 4 s), got {len(v)}")
        return v


def _traj(v, name):
    v = _finite_array(v, name, 3)
    if len(v) != N_TRAJ_POSES:
        raise ValueError(f"expected {N_TRAJ_POSES} poses (t = 0.5 .. 4 s), got {len(v)}")
    return v


class Scene(BaseModel):
    """One BEV scene. See the module docstring for the schema."""

    model_config = ConfigDict(extra="allow", protected_namespaces=())

    token: str = Field(min_length=1)
    dt: float = SCENE_DT
    horizon: float = SCENE_HORIZON
    ego: EgoStatus
    command: Literal["left", "straight", "right", "unknown"] = "unknown"
    drivable_area: list[list[list[float]]] = Field(min_length=1)
    lanes: list[Lane] = Field(default_factory=list)
    route: list[list[float]]
    intersections: list[list[list[float]]] = Field(default_factory=list)
    agents: list[Agent] = Field(default_factory=list)
    expert: list[list[float]]
    reference: list[list[float]] | None = None
    # Generator extras (optional).
    image: str | None = None
    primitive: str | None = None
    qa: list[QAPair] | None = None
    split: Literal["train", "val", "test"] | None = None
    # NAVSIM v2 (EPDMS), optional: traffic lights, the run a frame belongs to.
    traffic_lights: list[TrafficLight] = Field(default_factory=list)
    log_name: str | None = None
    timestamp_us: int | None = None
    prev_token: str | None = Field(None, description="the previous frame of the same drive (EC pairing)")
    scene_type: Literal["original", "synthetic"] | None = None
    # The past and the map's rules (optional; see the module docstring).
    history: History | None = None
    stop_lines: list[list[list[float]]] = Field(default_factory=list)
    speed_limit: float | None = Field(None, gt=0, allow_inf_nan=False, description="the ego lane's speed limit in m/s")

    @field_validator("stop_lines")
    @classmethod
    def _stop_lines(cls, v):
        return [_polygon(p, f"stop line {i}") for i, p in enumerate(v)]

    @field_validator("dt")
    @classmethod
    def _dt(cls, v):
        if abs(v - SCENE_DT) > 1e-9:
            raise ValueError(f"dt must be {SCENE_DT} (agent poses at 10 Hz), got {v}")
        return v

    @field_validator("horizon")
    @classmethod
    def _horizon(cls, v):
        if abs(v - SCENE_HORIZON) > 1e-9:
            raise ValueError(f"horizon must be {SCENE_HORIZON} s, got {v}")
        return v

    @field_validator("drivable_area")
    @classmethod
    def _area(cls, v):
        return [_polygon(p, f"polygon {i}") for i, p in enumerate(v)]

    @field_validator("intersections")
    @classmethod
    def _intersections(cls, v):
        return [_polygon(p, f"intersection {i}") for i, p in enumerate(v)]

    @field_validator("route")
    @classmethod
    def _route(cls, v):
        return _polyline(v, "route")

    @field_validator("expert")
    @classmethod
    def _expert(cls, v):
        return _traj(v, "expert")

    @field_validator("reference")
    @classmethod
    def _reference(cls, v):
        return None if v is None else _traj(v, "reference")

    @model_validator(mode="after")
    def _unique_ids(self):
        for what, items in (("agent", self.agents), ("lane", self.lanes)):
            seen = set()
            for it in items:
                if it.id in seen:
                    raise ValueError(f"duplicate {what} id '{it.id}'")
                seen.add(it.id)
        lanes = {lane.id for lane in self.lanes}
        for i, light in enumerate(self.traffic_lights):
            if light.lane_id not in lanes:
                raise ValueError(f"traffic light {i}: unknown lane id '{light.lane_id}'")
        return self

    # ----------------------------------------------------------------- arrays (cached)

    @cached_property
    def agent_poses(self) -> np.ndarray:
        """(N, 41, 3) agent box-centre poses."""
        if not self.agents:
            return np.zeros((0, N_AGENT_POSES, 3))
        return np.asarray([a.poses for a in self.agents], dtype=np.float64)

    @cached_property
    def agent_sizes(self) -> np.ndarray:
        """(N, 2) agent length and width."""
        return np.asarray([[a.length, a.width] for a in self.agents], dtype=np.float64).reshape(-1, 2)

    @cached_property
    def agent_types(self) -> np.ndarray:
        """(N,) agent type strings."""
        return np.asarray([a.type for a in self.agents], dtype=object)

    @cached_property
    def expert_array(self) -> np.ndarray:
        """(8, 3) expert poses."""
        return np.asarray(self.expert, dtype=np.float64)

    @cached_property
    def reference_array(self) -> np.ndarray:
        """(8, 3) ego-progress reference (EP's normaliser): ``reference`` (synth-bev: the rule-based
        planner; NAVSIM: PDM-Closed) or, when null, the expert (the log)."""
        return np.asarray(self.reference if self.reference is not None else self.expert)

    @cached_property
    def route_array(self) -> np.ndarray:
        return np.asarray(self.route, dtype=np.float64)

    @cached_property
    def drivable_union(self):
        """The drivable area as one prepared shapely geometry."""
        import shapely

        geom = shapely.union_all([shapely.Polygon(p) for p in self.drivable_area])
        shapely.prepare(geom)
        return geom

    @cached_property
    def lane_polygons(self) -> list:
        """Prepared shapely polygons of ``lanes``, in order."""
        return _prepared([lane.polygon for lane in self.lanes])

    @cached_property
    def intersection_polygons(self) -> list:
        """Prepared shapely polygons of ``intersections``, in order."""
        return _prepared(self.intersections)

    @cached_property
    def drivable_polygons(self) -> list:
        """Prepared shapely polygons of the drivable area: ``drivable_area`` then ``intersections``."""
        return _prepared(self.drivable_area) + self.intersection_polygons

    # ----------------------------------------------------------------- queries

    def agents_at(self, t: float) -> list[dict[str, Any]]:
        """Agent boxes at time ``t`` (s; linear interpolation, constant velocity past 4 s).

        Each item: ``{"id", "type", "x", "y", "heading", "length", "width"}``.
        """
        from laviplan.metrics.geometry import agent_states_at

        if not self.agents:
            return []
        st = agent_states_at(self.agent_poses, np.asarray([t]))[:, 0]
        return [
            {"id": a.id, "type": a.type, "x": float(s[0]), "y": float(s[1]), "heading": float(s[2]),
             "length": a.length, "width": a.width}
            for a, s in zip(self.agents, st)
        ]

    def lanes_at(self, x: float, y: float) -> list[Lane]:
        """Lanes whose polygon contains the point (boundary included)."""
        import shapely

        return [lane for lane, p in zip(self.lanes, self.lane_polygons) if shapely.intersects_xy(p, x, y)]

    def to_json_dict(self) -> dict[str, Any]:
        """The scene as a JSON-ready dict (unset optional extras left out)."""
        skip = {"reference"} | ({"traffic_lights"} if not self.traffic_lights else set())
        return self.model_dump(mode="json", exclude_none=True, exclude=skip) | {"reference": self.reference}


def _prepared(polygons) -> list:
    import shapely

    polys = [shapely.polygons(np.asarray(p, dtype=np.float64)) for p in polygons]  # C path, not per-point Python
    for p in polys:
        shapely.prepare(p)
    return polys


def _describe(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err.get("loc", ())) or "<root>"
    more = f" (+{len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    msg = err.get("msg", "").removeprefix("Value error, ")
    return f"{loc}: {msg}{more}"


def iter_scene_lines(path: str | os.PathLike):
    """Yield ``(line_number, dict)`` for each non-empty line of a scenes JSONL file."""
    from laviplan.config import iter_jsonl

    yield from iter_jsonl(path, error=SceneError, what="scenes file")


#: Validated scene files of this process: (resolved path, content hash) -> scenes.
#: A stage reads the same 66 MB synth-bev file many times (each trainer, each evaluation): the
#: parse and the polygon checks cost about 10 CPU s a read, the cache holds ~0.5 GB a file.
_READ_CACHE: OrderedDict[tuple, list[Scene]] = OrderedDict()
READ_CACHE_FILES = 2
#: A larger file is parsed at every read instead: its scenes (~10x the file in memory) are not
#: kept alive after the caller lets them go.
READ_CACHE_MAX_BYTES = 256 * 2**20


def read_scenes(path: str | os.PathLike, cache: bool = True) -> list[Scene]:
    """Read and validate a scenes JSONL file. Errors name the file, line and token.

    With ``cache`` (the default) a file read before by this process, with the same bytes (a
    content hash: hashing costs ~0.1 s for 66 MB, the parse ~10 s), is not parsed again: the
    result is a new list of the *same* :class:`Scene` objects, so treat them as read-only
    (``scene.model_copy(update=...)`` gives a changed one). The last ``READ_CACHE_FILES`` files
    of at most ``READ_CACHE_MAX_BYTES`` each are kept."""
    p = Path(path)
    if not cache or not p.is_file() or p.stat().st_size > READ_CACHE_MAX_BYTES:
        return _read_scenes(path)  # a missing file: the SceneError that names it
    import hashlib

    key = (str(p.resolve()), hashlib.blake2b(p.read_bytes(), digest_size=16).hexdigest())
    if key in _READ_CACHE:
        _READ_CACHE.move_to_end(key)
        return list(_READ_CACHE[key])
    scenes = _read_scenes(path)
    _READ_CACHE[key] = scenes
    while len(_READ_CACHE) > READ_CACHE_FILES:
        _READ_CACHE.popitem(last=False)
    return list(scenes)


def _read_scenes(path: str | os.PathLike) -> list[Scene]:
    scenes: list[Scene] = []
    tokens: dict[str, int] = {}
    for no, obj in iter_scene_lines(path):
        token = obj.get("token")
        where = f"{path} line {no}" + (f" (token '{token}')" if token else "")
        try:
            scene = Scene.model_validate(obj)
        except ValidationError as exc:
            raise SceneError(f"{where}: {_describe(exc)}") from None
        if scene.token in tokens:
            raise SceneError(f"{where}: duplicate token (first on line {tokens[scene.token]})")
        tokens[scene.token] = no
        scenes.append(scene)
    return scenes


def write_scenes(path: str | os.PathLike, scenes) -> Path:
    """Write scenes (``Scene`` objects or dicts, validated) as JSONL, atomically."""
    lines = []
    for s in scenes:
        scene = s if isinstance(s, Scene) else Scene.model_validate(s)
        lines.append(json.dumps(scene.to_json_dict(), separators=(",", ":")))
    return write_text_atomic(path, "\n".join(lines) + ("\n" if lines else ""))


def example_scene_dict() -> dict[str, Any]:
    """A small valid scene: a straight 2-lane road, a lead car at 20 m doing 5 m/s, ego at 5 m/s."""
    t = np.arange(N_AGENT_POSES) * SCENE_DT
    lead = np.stack([20 + 5 * t, 0 * t, 0 * t], 1)
    te = np.arange(1, N_TRAJ_POSES + 1) * TRAJ_DT
    expert = np.stack([5 * te, 0 * te, 0 * te], 1)
    return {
        "token": "example",
        "ego": {"velocity": [5.0, 0.0], "acceleration": [0.0, 0.0]},
        "command": "straight",
        "drivable_area": [[[-20, -1.75], [100, -1.75], [100, 5.25], [-20, 5.25]]],
        "lanes": [
            {"id": "l0", "polygon": [[-20, -1.75], [100, -1.75], [100, 1.75], [-20, 1.75]],
             "centerline": [[-20, 0], [100, 0]]},
            {"id": "l1", "polygon": [[-20, 1.75], [100, 1.75], [100, 5.25], [-20, 5.25]],
             "centerline": [[-20, 3.5], [100, 3.5]]},
        ],
        "route": [[-20, 0], [100, 0]],
        "agents": [{"id": "lead", "type": "vehicle", "length": 4.5, "width": 1.9, "poses": lead.tolist()}],
        "expert": expert.tolist(),
        "reference": None,
    }

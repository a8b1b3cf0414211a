"""The optional NAVSIM adapter: pure helpers always; the devkit path only when navsim is installed."""

import os
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
import pytest
import shapely
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.data import navsim as nv

T8 = np.arange(1, 9) * 0.5


def test_to_local_roundtrip():
    origin = (100.0, -20.0, 0.7)
    pts = np.array([[105.0, -18.0, 1.0], [90.0, -25.0, -2.5]])
    local = nv.to_local(pts, origin)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    back = np.stack([origin[0] + c * local[:, 0] - s * local[:, 1], origin[1] + s * local[:, 0] + c * local[:, 1]], 1)
    assert np.allclose(back, pts[:, :2])
    assert np.allclose(nv.wrap_angle(local[:, 2] + origin[2] - pts[:, 2]), 0)


def test_polygon_pose_of_a_box():
    x, y, h, length, width = nv.polygon_pose([[0, 0], [4, 0], [4, 2], [0, 2]])
    assert (x, y, length, width) == pytest.approx((2, 1, 4, 2))
    assert np.sin(h) == pytest.approx(0, abs=1e-9)


@pytest.mark.skipif(nv.navsim_available(), reason="navsim is installed")
def test_clear_error_without_the_devkit(tmp_path):
    with pytest.raises(ImportError, match="navsim devkit"):
        nv.convert_cache_dir(tmp_path, tmp_path / "x.jsonl")
    res = CliRunner().invoke(app, ["data", "convert-navsim", "--metric-cache", str(tmp_path), "--out", str(tmp_path / "x.jsonl")])
    assert res.exit_code == 2 and "navsim devkit" in res.output


@pytest.mark.skipif(not os.environ.get("LAVIPLAN_NAVSIM_CACHE"), reason="set LAVIPLAN_NAVSIM_CACHE to a metric cache")
def test_convert_real_metric_cache(tmp_path):
    pytest.importorskip("navsim")
    from laviplan.data.scenes import read_scenes
    from laviplan.metrics.pdms import score_scene

    path = nv.convert_cache_dir(os.environ["LAVIPLAN_NAVSIM_CACHE"], tmp_path / "navsim.jsonl")
    scenes = read_scenes(path)
    assert scenes
    r = score_scene(scenes[0], scenes[0].reference_array[None])
    assert r["pdms"].shape == (1,)


# --------------------------------------------------------------------------- stand-in for a real MetricCache
# The classes below expose exactly the attributes and methods convert_metric_cache touches, written
# from NAVSIM v1.1 / nuplan-devkit sources (files named in each docstring). Nothing else is mirrored.


class StateSE2:
    """nuplan/common/actor_state/state_representation.py: StateSE2 (x, y, heading)."""

    def __init__(self, x, y, heading):
        self.x, self.y, self.heading = float(x), float(y), float(heading)


class StateVector2D:
    """nuplan/common/actor_state/state_representation.py: StateVector2D (x, y)."""

    def __init__(self, x, y):
        self.x, self.y = float(x), float(y)


class TimePoint:
    """nuplan/common/actor_state/state_representation.py: TimePoint(time_us), .time_us."""

    def __init__(self, time_us):
        self.time_us = int(time_us)


class TrackedObjectType(Enum):
    """nuplan/common/actor_state/tracked_objects_types.py: members carry (value, fullname)."""

    VEHICLE = 0, "vehicle"
    PEDESTRIAN = 1, "pedestrian"
    BICYCLE = 2, "bicycle"
    TRAFFIC_CONE = 3, "traffic_cone"
    BARRIER = 4, "barrier"
    CZONE_SIGN = 5, "czone_sign"
    GENERIC_OBJECT = 6, "generic_object"

    def __new__(cls, value, name):
        member = object.__new__(cls)
        member._value_ = value
        member.fullname = name
        return member


class SemanticMapLayer(Enum):
    """nuplan/common/maps/maps_datatypes.py: SemanticMapLayer (the layers a PDMDrivableMap holds)."""

    LANE = 0
    INTERSECTION = 2
    ROADBLOCK = 9
    ROADBLOCK_CONNECTOR = 10
    CARPARK_AREA = 13
    LANE_CONNECTOR = 1


class OrientedBox:
    """nuplan/common/actor_state/oriented_box.py: OrientedBox(center, length, width, height);
    ``geometry`` is the Polygon of all_corners() = front-left, rear-left, rear-right, front-right."""

    def __init__(self, center, length, width, height=1.5):
        self.center, self.length, self.width, self.height = center, length, width, height

    @property
    def geometry(self):
        c, s = np.cos(self.center.heading), np.sin(self.center.heading)
        pts = [(self.center.x + lo * c - la * s, self.center.y + lo * s + la * c)
               for lo, la in ((self.length / 2, self.width / 2), (-self.length / 2, self.width / 2),
                              (-self.length / 2, -self.width / 2), (self.length / 2, -self.width / 2))]
        return shapely.Polygon(pts)


class TrackedObject:
    """nuplan/common/actor_state/agent.py / static_object.py: .tracked_object_type, .box."""

    def __init__(self, kind, box):
        self.tracked_object_type, self.box = kind, box


class PDMOccupancyMap:
    """navsim/planning/simulation/planner/pdm_planner/observation/pdm_occupancy_map.py (v1.1),
    PDMOccupancyMap: ``tokens`` and ``__getitem__(token)`` (a dict lookup by token: an integer index
    raises KeyError, as in v1.1)."""

    def __init__(self, tokens, geometries):
        self._tokens, self._geometries = list(tokens), list(geometries)
        self._token_to_idx = {tok: i for i, tok in enumerate(self._tokens)}

    @property
    def tokens(self):
        return self._tokens

    def __getitem__(self, token):
        return self._geometries[self._token_to_idx[token]]

    def __len__(self):
        return len(self._tokens)


class PDMDrivableMap(PDMOccupancyMap):
    """pdm_occupancy_map.py (v1.1), PDMDrivableMap(tokens, map_types, geometries): ``map_types``."""

    def __init__(self, tokens, map_types, geometries):
        super().__init__(tokens, geometries)
        self._map_types = list(map_types)

    @property
    def map_types(self):
        return self._map_types


class PDMObservation:
    """navsim/planning/simulation/planner/pdm_planner/observation/pdm_observation.py (v1.1), as
    filled by update_detections_tracks: ``observation[time_idx]`` -> occupancy map of that 0.1 s
    step (observation_sample_res 1: the identity index map, 51 maps for 0 .. 5 s) and
    ``unique_objects`` {token: tracked object as it first appears}."""

    def __init__(self, maps, unique_objects):
        self._occupancy_maps, self._unique_objects = maps, unique_objects
        self._global_to_local_idcs = list(range(len(maps)))

    def __getitem__(self, time_idx):
        return self._occupancy_maps[self._global_to_local_idcs[time_idx]]

    @property
    def unique_objects(self):
        return self._unique_objects


class DynamicCarState:
    """nuplan/common/actor_state/dynamic_car_state.py: rear_axle_velocity_2d / _acceleration_2d."""

    def __init__(self, vel, acc):
        self.rear_axle_velocity_2d, self.rear_axle_acceleration_2d = vel, acc


class EgoState:
    """nuplan/common/actor_state/ego_state.py: .rear_axle (StateSE2), .dynamic_car_state,
    .tire_steering_angle."""

    def __init__(self, rear_axle, vel=(0.0, 0.0), acc=(0.0, 0.0), steering=0.0):
        self.rear_axle = rear_axle
        self.dynamic_car_state = DynamicCarState(StateVector2D(*vel), StateVector2D(*acc))
        self.tire_steering_angle = steering


class InterpolatedTrajectory:
    """nuplan/planning/simulation/trajectory/interpolated_trajectory.py: ``start_time`` and
    ``get_state_at_time(TimePoint)`` (asserting the time lies in the trajectory)."""

    def __init__(self, t0_us, poses_fn, horizon_s=5.0):
        self._t0, self._fn, self._horizon = t0_us, poses_fn, horizon_s

    @property
    def start_time(self):
        return TimePoint(self._t0)

    def get_state_at_time(self, time_point):
        t = (time_point.time_us - self._t0) / 1e6
        assert 0.0 <= t <= self._horizon
        return EgoState(StateSE2(*self._fn(t)))


class PDMPath:
    """navsim/planning/simulation/planner/pdm_planner/utils/pdm_path.py: ``discrete_path``."""

    def __init__(self, states):
        self.discrete_path = states


@dataclass
class MetricCache:
    """navsim/planning/metric_caching/metric_cache.py (v1.1): the dataclass fields."""

    file_path: Path
    trajectory: InterpolatedTrajectory
    ego_state: EgoState
    observation: PDMObservation
    centerline: PDMPath
    route_lane_ids: list
    drivable_area_map: PDMDrivableMap


ORIGIN = (350.0, -120.0, 0.6)  # the ego rear axle in the map frame


def to_global(x, y, h=0.0):
    c, s = np.cos(ORIGIN[2]), np.sin(ORIGIN[2])
    return ORIGIN[0] + c * x - s * y, ORIGIN[1] + s * x + c * y, ORIGIN[2] + h


def global_poly(local_pts):
    return shapely.Polygon([to_global(x, y)[:2] for x, y in local_pts])


def rect(x0, x1, y0, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def turning_car(t):
    return 15 + 6 * t, 3.5 + 0.3 * t**2, 0.2 * t


def standin_cache(car_pose=turning_car):
    """A 2-lane road (lanes y in [-1.75, 1.75] and [1.75, 5.25]) inside its roadblock, a car park,
    an intersection 30-44 m ahead with a lane connector; a car in the left lane (by default ahead,
    turning left at 0.2 rad/s: its heading changes every step), a pedestrian, a cone seen from
    t = 1 s."""
    t41 = np.arange(51) * 0.1
    car = [to_global(*car_pose(t)) for t in t41]
    maps, unique = [], {}
    for i, t in enumerate(t41):
        boxes = {"car": OrientedBox(StateSE2(*car[i]), 4.5, 1.9),
                 "ped": OrientedBox(StateSE2(*to_global(25.0, -4.0 + 1.0 * t, np.pi / 2)), 0.6, 0.6)}
        kinds = {"car": TrackedObjectType.VEHICLE, "ped": TrackedObjectType.PEDESTRIAN}
        if t >= 1.0:
            boxes["cone"] = OrientedBox(StateSE2(*to_global(40.0, 0.5)), 0.5, 0.5)
            kinds["cone"] = TrackedObjectType.TRAFFIC_CONE
        for tok, box in boxes.items():
            unique.setdefault(tok, TrackedObject(kinds[tok], box))
        maps.append(PDMOccupancyMap(list(boxes), [b.geometry for b in boxes.values()]))
    layers = [
        ("rb1", SemanticMapLayer.ROADBLOCK, rect(-40, 30, -1.75, 5.25)),
        ("lane1", SemanticMapLayer.LANE, rect(-40, 30, -1.75, 1.75)),
        ("lane2", SemanticMapLayer.LANE, rect(-40, 30, 1.75, 5.25)),
        ("int1", SemanticMapLayer.INTERSECTION, rect(30, 44, -8, 12)),
        ("lc1", SemanticMapLayer.LANE_CONNECTOR, rect(30, 44, -1.75, 1.75)),
        ("park", SemanticMapLayer.CARPARK_AREA, rect(-20, 10, -12, -1.75)),
    ]
    dmap = PDMDrivableMap([tok for tok, _, _ in layers], [lay for _, lay, _ in layers],
                          [global_poly(pts) for _, _, pts in layers])
    route = PDMPath([StateSE2(*to_global(x, 0.0)) for x in np.arange(-40.0, 80.0, 1.0)])
    trajectory = InterpolatedTrajectory(1_600_000_000_000_000, lambda t: to_global(8 * t, 0.0))
    ego = EgoState(StateSE2(*ORIGIN), vel=(8.0, 0.1), acc=(0.5, 0.0), steering=0.01)
    return MetricCache(Path("x/metric_cache.pkl"), trajectory, ego, PDMObservation(maps, unique), route,
                       ["lane1"], dmap)


def test_convert_metric_cache_on_a_standin():
    from laviplan.data.scenes import Scene

    d = nv.convert_metric_cache(standin_cache(), "tok")
    scene = Scene.model_validate(d)
    # Map layers: lanes and connectors -> lanes; roadblock and car park -> drivable; intersection
    # -> intersections (and drivable).
    assert [lane.id for lane in scene.lanes] == ["lane1", "lane2", "lc1"]
    assert len(scene.drivable_area) == 3 and len(scene.intersections) == 1
    assert np.allclose(np.sort(np.asarray(scene.intersections[0]), 0)[[0, -1]], [[30, -8], [44, 12]])
    # Ego state and frame.
    assert scene.ego.velocity == pytest.approx((8.0, 0.1)) and scene.ego.steering_angle == pytest.approx(0.01)
    assert np.allclose(scene.route_array[:3], [[-40, 0], [-39, 0], [-38, 0]])
    assert np.allclose(scene.reference_array, [[4 * k, 0, 0] for k in range(1, 9)])
    # Agents: per-step headings (the car turns), types, sizes, and held poses before first seen.
    agents = {a.id: a for a in scene.agents}
    t = np.arange(41) * 0.1
    car = np.asarray(agents["car"].poses)
    assert np.allclose(car, np.stack([15 + 6 * t, 3.5 + 0.3 * t**2, 0.2 * t], 1), atol=1e-9)
    assert (agents["car"].type, agents["ped"].type, agents["cone"].type) == ("vehicle", "pedestrian", "static")
    assert (agents["car"].length, agents["car"].width) == pytest.approx((4.5, 1.9))
    cone = np.asarray(agents["cone"].poses)
    assert np.allclose(cone[:, :2], [40.0, 0.5])  # steps 0 .. 9 hold the first seen pose
    ped = np.asarray(agents["ped"].poses)
    assert np.allclose(ped[:, 2], np.pi / 2) and np.allclose(ped[:, 1], -4.0 + t)


def test_converted_lanes_make_several_lanes_fire():
    """Roadblocks are drivable area, not lanes, so 'ego in several lanes' can fire: a car beside the
    ego in the left lane (centre 1.5 m behind the ego rear axle, same 8 m/s) and the ego moving
    left at 0.875 m/s. Its left side (y + 1.1485) meets the car's right side (3.5 - 0.95) once
    y >= 1.4015, first at t = 1.7 s (y = 1.4875): a lateral contact (the car ends 0.75 m ahead of
    the rear axle, behind the front bumper at 4.049 m; 113 deg, not behind) with two corners in
    each lane, so at fault: NC 0. Were the roadblock a lane (the old converter), it would hold all
    four corners and the same contact would not be at fault."""
    from laviplan.data.scenes import Scene
    from laviplan.metrics.pdms import score_scene

    d = nv.convert_metric_cache(standin_cache(lambda t: (-1.5 + 8 * t, 3.5, 0.0)), "tok")
    scene = Scene.model_validate(d)
    change = np.stack([8 * T8, 1.75 * np.minimum(T8 / 2, 1.0), np.zeros(8)], 1)
    r = score_scene(scene, change[None], simulate=False, details=True)
    assert r["nc"][0] == 0.0 and r["collision_step"][0] == 17 and r["dac"][0] == 1.0
    roadblock_as_lane = {"id": "rb1", "polygon": d["drivable_area"][0], "centerline": [[-40, 1.75], [30, 1.75]]}
    old = Scene.model_validate(d | {"lanes": d["lanes"] + [roadblock_as_lane]})
    assert score_scene(old, change[None], simulate=False)["nc"][0] == 1.0


# --------------------------------------------------------------------------- NAVSIM v2 fields


class PastTrajectory:
    """The ego's past (InterpolatedTrajectory of EgoStates): ``end_time`` (t = 0) and
    ``get_state_at_time``; the ego did 8 m/s straight along its heading, braking at 0.5 m/s^2."""

    def __init__(self, t0_us):
        self._t0 = t0_us

    @property
    def end_time(self):
        return TimePoint(self._t0)

    def get_state_at_time(self, time_point):
        t = (time_point.time_us - self._t0) / 1e6
        assert -1.5 <= t <= 0.0
        return EgoState(StateSE2(*to_global(8 * t - 0.25 * t**2, 0.0)), vel=(8.0 - 0.5 * t, 0.0), acc=(-0.5, 0.0))


class SceneFrameType(Enum):
    """navsim/common/enums.py: SceneFrameType."""

    ORIGINAL = 0
    SYNTHETIC = 1


@dataclass
class HumanTrajectory:
    """navsim/common/dataclasses.py: Trajectory, ``poses`` (8, 3) in the ego frame."""

    poses: np.ndarray


def standin_cache_v2(t0_us=1_600_000_000_000_000):
    """The v1.1 stand-in plus v2's fields, with the light of connector lc1 red from t = 1 s (a
    red-light pseudo-object ``red_light_lc1`` in the observation from step 10 on)."""
    cache = standin_cache()
    for i, occ in enumerate(cache.observation._occupancy_maps):
        if i >= 10:
            poly = global_poly(rect(30, 44, -1.75, 1.75))
            occ._tokens.append("red_light_lc1")
            occ._geometries.append(poly)
            occ._token_to_idx["red_light_lc1"] = len(occ._tokens) - 1
    cache.route_lane_ids = ["lane1", "lc1"]
    cache.log_name = "log-7"
    cache.timepoint = TimePoint(t0_us)
    cache.scene_type = SceneFrameType.ORIGINAL
    cache.past_human_trajectory = PastTrajectory(t0_us)
    cache.human_trajectory = HumanTrajectory(np.stack([7.5 * T8, np.zeros(8), np.zeros(8)], 1))
    return cache


def test_convert_v2_metric_cache_fields():
    from laviplan.data.scenes import Scene
    from laviplan.metrics.pdm import score_scene

    scene = Scene.model_validate(nv.convert_metric_cache(standin_cache_v2(), "tok"))
    lanes = {lane.id: lane for lane in scene.lanes}
    assert (lanes["lane1"].on_route, lanes["lane2"].on_route, lanes["lc1"].on_route) == (True, False, True)
    assert (lanes["lane1"].kind, lanes["lc1"].kind) == ("lane", "lane_connector")
    assert [(tl.lane_id, tl.red) for tl in scene.traffic_lights] == [("lc1", [False, False] + [True] * 7)]
    assert "red_light_lc1" not in {a.id for a in scene.agents}
    assert (scene.log_name, scene.timestamp_us, scene.scene_type) == ("log-7", 1_600_000_000_000_000, "original")
    # History rows at -1.5, -1.0, -0.5 s: x = 8 t - 0.25 t^2 along the ego heading, v = 8 - 0.5 t.
    rows = np.asarray(scene.history.ego)
    assert np.allclose(rows[:, 0], [-1.5, -1.0, -0.5]) and np.allclose(rows[:, 1], [-12.5625, -8.25, -4.0625])
    assert np.allclose(rows[:, 2:4], 0, atol=1e-9) and np.allclose(rows[:, 4], [8.75, 8.5, 8.25])
    assert np.allclose(rows[:, 6], -0.5)
    assert np.allclose(scene.expert_array[:, 0], 7.5 * T8)  # the human, not PDM-Closed
    # The ego at 8 m/s reaches the red connector (x >= 30 - 4.049) within 4 s: TLC 0.
    r = score_scene(scene, scene.reference_array[None], version="v2", human_filter=False)
    assert r["tlc"][0] == 0.0


def test_link_frames_pairs_frames_of_one_log():
    frames = [{"token": "a", "log_name": "L", "timestamp_us": 0},
              {"token": "b", "log_name": "L", "timestamp_us": 500_000},
              {"token": "c", "log_name": "M", "timestamp_us": 1_000_000},
              {"token": "d", "log_name": "L", "timestamp_us": 1_060_000},
              {"token": "e", "log_name": "L", "timestamp_us": 1_500_000, "scene_type": "synthetic"}]
    assert [f.get("prev_token") for f in nv.link_frames(frames)] == [None, "a", None, None, None]


# A devkit Scene's fields that the converter reads (navsim/common/dataclasses.py, v1.1): frames
# with ``ego_status`` (``ego_pose`` in the map frame, ``ego_velocity``, ``ego_acceleration``,
# ``driving_command``) and ``annotations`` (``boxes`` [x, y, z, length, width, height, heading] in
# the frame's ego frame, ``track_tokens``); ``scene_metadata.num_history_frames``.


@dataclass
class DevkitEgoStatus:
    ego_pose: np.ndarray
    ego_velocity: np.ndarray
    ego_acceleration: np.ndarray
    driving_command: np.ndarray


@dataclass
class DevkitAnnotations:
    boxes: np.ndarray
    track_tokens: list


@dataclass
class DevkitFrame:
    ego_status: DevkitEgoStatus
    annotations: DevkitAnnotations


@dataclass
class DevkitMetadata:
    num_history_frames: int


@dataclass
class DevkitTrajectory:
    poses: np.ndarray


class DevkitScene:
    """The ego drove along the local x axis at 8 m/s (braking at 0.5 m/s^2 in the last frame's
    velocity), the car 15 m ahead in the left lane at 6 m/s."""

    def __init__(self):
        self.scene_metadata = DevkitMetadata(4)
        self.frames = []
        for i in range(4 + 8):
            t = (i - 3) * 0.5
            pose = np.asarray(to_global(8.0 * t, 0.0))
            car_local = np.array([15 + 6 * t - 8 * t, 3.5])  # the car in this frame's ego frame
            boxes = np.array([[*car_local, 0.8, 4.5, 1.9, 1.6, 0.0]])
            self.frames.append(DevkitFrame(
                DevkitEgoStatus(pose, np.array([8.0, 0.0]), np.array([-0.5 if t == 0 else 0.0, 0.0]), np.array([0, 1, 0, 0])),
                DevkitAnnotations(boxes, ["car"])))

    def get_future_trajectory(self, num_trajectory_frames=8):
        return DevkitTrajectory(np.stack([8 * T8, 0 * T8, 0 * T8], 1))


def test_convert_fills_the_history_from_a_devkit_scene():
    from laviplan.data.scenes import Scene, present_velocities

    d = nv.convert_metric_cache(standin_cache(), "tok", devkit_scene=DevkitScene())
    scene = Scene.model_validate(d)
    assert scene.command == "straight"
    ego = np.asarray(scene.history.ego)
    assert np.allclose(ego[:, :4], [[-1.5, -12, 0, 0], [-1.0, -8, 0, 0], [-0.5, -4, 0, 0], [0, 0, 0, 0]], atol=1e-9)
    assert np.allclose(ego[:, 4:], [[8, 0, 0, 0]] * 3 + [[8, 0, -0.5, 0]])
    car = np.asarray(scene.history.agents["car"])
    assert np.allclose(car, [[t, 15 + 6 * t, 3.5, 0.0] for t in (-1.5, -1.0, -0.5, 0.0)], atol=1e-9)
    # The present velocity of the car from its past: (15 - 12) / 0.5 = 6 m/s along x; the cache's
    # car pose at t=0 is (15, 3.5).
    v = present_velocities(scene)[[a.id for a in scene.agents].index("car")]
    assert np.allclose(v, [6.0, 0.0], atol=1e-9)
    assert "history" not in nv.convert_metric_cache(standin_cache(), "tok")  # a cache alone holds no past

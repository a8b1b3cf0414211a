"""Scene sampling: a scene's layout, work zone and driven path, objects, weather and palette."""

from __future__ import annotations

import numpy as np

from laviplan.data.synth.road.scene import (
    ARROW,
    BARRICADE,
    CONE,
    DRUM,
    SIGN,
    VEHICLE,
    WORKER,
    RoadObject,
    RoadScene,
)

__all__ = ["make_scene"]


def make_scene(rng: np.random.Generator, width: int, height: int, weather_p: float) -> RoadScene:
    """Sample one scene (layout, work zone, path, weather) from ``rng``."""
    n_lanes = int(rng.choice([2, 3, 4], p=[0.45, 0.4, 0.15]))
    ego = int(rng.integers(0, n_lanes))
    kind = rng.choice(["clear", "shoulder", "adjacent", "ego"], p=[0.22, 0.18, 0.22, 0.38])
    curv_kind = rng.choice(["straight", "gentle", "curve"], p=[0.5, 0.25, 0.25])
    if curv_kind == "straight":
        curvature = 0.0
    elif curv_kind == "gentle":
        curvature = float(rng.uniform(0.0008, 0.002) * rng.choice([-1, 1]))
    else:
        curvature = float(rng.uniform(0.004, 0.009) * rng.choice([-1, 1]))
    scene = RoadScene(
        width=width,
        height=height,
        n_lanes=n_lanes,
        lane_width=float(rng.uniform(3.2, 3.8)),
        ego_lane=ego,
        curvature=curvature,
        yaw=float(rng.normal(0, 0.01)),
        lateral=float(rng.normal(0, 0.15)),
        closed_lane=None,
        zone_start=float(rng.uniform(10, 22)),
        zone_end=0.0,
        target_lane=ego,
        shift_start=1e9,
        shift_end=1e9 + 1,
        path_far=float(rng.uniform(26, 40)),
    )
    scene.zone_end = scene.zone_start + float(rng.uniform(18, 45))
    if kind == "adjacent" and n_lanes > 1:
        scene.closed_lane = ego + (
            1 if ego == 0 else -1 if ego == n_lanes - 1 else int(rng.choice([-1, 1]))
        )
    elif kind == "ego":
        scene.closed_lane = ego
        options = [lane for lane in (ego - 1, ego + 1) if 0 <= lane < n_lanes]
        scene.target_lane = int(rng.choice(options))
        scene.shift_end = scene.zone_start - float(rng.uniform(0, 3))
        scene.shift_start = max(scene.z_near + 0.5, scene.shift_end - float(rng.uniform(8, 14)))
    _place_objects(scene, rng, shoulder_only=(kind == "shoulder"), clear=(kind == "clear"))
    if rng.random() < weather_p:
        scene.weather, scene.daytime = _weather(rng)
    scene.palette = _palette(rng)
    scene.seed_for_noise = int(rng.integers(0, 2**31 - 1))
    return scene


def _weather(rng: np.random.Generator) -> tuple[str, str]:
    return [
        ("rain", "day"),
        ("fog", "day"),
        ("clear", "night"),
        ("clear", "dusk"),
        ("rain", "night"),
    ][int(rng.choice(5, p=[0.25, 0.25, 0.25, 0.15, 0.1]))]


def _place_objects(
    scene: RoadScene, rng: np.random.Generator, shoulder_only: bool, clear: bool
) -> None:
    objs = scene.objects
    side = 1 if rng.random() < 0.5 else -1
    if clear:
        return
    if shoulder_only or scene.closed_lane is None:
        edge = scene.n_lanes if side > 0 else 0
        kind = rng.choice([CONE, DRUM])
        for z in np.arange(
            scene.zone_start, scene.zone_start + rng.uniform(15, 35), rng.uniform(3, 5)
        ):
            x = scene.boundary_x(edge, z) + side * 0.4
            objs.append(RoadObject(str(kind), float(x), float(z), None))
        if rng.random() < 0.5:
            z = scene.zone_start + rng.uniform(2, 10)
            objs.append(RoadObject(WORKER, float(scene.boundary_x(edge, z) + side * 1.2), float(z)))
        if rng.random() < 0.6:
            z = max(
                scene.zone_start - rng.uniform(4, 10), 9.0
            )  # not so near that it fills the view
            objs.append(RoadObject(SIGN, float(scene.boundary_x(edge, z) + side * 1.0), float(z)))
        return
    lane = scene.closed_lane
    # The open side of the closure: towards the lane the traffic uses.
    open_dir = scene.target_lane - lane if scene.target_lane != lane else scene.ego_lane - lane
    open_dir = int(np.sign(open_dir)) or 1
    channel = rng.choice([CONE, CONE, DRUM, BARRICADE])
    taper = float(rng.uniform(6, 12))
    step = float(rng.uniform(2.5, 4.0)) if channel != BARRICADE else float(rng.uniform(5, 8))
    for z in np.arange(scene.zone_start, scene.zone_end, step):
        t = min((z - scene.zone_start) / taper, 1.0)
        # The taper starts at the far edge of the lane and reaches the open edge.
        edge_far = scene.boundary_x(lane + (1 if open_dir < 0 else 0), z)
        edge_open = scene.boundary_x(lane + (1 if open_dir > 0 else 0), z)
        x = edge_far + t * (edge_open - edge_far) - open_dir * 0.35 * t
        objs.append(RoadObject(str(channel), float(x), float(z), lane))
    mid = lambda z: float(scene.lane_centre_x(lane, z))  # noqa: E731
    if rng.random() < 0.55:
        z = scene.zone_start + float(rng.uniform(8, 16))
        objs.append(RoadObject(VEHICLE, mid(z) - open_dir * 0.2, z, lane))
    for _ in range(int(rng.integers(0, 3))):
        z = scene.zone_start + float(rng.uniform(5, 20))
        objs.append(RoadObject(WORKER, mid(z) + float(rng.uniform(-0.8, 0.8)), z, lane))
    if rng.random() < 0.5:
        z = scene.zone_start + 1.5
        objs.append(RoadObject(ARROW, mid(z), z, lane, direction=open_dir))
    if rng.random() < 0.7:
        # Warning sign on the road edge at the closed side (traffic passes on the open side).
        road_edge, sgn = (0, -1) if open_dir > 0 else (scene.n_lanes, 1)
        z = max(scene.zone_start - float(rng.uniform(6, 14)), 9.0)
        objs.append(RoadObject(SIGN, float(scene.boundary_x(road_edge, z) + sgn * 1.0), z))


def _palette(rng: np.random.Generator) -> dict:
    j = lambda c, s=12: tuple(int(np.clip(v + rng.normal(0, s), 0, 255)) for v in c)  # noqa: E731
    return {
        "sky_top": j((205, 150, 95)),  # BGR
        "sky_low": j((235, 215, 190)),
        "ground": j(rng.choice([(70, 120, 95), (90, 130, 140), (85, 110, 120)]).tolist()),
        "road": j((95, 95, 98), 10),
        "edge_left": (40, 200, 230) if rng.random() < 0.5 else (235, 235, 235),
    }

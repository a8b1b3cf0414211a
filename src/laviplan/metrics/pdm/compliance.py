"""Map compliance: v1.1's drivable area (DAC) and v2's driving direction (DDC), traffic lights
(TLC) and lane keeping (LK), vectorised over trajectories and steps.

On-route lanes are the lanes with ``on_route: true``; a scene whose lanes carry no ``on_route``
at all (files written before the field existed) counts every lane as on route. Traffic lights
hold the red status of the lane (in NAVSIM a lane connector) they control at 0, 0.5, .., 4 s; a
status holds for the 5 simulation steps from its time on, and only lights of on-route lanes count.
"""

from __future__ import annotations

import numpy as np

from laviplan.metrics.geometry import polyline_within
from laviplan.metrics.pdm.constants import (
    DDC_BOUNDS,
    DDC_WINDOW,
    LANE_KEEPING_DEVIATION,
    LANE_KEEPING_STEPS,
    LIGHT_STEPS,
)
from laviplan.metrics.pdm.geometry import (
    all_inside_any,
    boxes_touch_polygon,
    in_intersection,
    inside_any,
    polygon_index,
    scene_cached,
)

__all__ = [
    "route_lane_indices",
    "off_road_steps",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "lane_keeping",
]


def route_lane_indices(scene) -> list[int]:
    """Indices of the on-route lanes of ``scene.lanes`` (every lane when none sets ``on_route``)."""
    flags = [getattr(lane, "on_route", None) for lane in scene.lanes]
    if all(f is None for f in flags):
        return list(range(len(flags)))
    return [i for i, f in enumerate(flags) if f]


def off_road_steps(scene, corners: np.ndarray) -> np.ndarray:
    """(K, T) bool: a corner of the ego box (K, T, 4, 2) lies in no drivable polygon (DAC's test)."""
    index = scene_cached(scene, "drivable", lambda s: polygon_index(s.drivable_polygons))
    return ~all_inside_any(index, corners)


def in_intersection_steps(scene, centers: np.ndarray) -> np.ndarray:
    """(K, T) bool: the box centre (K, T, 2+) strictly inside an intersection polygon."""
    return in_intersection(scene, centers[..., :2])


def driving_direction_compliance(scene, centers: np.ndarray, in_intersection: np.ndarray) -> np.ndarray:
    """DDC (K,): the box centre's travel over each step, counted at steps where the centre is in no
    on-route lane and not in an intersection, summed over windows of the current and the previous
    10 steps; the largest window sum gives 1 below 2 m, 0.5 below 6 m, else 0."""
    index = scene_cached(scene, "route_lanes",
                         lambda s: polygon_index([s.lane_polygons[i] for i in route_lane_indices(s)]))
    off_route = ~inside_any(index, centers[..., :2]) & ~in_intersection
    step = np.zeros(centers.shape[:2])
    step[:, 1:] = np.hypot(*np.diff(centers[..., :2], axis=1).transpose(2, 0, 1))
    step[~off_route] = 0.0
    csum = np.concatenate([np.zeros((len(step), 1)), np.cumsum(step, axis=1)], axis=1)
    t = np.arange(step.shape[1])
    window = csum[:, t + 1] - csum[:, np.maximum(t - DDC_WINDOW, 0)]
    worst = window.max(axis=1) if window.size else np.zeros(len(step))
    return np.where(worst < DDC_BOUNDS[0], 1.0, np.where(worst < DDC_BOUNDS[1], 0.5, 0.0))


def traffic_light_compliance(scene, corners: np.ndarray) -> np.ndarray:
    """TLC (K,): 0 when the ego box (K, T, 4, 2) touches the polygon of an on-route lane while its
    light is red, at any step (t = 0 included)."""
    k, n = corners.shape[:2]
    tlc = np.ones(k)
    lights = getattr(scene, "traffic_lights", None) or []
    if not lights or k == 0:
        return tlc
    on_route = set(route_lane_indices(scene))
    index = {lane.id: i for i, lane in enumerate(scene.lanes)}
    for light in lights:
        lane = index[light.lane_id]
        if lane not in on_route:
            continue
        red = np.asarray(light.red, dtype=bool)
        steps = np.nonzero(red[np.minimum(np.arange(n) // LIGHT_STEPS, len(red) - 1)])[0]
        if steps.size == 0:
            continue
        touch = boxes_touch_polygon(scene.lane_polygons[lane], corners[:, steps].reshape(-1, 4, 2))
        tlc[touch.reshape(k, len(steps)).any(axis=1)] = 0.0
    return tlc


def lane_keeping(scene, centers: np.ndarray, in_intersection: np.ndarray) -> np.ndarray:
    """LK (K,): 0 when the box centre is more than 0.5 m from the route centerline for 20
    consecutive steps; steps with the centre in an intersection neither count nor reset the run."""
    near = polyline_within(scene.route_array, centers[..., :2].reshape(-1, 2), LANE_KEEPING_DEVIATION)
    far = ~near.reshape(centers.shape[:2])
    counted = far & ~in_intersection
    reset = ~far & ~in_intersection
    run_total = np.cumsum(counted, axis=1)
    last_reset = np.maximum.accumulate(np.where(reset, run_total, 0), axis=1)
    run = run_total - last_reset
    return np.where((run >= LANE_KEEPING_STEPS).any(axis=1), 0.0, 1.0)

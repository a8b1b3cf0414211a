"""BEV scene pictures: drivable area, lanes, route, agents, the expert, predictions, collisions."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["draw_scene", "draw_scenes"]

_COLORS = {"vehicle": (70, 130, 230), "pedestrian": (230, 80, 80), "bicycle": (240, 160, 40), "static": (240, 210, 60)}


def draw_scene(scene, prediction=None, size: int = 512, meters: float = 80.0, simulate: bool = True) -> np.ndarray:
    """RGB uint8 (size, size, 3): the scene at t=0, the expert (green), the prediction (magenta,
    its simulated 41 states when ``simulate``), and, for the prediction, the ego box at its first
    at-fault collision (red outline) with the agents at that moment; the PDMS is written in the
    corner."""
    import cv2

    from laviplan.data.raster import world_to_pixels
    from laviplan.metrics.geometry import agent_states_at, box_corners
    from laviplan.metrics.pdms import CENTER_OFFSET, HALF_L, HALF_W, score_scene

    img = np.full((size, size, 3), 25, np.uint8)
    ego_row = 0.7

    def px(p):
        return np.round(world_to_pixels(np.asarray(p)[..., :2], size, meters, ego_row) * 4).astype(np.int32)

    aa, sh = cv2.LINE_AA, 2
    cv2.fillPoly(img, [px(p) for p in scene.drivable_area], (70, 70, 70), aa, sh)
    for lane in scene.lanes:
        cv2.polylines(img, [px(lane.polygon)], True, (120, 120, 120), 1, aa, sh)
    cv2.polylines(img, [px(scene.route_array)], False, (60, 110, 60), 2, aa, sh)

    def draw_agents(t, thickness=-1):
        if not scene.agents:
            return
        st = agent_states_at(scene.agent_poses, np.asarray([t]))[:, 0]
        for c, kind in zip(box_corners(st, scene.agent_sizes[:, 0] / 2, scene.agent_sizes[:, 1] / 2), scene.agent_types):
            cv2.fillPoly(img, [px(c)], _COLORS[kind], aa, sh) if thickness < 0 else cv2.polylines(
                img, [px(c)], True, _COLORS[kind], thickness, aa, sh)

    draw_agents(0.0)
    ego = box_corners(np.zeros(3), HALF_L, HALF_W, CENTER_OFFSET)
    cv2.fillPoly(img, [px(ego)], (255, 255, 255), aa, sh)
    exp = np.vstack([np.zeros((1, 3)), scene.expert_array])
    cv2.polylines(img, [px(exp)], False, (60, 220, 60), 2, aa, sh)
    label = ""
    if prediction is not None:
        r = score_scene(scene, np.asarray(prediction)[None], simulate=simulate, details=True)
        path = r["states"][0]
        cv2.polylines(img, [px(path)], False, (230, 60, 230), 2, aa, sh)
        for p in px(np.vstack([np.zeros((1, 3)), np.asarray(prediction)])):
            cv2.circle(img, (int(p[0]), int(p[1])), 12, (230, 60, 230), -1, aa, sh)
        step = int(r["collision_step"][0])
        if step >= 0:
            draw_agents(step * 0.1, thickness=2)
            box = box_corners(path[step], HALF_L, HALF_W, CENTER_OFFSET)
            cv2.polylines(img, [px(box)], True, (255, 40, 40), 2, aa, sh)
        label = " ".join(f"{k}={float(r[k][0]):.2f}" for k in ("nc", "dac", "ttc", "ep", "c", "pdms"))
    cv2.putText(img, scene.token[:40], (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (230, 230, 230), 1, aa)
    if label:
        cv2.putText(img, label, (6, size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (230, 230, 230), 1, aa)
    return img


def draw_scenes(scenes, out_dir: str | os.PathLike, predictions: dict | None = None, limit: int | None = None,
                size: int = 512, meters: float = 80.0) -> list[Path]:
    """Write ``<out_dir>/<token>.png`` for each scene (with its prediction when given)."""
    import cv2

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in list(scenes)[:limit]:
        img = draw_scene(s, None if predictions is None else predictions.get(s.token), size=size, meters=meters)
        p = out / f"{s.token}.png"
        cv2.imwrite(str(p), img[..., ::-1])
        paths.append(p)
    return paths

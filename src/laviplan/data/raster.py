"""The BEV raster of a scene: the advisor's image (``images/<token>.png`` of ``laviplan data
synth-bev``) and the picture the diffusion planner's encoder and the viewers draw on. A scene
(:class:`laviplan.data.scenes.Scene`) is drawn around the ego at t = 0, forward up, as three
separable channels (agents and red lights; map and route; the ego and the past), and
:func:`world_to_pixels` maps ego-frame metres to the raster's pixels for anything drawn over it.
"""

from __future__ import annotations

import numpy as np

from laviplan.data.scenes import Scene, red_lanes

__all__ = ["render_bev", "world_to_pixels", "TRAIL_SECONDS", "MIN_BOX_PIXELS"]

EGO_LENGTH_FRONT, EGO_LENGTH_REAR, EGO_WIDTH = 4.049, 1.127, 2.297
#: How far back :func:`render_bev` draws the history (s).
TRAIL_SECONDS = 2.0
#: The smallest side (pixels) :func:`render_bev` draws an agent's box with.
MIN_BOX_PIXELS = 2.0


def world_to_pixels(xy, size: int = 224, meters: float = 64.0, ego_row: float = 0.75):
    """Ego-frame metres (..., 2) -> pixel (col, row) floats of :func:`render_bev`'s raster.

    Forward (x) points up, left (y) points left; the ego rear axle sits at column ``size/2`` and
    row ``ego_row * size``.
    """
    xy = np.asarray(xy, dtype=np.float64)
    ppm = size / meters
    col = size / 2 - xy[..., 1] * ppm
    row = ego_row * size - xy[..., 0] * ppm
    return np.stack([col, row], axis=-1)


def render_bev(
    scene: Scene,
    size: int = 224,
    meters: float = 64.0,
    ego_row: float = 0.75,
    expert: bool = False,
    t: float = 0.0,
) -> np.ndarray:
    """Rasterise a scene around the ego: ``uint8`` array (size, size, 3), RGB.

    ``meters`` is the side of the square; forward is up, the ego rear axle at column ``size/2`` and
    row ``ego_row * size`` (so 0.75 shows 48 m ahead, 16 m behind). The channels are separable for
    an encoder and still readable by eye:

    - red: agents at time ``t`` (vehicles 255, bicycles 200, pedestrians 160, static objects 110;
      each side drawn at least ``MIN_BOX_PIXELS``), over the lanes whose traffic light is red at
      ``t`` (60);
    - green: drivable area 70, intersection boxes 110, lane boundaries 140, stop lines 200, route
      centerline 255;
    - blue: the ego box at t=0 255; the past boxes of the ego and the agents from ``history``
      back to ``TRAIL_SECONDS``, valued ``160 + 60 t`` (t = -1.5, -1.0, -0.5 s: 70, 100, 130), so a
      moving agent trails its past and a stopped one does not; with ``expert=True`` the expert's 8 poses as dots (150).
    """
    import cv2

    from laviplan.metrics.geometry import agent_states_at, box_corners

    img = np.zeros((size, size, 3), dtype=np.uint8)
    ppm = size / meters

    def px(pts):
        return np.round(world_to_pixels(pts, size, meters, ego_row) * 4).astype(np.int32)  # 2 fractional bits

    def fill(channel, polygons, value):
        cv2.fillPoly(channel, [px(np.asarray(p)) for p in polygons], value, lineType=cv2.LINE_AA, shift=2)

    g = np.zeros((size, size), np.uint8)
    fill(g, scene.drivable_area, 70)
    if scene.intersections:
        fill(g, scene.intersections, 110)
    for lane in scene.lanes:
        cv2.polylines(g, [px(np.asarray(lane.polygon))], True, 140, 1, lineType=cv2.LINE_AA, shift=2)
    if scene.stop_lines:
        fill(g, scene.stop_lines, 200)
    cv2.polylines(g, [px(scene.route_array)], False, 255, max(1, int(round(0.6 * ppm))), lineType=cv2.LINE_AA, shift=2)
    img[..., 1] = g

    r = np.zeros((size, size), np.uint8)
    red = set(red_lanes(scene, t))
    if red:
        fill(r, [lane.polygon for lane in scene.lanes if lane.id in red], 60)
    # Boxes are drawn at least MIN_BOX_PIXELS wide, so a pedestrian stays visible on a small raster.
    sizes = np.maximum(scene.agent_sizes, MIN_BOX_PIXELS / ppm) / 2
    if scene.agents:
        st = agent_states_at(scene.agent_poses, np.asarray([t]))[:, 0]
        corners = box_corners(st, sizes[:, 0], sizes[:, 1])
        value = {"vehicle": 255, "bicycle": 200, "pedestrian": 160, "static": 110}
        for c, kind in zip(corners, scene.agent_types):
            fill(r, [c], value[kind])
    img[..., 0] = r

    b = np.zeros((size, size), np.uint8)
    half_l = (EGO_LENGTH_FRONT + EGO_LENGTH_REAR) / 2
    ego_box = (half_l, EGO_WIDTH / 2, EGO_LENGTH_FRONT - half_l)
    if scene.history is not None:
        half = {a.id: (hl, hw, 0.0) for a, (hl, hw) in zip(scene.agents, sizes)}
        tracks = [(np.asarray(scene.history.ego)[:, :4], ego_box)] if scene.history.ego else []
        tracks += [(np.asarray(rows), half[k]) for k, rows in scene.history.agents.items() if rows and k in half]
        for rows, (hl, hw, off) in tracks:
            for row in rows:
                if -TRAIL_SECONDS - 1e-9 <= row[0] < -1e-9:  # older boxes darker, drawn first
                    fill(b, [box_corners(row[1:4], hl, hw, off)], int(round(160 + 60 * row[0])))
    fill(b, [box_corners(np.zeros(3), *ego_box)], 255)
    if expert:
        for p in px(scene.expert_array[:, :2]):
            cv2.circle(b, (int(p[0]), int(p[1])), max(4, int(4 * 0.5 * ppm)), 150, -1, lineType=cv2.LINE_AA, shift=2)
    img[..., 2] = b
    return img


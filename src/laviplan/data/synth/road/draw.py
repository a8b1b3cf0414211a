"""Drawing a scene with OpenCV: sky and ground, the road and its markings, each object kind,
then weather, lighting and sensor noise."""

from __future__ import annotations

import numpy as np

from laviplan.data.synth.road.scene import (
    _CAM_HEIGHT,
    ARROW,
    BARRICADE,
    CONE,
    DRUM,
    SIGN,
    VEHICLE,
    WORKER,
    RoadObject,
    RoadScene,
    _box,
)

__all__ = ["render_scene"]

_Z_FAR_DRAW = 150.0


def _lerp_rows(top, bottom, n: int) -> np.ndarray:
    t = np.linspace(0, 1, max(n, 1))[:, None]
    return np.asarray(top, float)[None] * (1 - t) + np.asarray(bottom, float)[None] * t


def _strip(scene: RoadScene, x_fn, z0: float, z1: float, half_w: float, n: int = 24) -> np.ndarray:
    z = np.geomspace(z0, z1, n)
    x = x_fn(z)
    ul, vl = scene.project(x - half_w, z)
    ur, vr = scene.project(x + half_w, z)
    pts = np.concatenate([np.stack([ul, vl], 1), np.stack([ur, vr], 1)[::-1]])
    return np.round(pts * 16).astype(np.int32)


def render_scene(scene: RoadScene) -> np.ndarray:
    """The scene as a BGR uint8 image (OpenCV)."""
    import cv2

    W, H = scene.width, scene.height
    pal = scene.palette
    hz = int(round(scene.horizon))
    img = np.empty((H, W, 3), np.float64)
    img[:hz] = _lerp_rows(pal["sky_top"], pal["sky_low"], hz)[:, None, :]
    ground_low = np.asarray(pal["ground"], float) * 1.1
    img[hz:] = _lerp_rows(np.asarray(pal["ground"], float) * 0.85, ground_low, H - hz)[:, None, :]
    img = img.astype(np.uint8)
    shift = 4  # fixed-point bits for sub-pixel anti-aliased drawing
    z0, z1 = scene.z_near * 0.6, _Z_FAR_DRAW
    # Road surface.
    road = _strip(
        scene,
        lambda z: (scene.boundary_x(0, z) + scene.boundary_x(scene.n_lanes, z)) / 2,
        z0,
        z1,
        scene.n_lanes * scene.lane_width / 2 + 0.3,
        n=48,
    )
    cv2.fillPoly(img, [road], pal["road"], cv2.LINE_AA, shift)
    # Closed lane: slightly different asphalt (patched surface).
    # Lane markings: solid edges, dashed separators.
    white = (225, 225, 225)
    for i in range(scene.n_lanes + 1):
        fn = lambda z, i=i: scene.boundary_x(i, z)  # noqa: E731
        if i in (0, scene.n_lanes):
            color = pal["edge_left"] if i == 0 else white
            cv2.fillPoly(img, [_strip(scene, fn, z0, z1, 0.08, 40)], color, cv2.LINE_AA, shift)
        else:
            for d0 in np.arange(2.0, 90.0, 9.0):
                cv2.fillPoly(
                    img, [_strip(scene, fn, d0, d0 + 3.0, 0.07, 4)], white, cv2.LINE_AA, shift
                )
    # Objects, far to near.
    for obj in sorted(scene.objects, key=lambda o: -o.z):
        _draw_object(img, scene, obj)
    return _atmosphere(img, scene)


#: Object colours (BGR).
_ORANGE, _WHITE, _BLACK, _YELLOW = (0, 110, 245), (240, 240, 240), (25, 25, 25), (0, 200, 245)


def _px(*xy):
    """Fixed-point (4 bits) pixel coordinates: one point as a tuple, several as a polygon."""
    arr = np.round(np.asarray(xy, float) * 16).astype(np.int32)
    return tuple(int(v) for v in arr[0]) if len(xy) == 1 else arr


def _draw_cone(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A cone: an orange trapezoid with a white band."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 0.4, 0.75)
    cx = (x0 + x1) / 2
    cv2.fillPoly(
        img,
        [_px((x0, y1), (x1, y1), (cx + (x1 - x0) * 0.08, y0), (cx - (x1 - x0) * 0.08, y0))],
        _ORANGE,
        aa,
        4,
    )
    ym = y0 + (y1 - y0) * 0.45
    hw = (x1 - x0) * 0.3
    cv2.fillPoly(
        img,
        [
            _px(
                (cx - hw, ym),
                (cx + hw, ym),
                (cx + hw * 0.8, ym - (y1 - y0) * 0.14),
                (cx - hw * 0.8, ym - (y1 - y0) * 0.14),
            )
        ],
        _WHITE,
        aa,
        4,
    )


def _draw_drum(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A drum: orange with two white bands."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 0.6, 1.0)
    cv2.rectangle(img, _px((x0, y0)), _px((x1, y1)), _ORANGE, -1, aa, 4)
    for f in (0.25, 0.6):
        ya, yb = y0 + (y1 - y0) * f, y0 + (y1 - y0) * (f + 0.15)
        cv2.rectangle(img, _px((x0, ya)), _px((x1, yb)), _WHITE, -1, aa, 4)


def _draw_barricade(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A barricade: two white boards with orange chevrons, on two legs."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 1.6, 1.1)
    h = y1 - y0
    for f in (0.05, 0.4):
        ya, yb = y0 + h * f, y0 + h * (f + 0.22)
        cv2.rectangle(img, _px((x0, ya)), _px((x1, yb)), _WHITE, -1, aa, 4)
        n = 4
        for k in range(n):
            xa = x0 + (x1 - x0) * k / n
            cv2.fillPoly(
                img,
                [
                    _px(
                        (xa, yb),
                        (xa + (x1 - x0) / (2 * n), ya),
                        (xa + (x1 - x0) / n, ya),
                        (xa + (x1 - x0) / (2 * n), yb),
                    )
                ],
                _ORANGE,
                aa,
                4,
            )
    for xl in (x0 + (x1 - x0) * 0.12, x1 - (x1 - x0) * 0.12):
        cv2.line(
            img, _px((xl, y0 + h * 0.6)), _px((xl, y1)), (60, 60, 60), max(1, int(h * 0.05)), aa, 4
        )


def _draw_sign(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A work-zone sign: an orange diamond with a black dot, on a post."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 0.9, 2.2)
    cx, s = (x0 + x1) / 2, (x1 - x0) / 2
    cv2.line(img, _px((cx, y0 + s)), _px((cx, y1)), (90, 90, 90), max(1, int(s * 0.15)), aa, 4)
    cy = y0 + s
    cv2.fillPoly(
        img, [_px((cx, cy - s), (cx + s, cy), (cx, cy + s), (cx - s, cy))], _ORANGE, aa, 4
    )
    cv2.circle(img, _px((cx, cy)), max(1, int(s * 0.25 * 16)), _BLACK, -1, aa, 4)


def _draw_arrow_board(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """An arrow board: a black panel on a post, its yellow arrow pointing to the open side."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 2.0, 2.4)
    h = y1 - y0
    cv2.rectangle(img, _px((x0, y0)), _px((x1, y0 + h * 0.55)), _BLACK, -1, aa, 4)
    cv2.line(
        img,
        _px(((x0 + x1) / 2, y0 + h * 0.55)),
        _px(((x0 + x1) / 2, y1)),
        (60, 60, 60),
        max(1, int(h * 0.05)),
        aa,
        4,
    )
    d = obj.direction or 1  # drawn from the world, never from the plan (where the ego later drives)
    ym, xa, xb = y0 + h * 0.27, x0 + (x1 - x0) * 0.2, x1 - (x1 - x0) * 0.2
    tip, tail = (xa, xb) if d < 0 else (xb, xa)
    cv2.line(img, _px((tail, ym)), _px((tip, ym)), _YELLOW, max(1, int(h * 0.07)), aa, 4)
    back = tip - d * (x1 - x0) * 0.15
    cv2.fillPoly(
        img, [_px((tip, ym), (back, ym - h * 0.12), (back, ym + h * 0.12))], _YELLOW, aa, 4
    )


def _draw_work_vehicle(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A work vehicle: a yellow body, a dark window, a white stripe, two wheels and an amber light."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 2.3, 2.6)
    h = y1 - y0
    cv2.rectangle(img, _px((x0, y0 + h * 0.1)), _px((x1, y1 - h * 0.12)), (30, 190, 235), -1, aa, 4)
    cv2.rectangle(
        img,
        _px((x0 + (x1 - x0) * 0.1, y0 + h * 0.18)),
        _px((x1 - (x1 - x0) * 0.1, y0 + h * 0.45)),
        (70, 50, 40),
        -1,
        aa,
        4,
    )
    cv2.rectangle(img, _px((x0, y1 - h * 0.3)), _px((x1, y1 - h * 0.22)), _WHITE, -1, aa, 4)
    for xw in (x0 + (x1 - x0) * 0.18, x1 - (x1 - x0) * 0.18):
        cv2.circle(img, _px((xw, y1 - h * 0.1)), max(1, int(h * 0.1 * 16)), _BLACK, -1, aa, 4)
    cv2.rectangle(
        img,
        _px(((x0 + x1) / 2 - h * 0.08, y0)),
        _px(((x0 + x1) / 2 + h * 0.08, y0 + h * 0.1)),
        (0, 160, 255),
        -1,
        aa,
        4,
    )


def _draw_worker(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    """A worker: trousers, a high-visibility vest with a reflective band, and a head."""
    import cv2

    aa = cv2.LINE_AA
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 0.5, 1.75)
    h, cx = y1 - y0, (x0 + x1) / 2
    cv2.rectangle(
        img,
        _px((cx - (x1 - x0) * 0.3, y0 + h * 0.55)),
        _px((cx + (x1 - x0) * 0.3, y1)),
        (80, 50, 40),
        -1,
        aa,
        4,
    )
    cv2.rectangle(
        img, _px((x0, y0 + h * 0.18)), _px((x1, y0 + h * 0.58)), (20, 230, 200), -1, aa, 4
    )
    cv2.circle(
        img, _px((cx, y0 + h * 0.09)), max(1, int(h * 0.09 * 16)), (90, 150, 200), -1, aa, 4
    )
    cv2.rectangle(
        img, _px((x0, y0 + h * 0.4)), _px((x1, y0 + h * 0.45)), (200, 200, 200), -1, aa, 4
    )


#: The drawing function of each object kind.
_DRAWERS = {
    CONE: _draw_cone,
    DRUM: _draw_drum,
    BARRICADE: _draw_barricade,
    SIGN: _draw_sign,
    ARROW: _draw_arrow_board,
    VEHICLE: _draw_work_vehicle,
    WORKER: _draw_worker,
}


def _draw_object(img: np.ndarray, scene: RoadScene, obj: RoadObject) -> None:
    draw = _DRAWERS.get(obj.kind)
    if draw is not None:
        draw(img, scene, obj)


def _atmosphere(img: np.ndarray, scene: RoadScene) -> np.ndarray:
    """Weather, lighting and sensor noise."""
    import cv2

    rng = np.random.default_rng(scene.seed_for_noise)
    H, W = img.shape[:2]
    out = img.astype(np.float32)
    rows = np.arange(H, dtype=np.float32)
    if scene.weather == "fog":
        dz = np.where(
            rows > scene.horizon + 0.5,
            scene.focal * _CAM_HEIGHT / np.maximum(rows - scene.horizon, 0.5),
            1e3,
        )
        keep = np.exp(-dz / rng.uniform(18, 35)).astype(np.float32)[:, None, None]
        out = out * keep + np.float32(rng.uniform(175, 205)) * (1 - keep)
    if scene.daytime in ("night", "dusk"):
        gain = 0.28 if scene.daytime == "night" else 0.6
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        beam = np.exp(-(((xx - W / 2) / (0.35 * W)) ** 2) - ((yy - H) / (0.45 * H)) ** 2)
        light = gain + (0.9 - gain) * beam * (yy > scene.horizon)
        out = out * light[..., None]
        if scene.daytime == "dusk":
            out[..., 2] *= 1.15
        for obj in scene.objects:  # amber lights stay bright
            if obj.kind in (VEHICLE, ARROW):
                x0, y0, x1, y1 = _box(scene, obj.x, obj.z, 2.0, 2.5)
                c = (int((x0 + x1) / 2), int(y0))
                r = max(1, int((x1 - x0) * 0.12))
                cv2.circle(out, c, r, (60, 180, 255), -1, cv2.LINE_AA)
    if scene.weather == "rain":
        out *= 0.85
        layer = np.zeros((H, W), np.float32)
        n = int(W * H / 180)
        xs, ys = rng.uniform(0, W, n), rng.uniform(0, H, n)
        ln = rng.uniform(4, 10, n) * H / 192
        for x, y, length in zip(xs, ys, ln):
            cv2.line(
                layer,
                (int(x), int(y)),
                (int(x - 0.25 * length), int(y + length)),
                1.0,
                1,
                cv2.LINE_AA,
            )
        out = out * (1 - 0.35 * layer[..., None]) + 200 * 0.35 * layer[..., None]
        out = cv2.GaussianBlur(out, (3, 3), 0)
    out += rng.normal(0, 3.0, out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)

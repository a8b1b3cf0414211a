"""The scene model of synth-road: the pinhole camera, the road's lanes and path, the objects.

A forward camera at 1.6 m over a flat road, horizon at 36 % of the height. :class:`RoadScene`
holds one scene (lanes, curvature, closure, the driven path, objects, weather) and its geometry:
lane boundaries and centres, the path, the projection to pixels, and an upright object's box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from laviplan.data.roadwork import resample_polyline

__all__ = ["RoadObject", "RoadScene", "CONE", "DRUM", "BARRICADE", "SIGN", "ARROW", "VEHICLE", "WORKER"]

# Camera model (fractions of the image, metres).
_FOCAL_FRAC = 0.75  # focal length / width (67 degree horizontal field of view)
_HORIZON_FRAC = 0.36  # horizon row / height
_CAM_HEIGHT = 1.6

# Category names as in ROADWork's object classes.
CONE, DRUM, BARRICADE, SIGN, ARROW, VEHICLE, WORKER = (
    "Cone",
    "Drum",
    "Barricade",
    "TTC Sign",
    "Arrow Board",
    "Work Vehicle",
    "Worker",
)


@dataclass
class RoadObject:
    kind: str
    x: float  # lateral, metres, + right
    z: float  # forward, metres
    lane: int | None = None  # lane index it stands in (None: shoulder)
    direction: int = 0  # an arrow board's arrow: -1 left, +1 right (the open side, a fact of the world)


@dataclass
class RoadScene:
    """Everything needed to render one scene and write its annotation."""

    width: int
    height: int
    n_lanes: int
    lane_width: float
    ego_lane: int
    curvature: float  # 1/m, + curves right
    yaw: float  # rad, small camera heading offset, + right
    lateral: float  # m, ego offset from its lane centre, + right
    closed_lane: int | None
    zone_start: float
    zone_end: float
    target_lane: int
    shift_start: float
    shift_end: float
    path_far: float
    objects: list[RoadObject] = field(default_factory=list)
    weather: str = "clear"  # clear | rain | fog
    daytime: str = "day"  # day | dusk | night
    palette: dict = field(default_factory=dict)
    seed_for_noise: int = 0

    # --- geometry -------------------------------------------------------------------------
    @property
    def focal(self) -> float:
        return _FOCAL_FRAC * self.width

    @property
    def horizon(self) -> float:
        return _HORIZON_FRAC * self.height

    @property
    def z_near(self) -> float:
        """Distance of the ground point on the bottom pixel row."""
        return self.focal * _CAM_HEIGHT / (self.height - 1 - self.horizon)

    def road_x(self, z):
        """Lateral position (camera frame) of the ego lane's centre at distance ``z``."""
        z = np.asarray(z, dtype=np.float64)
        return 0.5 * self.curvature * z**2 - self.yaw * z - self.lateral

    def boundary_x(self, i: int, z):
        """Lateral position of lane boundary ``i`` (0 = left road edge)."""
        return self.road_x(z) + (i - self.ego_lane - 0.5) * self.lane_width

    def lane_centre_x(self, lane: float, z):
        return self.road_x(z) + (lane - self.ego_lane) * self.lane_width

    def path_x(self, z):
        """The driven path: ego lane centre, shifted into the target lane over the shift window."""
        z = np.asarray(z, dtype=np.float64)
        t = np.clip((z - self.shift_start) / max(self.shift_end - self.shift_start, 1e-6), 0, 1)
        s = t * t * (3 - 2 * t)  # smoothstep
        lane = self.ego_lane + s * (self.target_lane - self.ego_lane)
        # The car starts at the camera position and settles onto the lane centre.
        settle = np.exp(-np.maximum(z - self.z_near, 0) / 6.0)
        return self.lane_centre_x(lane, z) + settle * (
            0.0 - self.lane_centre_x(self.ego_lane, self.z_near)
        )

    def project(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        u = self.width / 2 + self.focal * x / z
        v = self.horizon + self.focal * _CAM_HEIGHT / z
        return u, v

    def trajectory(self, num_points: int) -> np.ndarray:
        """Ground-truth path in pixels, near-to-far, equally spaced by image arc length."""
        z = np.linspace(self.z_near, self.path_far, 400)
        u, v = self.project(self.path_x(z), z)
        return resample_polyline(np.stack([u, v], 1), num_points)

    @property
    def shift(self) -> int:
        return int(np.sign(self.target_lane - self.ego_lane))


def _box(
    scene: RoadScene, x: float, z: float, w: float, h: float
) -> tuple[float, float, float, float]:
    """Pixel box (x0, y0, x1, y1) of an upright object of width w, height h standing at (x, z)."""
    u, v = scene.project(x, z)
    s = scene.focal / z
    return float(u - w * s / 2), float(v - h * s), float(u + w * s / 2), float(v)

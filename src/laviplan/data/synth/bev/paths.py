"""The common ground of synth-bev: the time grids (0.1 s steps, NAVSIM's history frames at
-1.5 .. 0 s, the follow-up frames 0.5 s apart), the lane width, the picture's window, and
:class:`Path2D`, the dense polyline with arc length that every lane, route and drive runs along,
with the frame changes a later frame of the drive needs (:func:`_into`, :func:`_out_of`) and the
odometry of a car driving a path (:func:`_odometry`: pose, velocity and acceleration in its own
frame). Everything else in the package builds on this module.
"""

from __future__ import annotations

import math

import numpy as np

from laviplan.data.scenes import N_AGENT_POSES
from laviplan.metrics.geometry import polyline_project, wrap_angle

LANE_W = 3.5
DT = 0.1
T_AGENT = np.arange(N_AGENT_POSES) * DT
DS = 0.5  # path sampling (m)
#: The history frames (s), as NAVSIM's: the present and 1.5 s back at 2 Hz.
HISTORY_T = (-1.5, -1.0, -0.5, 0.0)
N_PAST = len(HISTORY_T) - 1
#: Follow-up frames of one drive (``synth_bev(follow_up_frames=K)``): 0.5 s apart, at most 8 (4 s).
FRAME_DT, MAX_FOLLOW_UP = 0.5, 8
FRAME_STEPS = int(round(FRAME_DT / DT))
#: Times of an agent's track: the history frames before t=0, then 0.1 s steps over the scene's 41
#: poses and on for the follow-up frames (a frame k reads the track from t = 0.5 k on).
T_TRACK = np.concatenate([HISTORY_T[:-1], np.arange(N_AGENT_POSES + FRAME_STEPS * MAX_FOLLOW_UP) * DT])
#: Speed limits of the map (km/h) by layout kind; the expert's desired speed is the limit.
SPEED_LIMITS_KMH = {"road": (30, 40, 50, 60), "intersection": (30, 40, 50)}
#: The picture's window in the ego frame (m): behind, ahead, to each side (``synth_bev``'s default
#: 64 m square, 48 m ahead). The QA names only what lies in it.
VIEW = (-16.0, 48.0, 32.0)


class Path2D:
    """A dense polyline with arc length; ``at(s)`` gives points and headings (clamped ends)."""

    def __init__(self, pts: np.ndarray):
        self.pts = np.asarray(pts, dtype=np.float64)
        seg = np.hypot(*np.diff(self.pts, axis=0).T)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        d = np.diff(self.pts, axis=0)
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self.h = np.append(h, h[-1])
        self.length = float(self.cum[-1])

    def at(self, s):
        s = np.asarray(s, dtype=np.float64)
        x = np.interp(s, self.cum, self.pts[:, 0])
        y = np.interp(s, self.cum, self.pts[:, 1])
        h = np.interp(s, self.cum, self.h)
        # Linear extension past either end along the end headings.
        over = np.clip(s - self.cum[-1], 0, None)
        under = np.clip(s, None, 0.0)
        x = x + over * np.cos(self.h[-1]) + under * np.cos(self.h[0])
        y = y + over * np.sin(self.h[-1]) + under * np.sin(self.h[0])
        return x, y, h

    def offset(self, o) -> np.ndarray:
        """Points shifted by ``o`` (scalar or per point) to the left of the direction of travel."""
        n = np.stack([-np.sin(self.h), np.cos(self.h)], 1)
        return self.pts + np.asarray(o, dtype=np.float64).reshape(-1, 1) * n

    def polygon(self, left: float, right: float) -> np.ndarray:
        """Band between lateral offsets ``right`` < ``left`` as a polygon ring."""
        return np.vstack([self.offset(left), self.offset(right)[::-1]])

    def moved(self, pose) -> Path2D:
        """The same path in the frame of ``pose`` (x, y, heading in this path's frame)."""
        out = Path2D.__new__(Path2D)
        out.pts, out.h = _into(pose, self.pts), self.h - pose[2]
        out.cum, out.length = self.cum, self.length
        return out


def _into(pose, pts) -> np.ndarray:
    """Points (..., 2), or poses (..., 3), re-expressed in the frame of ``pose`` = (x, y, heading)
    given in their frame (a later frame of the drive: x forward from ``pose``, y to its left)."""
    pts = np.array(pts, dtype=np.float64)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = pts[..., 0] - pose[0], pts[..., 1] - pose[1]
    pts[..., 0], pts[..., 1] = c * dx + s * dy, -s * dx + c * dy
    if pts.shape[-1] == 3:
        pts[..., 2] = wrap_angle(pts[..., 2] - pose[2])
    return pts


def _out_of(pose, local) -> np.ndarray:
    """Poses (..., 3) given in the frame of ``pose`` back in the frame ``pose`` is given in."""
    local = np.array(local, dtype=np.float64)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x, y = local[..., 0].copy(), local[..., 1].copy()
    local[..., 0], local[..., 1] = pose[0] + c * x - s * y, pose[1] + s * x + c * y
    local[..., 2] = wrap_angle(local[..., 2] + pose[2])
    return local


def _road_reference(d0: float, curvature: float, back: float = 40.0, ahead: float = 160.0) -> Path2D:
    """Ego-lane centreline through the origin (heading 0): straight to ``d0``, then an arc."""
    s = np.arange(-back, ahead + DS / 2, DS)
    h = curvature * np.clip(s - d0, 0, None)
    hm = (h[1:] + h[:-1]) / 2
    x = np.concatenate([[0.0], np.cumsum(np.cos(hm) * DS)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(hm) * DS)])
    i0 = int(round(back / DS))
    return Path2D(np.stack([x - x[i0], y - y[i0]], 1))


def _shift(path: Path2D, s_origin: float) -> float:
    """Arc length of the ego (origin) on ``path``."""
    return float(polyline_project(path.pts, np.zeros((1, 2)))[0])


def _curvature(path: Path2D, arc) -> np.ndarray:
    return np.interp(arc, path.cum, np.gradient(path.h, path.cum))


def _odometry(path: Path2D, arc, v, a) -> np.ndarray:
    """(n, 7) states ``[x, y, heading, vx, vy, ax, ay]`` of a car on ``path`` at arcs ``arc`` with
    speeds ``v`` and accelerations ``a``; velocity and acceleration in its own frame, as odometry
    measures them (no side slip; the lateral acceleration ``v^2 kappa`` of the path's curvature)."""
    x, y, h = path.at(arc)
    return np.stack([x, y, wrap_angle(h), v, np.zeros_like(v), a, v * v * _curvature(path, arc)], 1)

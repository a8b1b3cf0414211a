"""The two drivers of a synth-bev scene and what they mean to do. :class:`Intent` (desired
speed, lane change, stopping) is read off the world by :func:`expert_intent`. The rule-based
reference planner (:func:`_drive`) and the logged human-like driver (:func:`_human_drive`, a
:class:`Driver` drawn by :func:`draw_driver`) share one car-following loop
(:func:`_car_following`: IDM from the present state, jerk-limited, curvature caps, obstacles as
seen a reaction time earlier) along their paths (:func:`_expert_path`, :func:`_human_path`), with
the agents projected onto the path by :func:`_obstacles`. The perceived teacher
(:mod:`laviplan.data.teacher`) drives with the same pieces: the lane change's cosine blend
(:func:`_lane_blend`, :func:`_lane_change_length`) and the stop line as an obstacle
(:func:`_with_stop_line`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from laviplan.data.scenes import N_AGENT_POSES
from laviplan.data.synth.bev.agents import _Agent
from laviplan.data.synth.bev.layout import _Layout
from laviplan.data.synth.bev.paths import DT, LANE_W, Path2D, _odometry, _shift
from laviplan.data.synth.bev.world import _World
from laviplan.metrics.geometry import polyline_project, wrap_angle
from laviplan.metrics.pdms import FRONT as EGO_FRONT
from laviplan.metrics.pdms import HALF_W as EGO_HALF_W


@dataclass(frozen=True)
class Intent:
    """What the expert means to do: its desired speed, whether it changes lanes (``change`` +1
    left, -1 right, 0 no) and how, and whether it stops at the stop line.

    :func:`expert_intent` reads it off the world (the speed limit, a blocker with a free lane
    beside it, a red light), so the picture and the prompt show its cause; a test may set it to
    anything else, which changes the expert's future and nothing a model reads.
    """

    desired_speed: float
    change: int = 0
    stop: bool = False
    change_start: float = 1.5  # m ahead of the ego
    change_length: float = 20.0  # m
    driver: Driver | None = None  # the logged human driver (None: the log is the rule-based planner)


@dataclass(frozen=True)
class Driver:
    """The logged human driver of a scene (:func:`draw_driver`; one per drive): a preferred speed
    (a share of the speed limit), a preferred time gap and standstill gap, comfort limits on
    acceleration, braking and jerk, a reaction delay (at t it sees the others as they were at
    t - ``reaction``, at most the present), and an imperfect lane centring (a drift ``lane_bias`` m to the left plus a sway of
    ``sway`` m over ``sway_wavelength`` m, both growing in over the first 15 m from the lane
    centre it drove in the past). A lane change starts ``change_delay`` m later than the rule-based
    planner's and is ``change_stretch`` times as long."""

    speed_factor: float
    headway: float
    min_gap: float
    a_max: float
    b_cmf: float
    jerk: float
    reaction: float
    lane_bias: float
    sway: float
    sway_wavelength: float
    sway_phase: float
    change_delay: float
    change_stretch: float


#: The ranges :func:`draw_driver` draws each parameter of :class:`Driver` from (uniform), set on
#: the calibration seed (``laviplan data synth-bev --seed 100``, see the data card).
DRIVER_RANGES: dict[str, tuple[float, float]] = {
    "speed_factor": (0.65, 0.92), "headway": (1.5, 2.5), "min_gap": (4.0, 7.0), "a_max": (0.7, 1.3),
    "b_cmf": (1.6, 2.4), "jerk": (2.5, 4.0), "reaction": (0.3, 0.8), "lane_bias": (-0.2, 0.2),
    "sway": (0.03, 0.15), "sway_wavelength": (60.0, 120.0), "sway_phase": (0.0, 2 * math.pi),
    "change_delay": (0.0, 2.0), "change_stretch": (1.0, 1.15),
}


def draw_driver(rng: np.random.Generator) -> Driver:
    """A human driver, its parameters drawn from :data:`DRIVER_RANGES` in their order."""
    return Driver(**{k: float(rng.uniform(*r)) for k, r in DRIVER_RANGES.items()})


def expert_intent(world: _World, rng: np.random.Generator) -> Intent:
    """The expert's intent, read off the world: the desired speed is the speed limit (within 3 %),
    a blocker is passed in the free lane beside it, a red light is stopped for."""
    return Intent(
        desired_speed=world.speed_limit * float(rng.uniform(0.97, 1.03)),
        change=world.pass_side,
        stop=bool(world.red),
        change_start=float(rng.uniform(0, 3)),
        change_length=_lane_change_length(world.v0),
    )


def _lane_change_length(v0: float) -> float:
    """How long (m) the rule-based planner takes to change lanes from the present speed ``v0``
    (m/s): 2.2 s at ``v0`` (at least 4 m/s), within 9 .. 30 m."""
    return float(np.clip(max(v0, 4.0) * 2.2, 9, 30))


def _lane_blend(base: Path2D, side: int, u: np.ndarray, length: float) -> Path2D:
    """``base`` moved into its neighbour lane (``side`` +1 left, -1 right) with a cosine blend
    over ``length`` m; ``u`` (per point of ``base``) is the arc from where the change starts."""
    w = np.clip(u / length, 0, 1)
    o = side * LANE_W * (1 - np.cos(np.pi * w)) / 2
    return Path2D(base.offset(o))


def _with_stop_line(obst_s: np.ndarray, obst_active: np.ndarray, s_line: float) -> tuple[np.ndarray, np.ndarray]:
    """The obstacles of :func:`_obstacles` with a stop line at arc ``s_line`` added as a stopped
    obstacle for the whole horizon (what a driver stopping for a red light follows)."""
    return (np.vstack([obst_s, np.full((1, N_AGENT_POSES), s_line)]),
            np.vstack([obst_active, np.ones((1, N_AGENT_POSES), bool)]))


def _lane_change_path(lay: _Layout, side: int, s_start: float, length: float) -> Path2D:
    """From the ego lane to the neighbour (``side`` +1 left, -1 right) with a cosine blend."""
    base = lay.lane_paths[0]
    s = base.cum - _shift(base, 0)
    return _lane_blend(base, side, s - s_start, length)


def _speed_limit_profile(path: Path2D, s_ego: float, v_max: float, a_lat: float = 2.5, b: float = 1.5):
    """Speed cap along the path from curvature, as a braking envelope (arc grid, caps)."""
    s = path.cum
    k = np.abs(np.gradient(path.h, s, edge_order=1)) if len(s) > 2 else np.zeros_like(s)
    k = np.convolve(k, np.ones(5) / 5, mode="same")
    cap = np.minimum(v_max, np.sqrt(a_lat / np.maximum(k, 1e-6)))
    return s, cap


def _car_following(path: Path2D, v0: float, a0: float, v_des: float, obst_s: np.ndarray, obst_active: np.ndarray, *,
                   a_max: float, b_cmf: float, s_min: float, t_head: float, j_max: float, b_max: float,
                   a_lat: float, env_brake: float, settle_gap: float, settle_tau: float, delay: int = 0):
    """IDM along ``path`` from the origin at speed ``v0`` and acceleration ``a0`` (the present
    state, from the past); obstacles: arc of their rear end (N, 41), active mask. At step t the
    driver sees the others as they were ``delay`` steps earlier (as at t = 0 while t is shorter),
    its own speed as it is; nothing after step t reaches the acceleration chosen at t. The
    acceleration moves from ``a0`` at most ``j_max`` m/s^3, from the first step on.

    Returns s(t), v(t) and the acceleration (41,) at t = 0, 0.1, .., 4 s, the acceleration at
    step t being the one applied over the step before it (``a0`` at t = 0), as odometry measures it.
    """
    s_ego0 = _shift(path, 0)
    grid, cap = _speed_limit_profile(path, s_ego0, v_des, a_lat=a_lat)
    s, v, a = s_ego0, v0, a0
    ss, vv, aa = [s], [v], [a]
    for t in range(N_AGENT_POSES):
        # Desired speed: curvature caps ahead, reachable with comfortable braking.
        ahead = grid >= s
        env = np.sqrt(cap[ahead] ** 2 + 2 * env_brake * np.clip(grid[ahead] - s - 3.0, 0, None))
        vd = max(0.3, min(v_des, float(env.min()) if env.size else v_des))
        acc = a_max * (1 - (v / vd) ** 4)
        if obst_s.size:
            seen = max(0, t - delay)  # the others as they were one reaction time ago (at most the present)
            gaps = obst_s[:, seen] - (s + EGO_FRONT)
            act = obst_active[:, seen] & (gaps > -2.0)
            if act.any():
                i = int(np.argmin(np.where(act, gaps, np.inf)))
                gap = max(float(gaps[i]), 0.1)
                v_l = 0.0 if seen == 0 else max(0.0, (obst_s[i, seen] - obst_s[i, seen - 1]) / DT)
                s_star = s_min + max(0.0, v * t_head + v * (v - v_l) / (2 * math.sqrt(a_max * b_cmf)))
                acc = a_max * (1 - (v / vd) ** 4 - (s_star / gap) ** 2)
                if gap < s_min + settle_gap and v < 1.5:  # creeping up to a standstill: settle it
                    acc = min(acc, -v / settle_tau)
        acc = float(np.clip(acc, -b_max, a_max))
        a = a + float(np.clip(acc - a, -j_max * DT, j_max * DT))
        if v <= 0.0 and a < 0:
            a = 0.0
        if t == N_AGENT_POSES - 1:
            break
        v_new = max(0.0, v + a * DT)
        s += (v + v_new) / 2 * DT
        v = v_new
        ss.append(s)
        vv.append(v)
        aa.append(a)
    return np.asarray(ss), np.asarray(vv), np.asarray(aa)


def _drive(path: Path2D, v0: float, a0: float, v_des: float, obst_s: np.ndarray, obst_active: np.ndarray):
    """The rule-based planner (the scene's reference): :func:`_car_following` with its own fixed
    limits and no reaction delay."""
    return _car_following(path, v0, a0, v_des, obst_s, obst_active, a_max=1.6, b_cmf=2.0, s_min=3.0, t_head=1.2,
                          j_max=3.0, b_max=3.8, a_lat=2.5, env_brake=1.2, settle_gap=1.5, settle_tau=0.6)


def _human_drive(path: Path2D, v0: float, a0: float, v_limit: float, driver: Driver, obst_s: np.ndarray,
                 obst_active: np.ndarray):
    """The logged human driver (:class:`Driver`) along ``path``: :func:`_car_following` with the
    driver's own preferred speed, gaps and comfort limits, and its reaction delay.

    Returns s(t), v(t) and the acceleration (41,), as :func:`_drive`.
    """
    return _car_following(path, v0, a0, max(driver.speed_factor * v_limit, 2.0), obst_s, obst_active,
                          a_max=driver.a_max, b_cmf=driver.b_cmf, s_min=driver.min_gap, t_head=driver.headway,
                          j_max=driver.jerk, b_max=4.5, a_lat=2.0, env_brake=1.0, settle_gap=1.0, settle_tau=0.8,
                          delay=int(round(driver.reaction / DT)))


def _human_path(world: _World, intent: Intent, token: str) -> Path2D:
    """The logged driver's path in the world's first frame: the rule-based planner's (its lane, or
    the lane change started later and stretched by the driver) with the driver's lane-centring
    drift and sway, which grow in from 0 at the ego over 15 m."""
    d = intent.driver
    if intent.change:
        intent = dataclasses.replace(intent, change_start=intent.change_start + d.change_delay,
                                     change_length=intent.change_length * d.change_stretch)
    path = _expert_path(world, intent, token)
    u = path.cum - _shift(path, 0)
    ramp = np.clip(u / 15.0, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    wave = d.sway * (np.sin(2 * np.pi * u / d.sway_wavelength + d.sway_phase) - np.sin(d.sway_phase))
    out = Path2D(path.offset((d.lane_bias + wave) * ramp))
    return out


def _obstacles(path: Path2D, agents: list[_Agent]):
    """Project agents onto the ego path: arc of the agent's near end and 'in corridor' masks."""
    if not agents:
        return np.zeros((0, N_AGENT_POSES)), np.zeros((0, N_AGENT_POSES), bool)
    P = np.stack([a.poses for a in agents])  # (N, 41, 3)
    flat = P[..., :2].reshape(-1, 2)
    s = polyline_project(path.pts, flat).reshape(len(agents), -1)
    x, y, h = path.at(s)
    lat = (-(np.sin(h)) * (P[..., 0] - x) + np.cos(h) * (P[..., 1] - y))
    rel = wrap_angle(P[..., 2] - h)
    L = np.array([a.length for a in agents])[:, None]
    W = np.array([a.width for a in agents])[:, None]
    half_along = np.abs(np.cos(rel)) * L / 2 + np.abs(np.sin(rel)) * W / 2
    half_lat = np.abs(np.sin(rel)) * L / 2 + np.abs(np.cos(rel)) * W / 2
    margin = np.array([1.6 if a.type == "pedestrian" else 0.4 for a in agents])[:, None]
    active = np.abs(lat) < EGO_HALF_W + half_lat + margin
    # A pedestrian walking towards the corridor counts as soon as it is within 4 m of it.
    for i, a in enumerate(agents):
        if a.type == "pedestrian":
            active[i] |= np.abs(lat[i]) < EGO_HALF_W + 4.0
    return s - half_along, active


def _expert_path(world: _World, intent: Intent, token: str) -> Path2D:
    """The expert's path in the world's first frame: its lane (the route), or the lane change."""
    lay = world.lay
    if not intent.change:
        return lay.ego_path
    if intent.change not in lay.lane_paths:
        raise ValueError(f"intent.change={intent.change}: scene {token} has no lane on that side")
    return _lane_change_path(lay, intent.change, intent.change_start, intent.change_length)


@dataclass
class _Plan:
    """The expert's drive in one frame along ``path`` (in that frame): arc, speed and acceleration
    (as odometry measures it) at t = 0, 0.1, .., 4 s."""

    path: Path2D
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def states(self) -> np.ndarray:
        """(41, 7) states ``[x, y, heading, vx, vy, ax, ay]`` (:func:`_odometry`)."""
        return _odometry(self.path, self.s, self.v, self.a)

"""Rewards for the diffusion trajectory head of Driving with Advice. Pure numpy: no torch import.

The head is refined by GRPO on ``w1 r_align + w2 r_safe + w3 r_smooth`` (+ an optional PDMS
term). Unlike the text rewards of :mod:`laviplan.rewards.trajectory`, these score *arrays*: a group
of K candidate trajectories ``(K, 8, 3)`` (x, y, heading at 0.5 s, ego frame) of one scene, so they
do not take trl's ``completions`` signature and live in their own table
(:data:`TRAJECTORY_REWARDS`, ``name -> f(scene, trajectories, advice, **params) -> (K,)``).

- :func:`alignment_reward` (r_align): 1 if the primitive of x0 equals the advice, else 0 (or, with
  ``softness`` > 0, a logistic of how far x0 lies inside the advice's region); read
  against the scene's route (:func:`laviplan.actions.classify_on_route`) when the scene is at hand
  (:func:`scene_alignment_reward`), as the labels are, and from the poses alone when it is not.
- :func:`safety_reward` (r_safe): minus the share of time steps at which the ego box overlaps an
  agent box; :func:`scene_safety_reward` gets the overlaps from the PDM scorer's own geometry
  (``laviplan.metrics.pdms.collision_overlap`` on the trajectory interpolated to 0.1 s, t = 0.1 .. 4 s;
  raw occupancy overlap, no at-fault rules).
- :func:`scene_pdms_reward`: the PDM score. It and :func:`scene_safety_reward` score a candidate
  that is not (8, 3) or holds NaN or inf as a failure (PDMS 0, r_safe -1) and never raise for it.
- :func:`smoothness_reward` (r_smooth): minus the mean jerk magnitude over a jerk scale.
- :class:`SceneRewarder`: the weighted sum of these over the groups of trajectories of a GRPO step
  (scene indices and their trajectories in, the totals and each component out), what the head's
  GRPO loop (:mod:`laviplan.train.diffusion.grpo`) calls.

>>> import numpy as np
>>> t = np.arange(1, 9) * 0.5
>>> straight = np.stack([10 * t, 0 * t, 0 * t], 1)[None]       # 10 m/s, no jerk
>>> smoothness_reward(straight, v0=[10.0, 0.0]).tolist()
[-0.0]
>>> from laviplan.actions import parse_action
>>> alignment_reward(straight, parse_action("<Straight, Keep>"), v0=10.0).tolist()
[1.0]
>>> safety_reward(np.array([[0.0, 0.0, 0.3, 1.2]])).tolist()
[-0.5]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from laviplan.actions import Action, ClassifyRules, action_margin, classify_on_route, classify_trajectory, parse_action

__all__ = [
    "alignment_reward",
    "safety_reward",
    "smoothness_reward",
    "trajectory_jerk",
    "scene_alignment_reward",
    "scene_safety_reward",
    "scene_smoothness_reward",
    "scene_pdms_reward",
    "scenes_pdms_reward",
    "TRAJECTORY_REWARDS",
    "get_trajectory_reward",
    "scene_speed",
    "RewardFn",
    "SceneRewarder",
]

#: NAVSIM's comfort bound on |jerk| (m/s^3), the default scale of r_smooth.
NAVSIM_MAX_JERK = 8.37


def _as_batch(trajectories) -> np.ndarray:
    p = np.asarray(trajectories, dtype=np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[-1] not in (2, 3) or p.shape[1] < 1:
        raise ValueError(f"trajectories must be (K, N, 3) or (K, N, 2), got shape {p.shape}")
    return p


def _as_action(advice) -> Action:
    if isinstance(advice, Action):
        return advice
    action = parse_action(advice)
    if action is None:
        raise ValueError(f"advice {advice!r} is not a primitive like '<Left, Acc>'")
    return action


def alignment_reward(
    trajectories, advice, v0: float | None = None, dt: float = 0.5, rules: ClassifyRules | None = None,
    route=None, softness: float = 0.0,
) -> np.ndarray:
    """r_align: 1.0 where the trajectory's primitive equals ``advice``, else 0.0.

    The primitive is read against the map, ``classify_on_route(trajectory, route, dt, v0)``, when
    ``route`` (the scene's (M, 2) route) is given, as the scenes' labels are; pose-only
    ``classify_trajectory(trajectory, dt, v0)`` when it is not. ``advice``: an
    :class:`~laviplan.actions.Action` or its text (``"<Left, Acc>"``). A trajectory with NaN/inf
    scores 0. Returns shape (K,).

    ``softness`` > 0 scores ``sigmoid(margin / softness)`` instead, with ``margin`` the signed
    distance of the trajectory from the advised primitive's region in units of each threshold
    (:func:`laviplan.actions.action_margin`): a trajectory just short of a lane change scores
    just under 0.5, one far inside the region near 1. As ``softness`` goes to 0 it becomes the
    0/1 match.

    >>> import numpy as np
    >>> t = np.arange(1, 9) * 0.5
    >>> straight = np.stack([10 * t, 0 * t, 0 * t], 1)[None]
    >>> alignment_reward(straight, "<Straight, Keep>", v0=10.0, softness=0.5).round(4).tolist()  # margin 1
    [0.8808]
    """
    if softness < 0:
        raise ValueError(f"softness must be >= 0, got {softness}")
    target = _as_action(advice)
    out = np.zeros(len(_as_batch(trajectories)))
    for k, traj in enumerate(_as_batch(trajectories)):
        if not np.isfinite(traj).all():
            continue
        if softness > 0:
            m = action_margin(traj, target, route=route, dt=dt, v0=v0, rules=rules)
            out[k] = 0.5 * (1.0 + np.tanh(0.5 * m / softness))  # the logistic, without overflow
        else:
            action = (classify_trajectory(traj, dt=dt, v0=v0, rules=rules) if route is None
                      else classify_on_route(traj, route, dt=dt, v0=v0, rules=rules))
            out[k] = float(action == target)
    return out


def safety_reward(overlap) -> np.ndarray:
    """r_safe: minus the share of time steps with any ego-agent overlap (in [-1, 0]).

    ``overlap``: (K, S) non-negative overlap (an area, or a 0/1 indicator) of the ego box with
    agent boxes at each of S time steps, e.g. from the PDM scorer's geometry.
    """
    o = np.asarray(overlap, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] < 1:
        raise ValueError(f"overlap must be (K, S), got shape {o.shape}")
    return -np.mean(~(o <= 0.0), axis=1)  # NaN counts as a collision


def trajectory_jerk(trajectories, dt: float = 0.5, v0=None) -> np.ndarray:
    """Jerk vectors (K, M, 2) from one velocity definition, with the origin prepended.

    Positions ``p_0 = 0, p_1 .. p_N`` at steps of ``dt``. Velocities are the segment means
    ``v_{k+1/2} = (p_{k+1} - p_k) / dt``; accelerations sit on the poses between segments,
    ``a_k = (v_{k+1/2} - v_{k-1/2}) / dt`` (k = 1 .. N-1), and jerks between accelerations. With
    ``v0`` (the ego velocity ``[vx, vy]`` at t=0, or a forward speed) the initial state adds
    ``a_0 = 2 (v_{1/2} - v0) / dt``: over the first segment ``v_{1/2} = v0 + a dt / 2`` under a
    constant acceleration, so ``a_0`` is that acceleration and the initial state is read with the
    same definition as the rest. M = N - 1 with ``v0``, N - 2 without. A constant-acceleration
    trajectory that starts at ``v0`` has zero jerk everywhere.

    >>> t = np.arange(1, 9) * 0.5
    >>> braking = np.stack([10 * t - t**2, 0 * t], 1)          # v0 = 10 m/s, a = -2 m/s^2
    >>> float(np.abs(trajectory_jerk(braking, v0=10.0)).max())
    0.0
    """
    p = _as_batch(trajectories)[..., :2]
    pts = np.concatenate([np.zeros((p.shape[0], 1, 2)), p], axis=1)
    v = np.diff(pts, axis=1) / dt  # (K, N, 2) segment means
    a = np.diff(v, axis=1) / dt  # (K, N - 1, 2) on poses 1 .. N-1
    if v0 is not None:
        v0 = np.asarray(v0, dtype=np.float64).reshape(-1)
        if v0.size == 1:  # a forward speed
            v0 = np.array([v0[0], 0.0])
        elif v0.size != 2:
            raise ValueError(f"v0 must be a speed or [vx, vy], got {v0.tolist()}")
        a0 = 2.0 * (v[:, :1] - v0) / dt
        a = np.concatenate([a0, a], axis=1)
    return np.diff(a, axis=1) / dt


def smoothness_reward(trajectories, v0=None, dt: float = 0.5, jerk_scale: float = NAVSIM_MAX_JERK) -> np.ndarray:
    """r_smooth: ``-mean_k |jerk_k| / jerk_scale`` over the trajectory (0 is perfectly smooth).

    Jerk from :func:`trajectory_jerk`; ``jerk_scale`` defaults to NAVSIM's comfort bound 8.37 m/s^3.
    A trajectory with NaN/inf scores -10 (far below any real one).
    """
    if jerk_scale <= 0:
        raise ValueError(f"jerk_scale must be > 0, got {jerk_scale}")
    j = trajectory_jerk(trajectories, dt=dt, v0=v0)
    r = -np.linalg.norm(j, axis=-1).mean(axis=1) / jerk_scale
    return np.where(np.isfinite(r), r, -10.0)


# --------------------------------------------------------------------------- scene-level


def _field(scene: Any, name: str) -> Any:
    return scene.get(name) if isinstance(scene, dict) else getattr(scene, name)


def scene_speed(scene: Any) -> tuple[float, float]:
    """The ego velocity ``(vx, vy)`` at t=0 of a scene (model or dict)."""
    ego = _field(scene, "ego")
    vel = ego.get("velocity") if isinstance(ego, dict) else ego.velocity
    return float(vel[0]), float(vel[1])


def scene_alignment_reward(scene, trajectories, advice, **params) -> np.ndarray:
    """r_align for one scene: the ego start speed is the scene's, and the primitive is read against
    its route (the map-aware reading of the scenes' labels)."""
    vx, vy = scene_speed(scene)
    return alignment_reward(trajectories, advice, v0=float(np.hypot(vx, vy)), dt=params.get("dt", 0.5),
                            route=np.asarray(_field(scene, "route"), dtype=np.float64),
                            softness=params.get("softness", 0.0))


def scene_smoothness_reward(scene, trajectories, advice=None, jerk_scale: float = NAVSIM_MAX_JERK, **params) -> np.ndarray:
    """r_smooth for one scene (the first velocity is the scene's ego velocity)."""
    return smoothness_reward(trajectories, v0=scene_speed(scene), dt=params.get("dt", 0.5), jerk_scale=jerk_scale)


def scene_safety_reward(scene, trajectories, advice=None, **params) -> np.ndarray:
    """r_safe for one scene, with the ego-agent overlaps from the PDM scorer's geometry.

    A candidate that is not (8, 3) or holds NaN or inf scores -1 (overlap at every step); the
    call never raises for such input.
    """
    from laviplan.metrics.pdms import check_trajectories, collision_overlap, interpolate_trajectories  # numpy + shapely

    cand, reasons = check_trajectories(trajectories)
    ok = np.array([r is None for r in reasons], dtype=bool)
    out = np.full(len(cand), -1.0)
    if ok.any():
        states = interpolate_trajectories(cand[ok])  # (K, 41, 3) at 0.1 s
        out[ok] = safety_reward(collision_overlap(scene, states[:, 1:], dt=0.1, t0=0.1))  # t = 0 is given
    return out


def scene_pdms_reward(scene, trajectories, advice=None, simulate: bool = True, version: str = "v1.1",
                      nuplan_speed_fit: bool = False, **params) -> np.ndarray:
    """The optional PDMS reward: the scene's PDM score of each trajectory (the project's scorer):
    NAVSIM v1.1's PDMS, or with ``version="v2"`` v2's one-stage EPDMS.

    A candidate that is not (8, 3) or holds NaN or inf scores 0 (the scorer's ``invalid="fail"``);
    the call never raises for such input.
    """
    return scenes_pdms_reward([scene], [trajectories], simulate=simulate, version=version,
                              nuplan_speed_fit=nuplan_speed_fit)[0]


def scenes_pdms_reward(scenes, trajectories, simulate: bool = True, version: str = "v1.1",
                       nuplan_speed_fit: bool = False) -> list[np.ndarray]:
    """:func:`scene_pdms_reward` of many scenes in one call (``trajectories[i]``: the (K_i, 8, 3)
    candidates of ``scenes[i]``): one batched simulation for all of them, as a GRPO step scores
    its groups."""
    from laviplan.metrics.pdm import score_scenes

    key = "pdms" if version == "v1.1" else "epdms"
    res = score_scenes(list(scenes), list(trajectories), simulate=simulate, invalid="fail", version=version,
                       nuplan_speed_fit=nuplan_speed_fit)
    return [np.asarray(r[key], dtype=np.float64) for r in res]


TrajectoryReward = Callable[..., np.ndarray]

#: name -> ``f(scene, trajectories (K, 8, 3), advice, **params) -> (K,)``.
TRAJECTORY_REWARDS: dict[str, TrajectoryReward] = {
    "align": scene_alignment_reward,
    "safe": scene_safety_reward,
    "smooth": scene_smoothness_reward,
    "pdms": scene_pdms_reward,
}


def get_trajectory_reward(name: str) -> TrajectoryReward:
    """The scene-level trajectory reward called ``name`` (KeyError lists the known names)."""
    if name not in TRAJECTORY_REWARDS:
        raise KeyError(f"unknown trajectory reward '{name}'; known: {', '.join(sorted(TRAJECTORY_REWARDS))}")
    return TRAJECTORY_REWARDS[name]


#: ``reward_fn(scene indices (B,), trajectories (B, K, H, 3)) -> (rewards (B, K), {component: (B, K)})``:
#: all the groups of a step in one call (:class:`SceneRewarder`), what the GRPO loop of the head calls.
RewardFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, dict[str, np.ndarray]]]


@dataclass
class SceneRewarder:
    """``w1 r_align + w2 r_safe + w3 r_smooth + w4 pdms`` for the groups of trajectories of a step.

    Called with the scene indices (B,) and their trajectories (B, K, H, 3); returns the totals
    (B, K) and each component (B, K). The PDMS term scores every scene of the call in one batched
    simulation (:func:`scenes_pdms_reward`). With a soft alignment
    (``align_softness`` > 0) the components also hold ``align_match``, the 0/1 match, unweighted.
    """

    scenes: Sequence[Any]
    advice: Sequence[Any]
    weights: Any  # RewardWeights (laviplan.train.diffusion_config)

    #: Each component's floor: what a NaN / inf trajectory scores (the worst value it can take).
    FLOORS = {"align": 0.0, "safe": -1.0, "smooth": -10.0, "pdms": 0.0}

    def component_weights(self) -> dict[str, float]:
        """Each component's weight in the total (what ``train.advantages: per_component`` weights)."""
        return {name: float(getattr(self.weights, name)) for name in self.FLOORS}

    def log_rewards(self, idx: Sequence[int]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The same reward of each scene's logged trajectory (its ``expert``), (B,): the reference
        that ``train.advantages: truncated`` compares every sample with."""
        logs = np.stack([np.asarray(self.scenes[int(i)].expert_array, dtype=np.float64) for i in idx])[:, None]
        total, comps = self(idx, logs)
        return total[:, 0], {k: v[:, 0] for k, v in comps.items()}

    def __call__(self, idx: Sequence[int], trajectories: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Never raises on a diverged trajectory: a NaN / inf one gets every component's floor and
        ``nonfinite`` = 1 (counted in the logs)."""
        w = self.weights
        traj = np.asarray(trajectories, dtype=np.float64)
        if traj.ndim != 4 or len(traj) != len(idx):
            raise ValueError(f"trajectories must be (scenes, K, H, 3) for {len(idx)} scenes, got {traj.shape}")
        bad = ~np.isfinite(traj).reshape(*traj.shape[:2], -1).all(axis=-1)
        safe_traj = np.where(bad[..., None, None], 0.0, traj)  # scored, then overwritten
        scenes = [self.scenes[int(i)] for i in idx]
        comps: dict[str, np.ndarray] = {}
        total = np.zeros(traj.shape[:2])
        for name, weight, params in (
            ("align", w.align, {"softness": w.align_softness}),
            ("safe", w.safe, {}),
            ("smooth", w.smooth, {"jerk_scale": w.jerk_scale}),
            ("pdms", w.pdms, {}),
        ):
            if name == "pdms":
                if weight == 0:
                    continue
                value = np.stack(scenes_pdms_reward(scenes, safe_traj, simulate=w.pdms_simulate, version=w.pdms_version,
                                                     nuplan_speed_fit=w.pdms_nuplan_speed_fit))
            else:
                fn = get_trajectory_reward(name)
                value = np.stack([fn(sc, safe_traj[b], self.advice[int(i)], **params)
                                  for b, (sc, i) in enumerate(zip(scenes, idx))])
            comps[name] = np.where(bad | ~np.isfinite(value), self.FLOORS[name], np.asarray(value, float))
            total = total + weight * comps[name]
        if w.align_softness > 0:  # the 0/1 match too, logged beside its soft reading (not in the total)
            fn = get_trajectory_reward("align")
            match = np.stack([fn(sc, safe_traj[b], self.advice[int(i)]) for b, (sc, i) in enumerate(zip(scenes, idx))])
            comps["align_match"] = np.where(bad, 0.0, match)
        comps["nonfinite"] = bad.astype(float)
        return total, comps


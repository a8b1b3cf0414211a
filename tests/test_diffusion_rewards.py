"""r_align, r_safe, r_smooth of the diffusion head on literal trajectories with hand-computed answers."""

import numpy as np
import pytest

from laviplan.actions import Action, Direction, Speed
from laviplan.rewards.diffusion import (
    alignment_reward,
    get_trajectory_reward,
    safety_reward,
    smoothness_reward,
    trajectory_jerk,
)

T = np.arange(1, 9) * 0.5


def traj(x, y=None, h=None):
    y = np.zeros(8) if y is None else y
    h = np.zeros(8) if h is None else h
    return np.stack([x, y, h], 1)


def test_alignment_matches_classifier():
    keep = traj(10 * T)
    brake = traj(10 * T - 1.25 * T**2)
    left = traj(8 * T, 0.3 * T**2, np.linspace(0.1, 0.8, 8))
    group = np.stack([keep, brake, left])
    assert alignment_reward(group, "<Straight, Keep>", v0=10.0).tolist() == [1.0, 0.0, 0.0]
    assert alignment_reward(group, Action(Direction.STRAIGHT, Speed.DECELERATE), v0=10.0).tolist() == [0.0, 1.0, 0.0]
    assert alignment_reward(group, "<Left, Keep>", v0=8.0).tolist() == [0.0, 0.0, 1.0]
    bad = keep.copy()
    bad[3, 0] = np.nan
    assert alignment_reward(bad[None], "<Straight, Keep>", v0=10.0).tolist() == [0.0]
    with pytest.raises(ValueError, match="not a primitive"):
        alignment_reward(group, "go left")


def test_safety_is_minus_the_share_of_colliding_steps():
    overlap = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.5, 2.0, 0.0], [1.0, 1.0, 1.0, 1.0], [0, 0, 0, np.nan]])
    assert safety_reward(overlap).tolist() == [0.0, -0.5, -1.0, -0.25]
    with pytest.raises(ValueError, match=r"\(K, S\)"):
        safety_reward(np.zeros(4))


def test_jerk_by_hand():
    # x = t^3 has jerk 6 exactly, and finite differences of a cubic are exact for the 3rd order.
    x = traj(T**3)
    j = trajectory_jerk(x[None], dt=0.5)  # p0 = 0 prepended: 9 points -> 6 jerks
    assert j.shape == (1, 6, 2) and np.allclose(j[..., 0], 6.0) and np.allclose(j[..., 1], 0.0)
    # smooth = -mean|j| / scale
    assert smoothness_reward(x[None], jerk_scale=6.0).tolist() == pytest.approx([-1.0])
    # with v0 the initial state is read with the same definition: positions 5, 10, ... at 10 m/s
    # from v0 = 0 means the first segment's mean 10 = 0 + a0 * 0.5 / 2, so a0 = 40, then a = 0:
    # j = [-80, 0, ...] over 7 jerks -> mean 80/7
    y = traj(10 * T)
    assert smoothness_reward(y[None], v0=[0.0, 0.0], jerk_scale=1.0).tolist() == pytest.approx([-80 / 7])
    assert smoothness_reward(y[None], v0=10.0).tolist() == pytest.approx([0.0])


def test_smoothness_prefers_the_smooth_trajectory():
    rng = np.random.default_rng(0)
    smooth = traj(10 * T)
    zigzag = traj(10 * T, 0.5 * (-1) ** np.arange(8))
    noisy = smooth + rng.normal(0, 0.3, smooth.shape)
    r = smoothness_reward(np.stack([smooth, noisy, zigzag]), v0=10.0)
    assert r[0] > r[1] > r[2]


def test_table_names():
    assert get_trajectory_reward("align").__name__ == "scene_alignment_reward"
    with pytest.raises(KeyError, match="known: align, pdms, safe, smooth"):
        get_trajectory_reward("saf")


def test_scene_safety_uses_the_scorer_geometry():
    from laviplan.data.scenes import Scene, example_scene_dict
    from laviplan.rewards.diffusion import scene_safety_reward

    scene = Scene.model_validate(example_scene_dict())  # lead car: centre x = 20 + 5t, length 4.5
    fast = traj(10 * T)  # ego nose 10t + 4.049 reaches the lead's tail 17.75 + 5t at t = 2.74 s
    # overlapping at t = 2.8, 2.9, ..., 4.0 (13 of the 40 steps 0.1 .. 4.0 s); the expert never
    r = scene_safety_reward(scene, np.stack([fast, scene.expert_array]))
    assert r.tolist() == pytest.approx([-13 / 40, 0.0])


def test_scene_alignment_reads_the_route_as_the_labels_do():
    """On a road curving left (radius 150 m), a head that keeps its lane for 4 s at 10 m/s ends
    5.3 m to the side at 15.3 deg. The scene's label reading (map-aware) calls it straight, so
    r_align with the scene agrees with a <Straight, Keep> label; pose-only r_align would not."""
    from laviplan.data.scenes import Scene, example_scene_dict, expert_action
    from laviplan.rewards.diffusion import scene_alignment_reward

    s = np.linspace(-30, 120, 151)
    lane = np.stack([150 * np.sin(s / 150), 150 * (1 - np.cos(s / 150))], 1)
    drive = np.stack([150 * np.sin(10 * T / 150), 150 * (1 - np.cos(10 * T / 150)), 10 * T / 150], 1)
    d = example_scene_dict() | {"route": lane.tolist(), "expert": drive.tolist(), "ego": {"velocity": [10.0, 0.0]},
                                "agents": [], "drivable_area": [(np.vstack([lane[:, :2] + [0, -3], lane[::-1] + [0, 3]])).tolist()]}
    scene = Scene.model_validate(d)
    assert str(expert_action(scene)) == "<Straight, Keep>"  # the label, read against the route
    assert scene_alignment_reward(scene, drive[None], "<Straight, Keep>").tolist() == [1.0]
    assert alignment_reward(drive[None], "<Straight, Keep>", v0=10.0).tolist() == [0.0]  # pose-only
    assert alignment_reward(drive[None], "<LeftChange, Keep>", v0=10.0).tolist() == [1.0]


def test_soft_alignment_is_the_logistic_of_the_margin_and_tends_to_the_match():
    """The 3 m lane change of test_action_margin_by_hand (margin 0.5 for <LeftChange, Keep>,
    -0.5 for <Straight, Keep>): softness 0.25 gives sigmoid(+-2) = 0.8808 / 0.1192; softness 1e-3
    gives the 0/1 match; a NaN trajectory scores 0 either way."""
    route = np.array([[-30.0, 0.0], [120.0, 0.0]])
    t = np.arange(1, 9) * 0.5
    change = np.stack([10 * t, np.where(t == t[-1], 3.0, 0.0), 0 * t], 1)
    change[-1, 0] = change[-2, 0] + 4.0
    nan = change.copy()
    nan[2, 1] = np.nan
    batch = np.stack([change, nan])
    soft = alignment_reward(batch, "<LeftChange, Keep>", v0=10.0, route=route, softness=0.25)
    assert soft.tolist() == pytest.approx([1 / (1 + np.exp(-2.0)), 0.0])
    assert alignment_reward(batch, "<Straight, Keep>", v0=10.0, route=route, softness=0.25)[0] == pytest.approx(
        1 / (1 + np.exp(2.0)))
    for advice in ("<LeftChange, Keep>", "<Straight, Keep>", "<LeftChange, Acc>"):
        hard = alignment_reward(batch, advice, v0=10.0, route=route)
        assert alignment_reward(batch, advice, v0=10.0, route=route, softness=1e-3) == pytest.approx(hard, abs=1e-6)
    with pytest.raises(ValueError, match="softness"):
        alignment_reward(batch, "<Straight, Keep>", softness=-1.0)

"""PDM scorer on hand-built scenes with known answers (NAVSIM v1.1 semantics)."""

import numpy as np
import pytest

from laviplan.data.scenes import Scene
from laviplan.metrics.pdms import collision_overlap, score_scene

T8 = np.arange(1, 9) * 0.5
T41 = np.arange(41) * 0.1


def traj(x, y=0.0, h=0.0):
    return np.stack([np.broadcast_to(x, (8,)), np.broadcast_to(y, (8,)), np.broadcast_to(h, (8,))], 1).astype(float)


def road(agents=(), v0=10.0, expert=None, reference=None):
    """Straight 3-lane road: lanes at y in [-1.75, 1.75], [1.75, 5.25], [5.25, 8.75]."""
    lanes = [
        {"id": f"l{i}", "polygon": [[-50, lo], [300, lo], [300, lo + 3.5], [-50, lo + 3.5]],
         "centerline": [[-50, lo + 1.75], [300, lo + 1.75]]}
        for i, lo in enumerate((-1.75, 1.75, 5.25))
    ]
    return Scene.model_validate({
        "token": "hand",
        "ego": {"velocity": [v0, 0.0], "acceleration": [0.0, 0.0]},
        "command": "straight",
        "drivable_area": [[[-50, -1.75], [300, -1.75], [300, 8.75], [-50, 8.75]]],
        "lanes": lanes,
        "route": [[-50, 0], [300, 0]],
        "agents": list(agents),
        "expert": (traj(v0 * T8) if expert is None else expert).tolist(),
        "reference": None if reference is None else np.asarray(reference).tolist(),
    })


def agent(id_, xs, ys, type_="vehicle", length=4.5, width=1.9, h=0.0):
    xs, ys = np.broadcast_to(xs, (41,)), np.broadcast_to(ys, (41,))
    return {"id": id_, "type": type_, "length": length, "width": width,
            "poses": np.stack([xs, ys, np.full(41, h)], 1).tolist()}


def score(scene, t, **kw):
    return {k: float(v[0]) for k, v in score_scene(scene, np.asarray(t)[None], **kw).items()}


def test_expert_on_empty_road_scores_one():
    s = road()
    assert score(s, s.expert_array) == {"nc": 1.0, "dac": 1.0, "ttc": 1.0, "ep": 1.0, "c": 1.0, "pdms": 1.0}


def test_leaving_the_drivable_area():
    s = road()
    off = traj(10 * T8, -1.5 * T8**2)  # drifts 24 m to the right
    r = score(s, off)
    assert r["dac"] == 0.0 and r["pdms"] == 0.0 and r["ep"] == 0.0


def test_driving_into_a_stopped_lead_is_at_fault():
    s = road([agent("lead", 30.0, 0.0)])
    r = score(s, s.expert_array)
    assert r["nc"] == 0.0 and r["pdms"] == 0.0


def test_rear_ended_while_stopped_is_not_at_fault():
    # Ego stands still; a car comes from behind at 5 m/s and drives into it.
    s = road([agent("rear", -12.0 + 5 * T41, 0.0)], v0=0.0, expert=traj(0.0))
    r = score(s, traj(0.0))
    assert r["nc"] == 1.0


def test_hitting_a_static_object_scores_half():
    cone = agent("cone", 25.0, 0.0, type_="static", length=0.5, width=0.5)
    s = road([cone], reference=traj(10 * T8))  # the reference drives into it as well
    r = score(s, s.expert_array)
    assert r["nc"] == 0.5 and r["ttc"] == 0.0 and r["ep"] == 1.0 and r["c"] == 1.0
    assert r["pdms"] == pytest.approx(0.5 * 7 / 12)  # NAVSIM's hit_static_object: 0.292


def test_hard_brake_fails_comfort_but_zigzag_passes():
    s = road()
    # 10 m/s to a stop in 1 s (-10 m/s^2), then standing.
    tb = np.minimum(T8, 1.0)
    brake = traj(10 * tb - 5 * tb**2)
    assert score(s, brake)["c"] == 0.0
    zig = traj(10 * T8, np.where(np.arange(8) % 2 == 0, 0.75, -0.75))
    r = score(s, zig)
    assert r["c"] == 1.0  # the tracker smooths it and the bicycle has no lateral acceleration
    y = score_scene(s, zig[None], details=True)["states"][0, :, 1]
    assert np.ptp(y) < 1.0  # the 1.5 m peak-to-peak zig-zag is smoothed


@pytest.mark.parametrize("ego_y, nc", [(0.0, 1.0), (1.75, 0.0)])
def test_cut_in_beside_the_ego(ego_y, nc):
    # A car level with the ego (same speed) moves into its lane from the left over 2 s.
    ys = ego_y + 3.5 - 1.75 * np.minimum(T41, 2.0)
    s = road([agent("cut", 1.3 + 10 * T41, ys)], expert=traj(10 * T8, ego_y))
    r = score(s, traj(10 * T8, ego_y), simulate=False)
    assert r["nc"] == nc  # lateral contact: at fault only when the ego straddles two lanes
    if nc == 1.0:
        assert r["ttc"] == 0.0  # the car is seen ahead of the projected ego box


def test_ep_max_rule_and_5m_rule():
    s = road(reference=traj(10 * T8))  # reference progress 40 m
    assert score(s, traj(5 * T8), simulate=False)["ep"] == pytest.approx(0.5)
    assert score(s, traj(15 * T8), simulate=False)["ep"] == 1.0  # max(ref, own) = own
    slow = road(v0=1.0, reference=traj(1.0 * T8))  # 4 m: below the 5 m threshold
    assert score(slow, traj(0.5 * T8), simulate=False)["ep"] == 1.0


@pytest.mark.parametrize("gap, ttc", [(0.3, 0.0), (2.0, 1.0)])
def test_ttc_braking_behind_a_stopped_car(gap, ttc):
    # 5 m/s braking at 1.25 m/s^2 to a stop at x = 10 m, a stopped car `gap` m past the bumper.
    x = 5 * T8 - 0.625 * T8**2
    rear = 10 + 4.049 + gap
    s = road([agent("stopped", rear + 2.25, 0.0)], v0=5.0, expert=traj(x))
    r = score(s, traj(x), simulate=False)
    assert r["nc"] == 1.0 and r["ttc"] == ttc


def test_batched_matches_single_and_shapes():
    s = road([agent("lead", 30.0 + 5 * T41, 0.0)])
    cands = np.stack([s.expert_array, traj(5 * T8), traj(10 * T8, 0.2 * T8**2)])
    batched = score_scene(s, cands)
    assert all(v.shape == (3,) for v in batched.values())
    for i, c in enumerate(cands):
        single = score_scene(s, c[None])
        for key in batched:
            assert batched[key][i] == pytest.approx(single[key][0])
    with pytest.raises(ValueError, match=r"\(K, 8, 3\)"):
        score_scene(s, np.zeros((2, 7, 3)))


def test_collision_overlap_semantics():
    s = road([agent("lead", 20.0, 0.0, type_="static", length=1.0, width=1.0)])
    st = np.array([[[0.0, 0, 0], [15.0, 0, 0], [15.6, 0, 0]],  # bumper 19.05 / 19.65 vs 19.5
                   [[0.0, 5, 0], [15.0, 5, 0], [15.6, 5, 0]]])  # other lane: never
    ov = collision_overlap(s, st)
    assert ov.dtype == bool and ov.shape == (2, 3)
    assert ov.tolist() == [[False, False, True], [False, False, False]]


def test_tracker_follows_straight_and_curved_references():
    from laviplan.metrics.pdms import interpolate_trajectories, simulate_trajectories

    straight = interpolate_trajectories(traj(10 * T8))
    st = simulate_trajectories(straight, v0=10.0)
    assert np.allclose(st["x"], straight[..., 0]) and np.allclose(st["y"], 0) and np.allclose(st["v"], 10)
    # A 40 m radius left arc at 8 m/s, starting with zero steering: lags, but stays within 1 m.
    th = 8 * T8 / 40
    arc = interpolate_trajectories(np.stack([40 * np.sin(th), 40 * (1 - np.cos(th)), th], 1))
    st = simulate_trajectories(arc, v0=8.0)
    err = np.hypot(st["x"] - arc[..., 0], st["y"] - arc[..., 1])
    assert err.max() < 1.0 and st["steer"][0, -1] > 0

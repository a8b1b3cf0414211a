import numpy as np
import pytest

from laviplan.actions import (
    ALL_ACTIONS,
    Action,
    ClassifyRules,
    Direction,
    Speed,
    action_margin,
    classify_on_route,
    classify_trajectory,
    format_action,
    parse_action,
    route_offset,
)

T = np.arange(1, 9) * 0.5


def poses(x, y, h):
    return np.stack([np.broadcast_to(x, T.shape), np.broadcast_to(y, T.shape), np.broadcast_to(h, T.shape)], 1)


def test_format_parse_roundtrip_all_actions():
    assert len(ALL_ACTIONS) == 20
    for a in ALL_ACTIONS:
        assert parse_action(format_action(a)) == a
        assert parse_action(format_action(a).lower().replace(",", " ,  ")) == a
    assert [a.index for a in ALL_ACTIONS] == list(range(20))


def test_parse_tolerance_and_garbage():
    assert parse_action("<LEFT_CHANGE, dec>") == Action(Direction.LEFT_CHANGE, Speed.DECELERATE)
    # a completion's answer block is read by laviplan.answers.read_action (tests/test_answers.py)
    for bad in ["", "<Left>", "<Up, Acc>", "<Left, Fast>", None, 3, "<answer></answer>"]:
        assert parse_action(bad) is None


def test_classify_direction_rules():
    v = 8.0
    assert classify_trajectory(poses(v * T, 0, 0), v0=v).direction is Direction.STRAIGHT
    # turn left: heading 30 deg at the end
    h = np.radians(30) * T / 4.0
    assert classify_trajectory(poses(v * T, 0.3 * T**2, h)).direction is Direction.LEFT
    assert classify_trajectory(poses(v * T, -0.3 * T**2, -h)).direction is Direction.RIGHT
    # lane change: 3.5 m to the right, heading back near 0
    y = -3.5 * (T / 4.0)
    assert classify_trajectory(poses(v * T, y, 0.0)).direction is Direction.RIGHT_CHANGE
    assert classify_trajectory(poses(v * T, -y, 0.0)).direction is Direction.LEFT_CHANGE
    # 1.9 m lateral is still straight; heading 19 deg is not a turn
    assert classify_trajectory(poses(v * T, 1.9 * T / 4, np.radians(19))).direction is Direction.STRAIGHT
    # barely moving: straight whatever the heading
    assert classify_trajectory(poses(0.05 * T, 0, 1.0)).direction is Direction.STRAIGHT


def test_classify_speed_rules():
    # constant 10 m/s -> keep
    assert classify_trajectory(poses(10 * T, 0, 0), v0=10).speed is Speed.KEEP
    # 5 m/s accelerating at 1 m/s^2: segment speeds 5.25 .. 8.75 -> v_end - v0 = 3.75 -> acc
    assert classify_trajectory(poses(5 * T + 0.5 * T**2, 0, 0), v0=5).speed is Speed.ACCELERATE
    # stopped
    assert classify_trajectory(poses(np.zeros_like(T), 0, 0), v0=0).speed is Speed.STOP
    # v0 unknown: v_start = first segment speed; constant-speed path keeps
    assert classify_trajectory(poses(6 * T, 0, 0)).speed is Speed.KEEP
    # delta of exactly 1.5 m/s counts as accelerate (>=)
    assert classify_trajectory(poses(10 * T, 0, 0), v0=8.5).speed is Speed.ACCELERATE
    assert classify_trajectory(poses(10 * T, 0, 0), v0=8.6).speed is Speed.KEEP


def test_classify_rules_configurable_and_2d_input():
    p = poses(10 * T, 1.0 * T / 4, 0)
    assert classify_trajectory(p).direction is Direction.STRAIGHT
    assert classify_trajectory(p, rules=ClassifyRules(lane_change_lateral=0.5)).direction is Direction.LEFT_CHANGE
    xy = np.stack([10 * T, 0.5 * T**2], 1)  # last segment (5, 1.875): heading 20.6 deg
    assert classify_trajectory(xy).direction is Direction.LEFT


def test_classify_bad_input():
    with pytest.raises(ValueError, match="shape"):
        classify_trajectory(np.zeros((8, 4)))
    with pytest.raises(ValueError, match="NaN"):
        classify_trajectory(np.full((8, 3), np.nan))


def _arc(radius, s):
    """Points and headings at arc lengths ``s`` on a circle of ``radius`` through the origin
    (heading 0 there), bending left for radius > 0."""
    return np.stack([radius * np.sin(s / radius), radius * (1 - np.cos(s / radius)), s / radius], 1)


def test_classify_on_route_reads_lanes_not_curvature():
    """A 10 m/s drive of 40 m on a 150 m radius ends 5.3 m to the side at 15.3 deg: pose-only says
    lane change. Against its own lane it is straight; against a straight route it is a change;
    one lane (3.5 m) outside the curved route it is a change again, whatever the curvature."""
    drive = _arc(150.0, 10 * T)
    curved = _arc(150.0, np.linspace(-30, 120, 151))[:, :2]
    assert drive[-1, 1] == pytest.approx(150 * (1 - np.cos(40 / 150)), abs=1e-9)
    assert format_action(classify_trajectory(drive, v0=10.0)) == "<LeftChange, Keep>"
    assert format_action(classify_on_route(drive, curved, v0=10.0)) == "<Straight, Keep>"
    assert format_action(classify_on_route(drive, [[-30, 0], [120, 0]], v0=10.0)) == "<LeftChange, Keep>"
    outside = _arc(150.0 + 3.5, 10 * T)  # the lane to the right: a circle 3.5 m wider, same centre
    outside[:, 1] -= 3.5
    assert route_offset(curved, outside[-1, :2]) == pytest.approx(-3.5, abs=0.01)
    assert classify_on_route(outside, curved, v0=10.0).direction is Direction.RIGHT_CHANGE
    # A turn that follows its route is a turn, as for pose-only.
    turn = _arc(12.0, np.linspace(1.2, 9.6, 8))
    route_turn = np.vstack([[[-30, 0]], _arc(12.0, np.linspace(0, 19, 40))[:, :2]])
    assert classify_on_route(turn, route_turn).direction is Direction.LEFT
    # The speed part is the pose-only rule's.
    assert classify_on_route(poses(np.zeros_like(T), 0, 0), [[-30, 0], [120, 0]], v0=3.0).speed is Speed.STOP


def test_route_offset_by_hand_and_bad_routes():
    assert route_offset([[0, 0], [10, 0], [10, 10]], [12, 5]) == pytest.approx(-2.0)  # right of the up leg
    assert route_offset([[0, 0], [10, 0], [10, 10]], [-5, 1]) == pytest.approx(1.0)  # before the start
    with pytest.raises(ValueError, match="zero length"):
        route_offset([[1, 1], [1, 1]], [0, 0])
    with pytest.raises(ValueError, match=r"\(M >= 2, 2\)"):
        route_offset([[1, 1]], [0, 0])


def _random_trajectory(rng):
    """A trajectory with a random end speed, heading and lateral drift (every primitive occurs)."""
    v0, v_end = rng.uniform(0, 15), rng.choice([rng.uniform(0, 1.0), rng.uniform(0, 20)])
    speed = np.linspace(v0, v_end, 9)[1:]
    h = np.linspace(0, rng.uniform(-0.8, 0.8), 9)[1:]
    x = np.cumsum(speed * 0.5 * np.cos(h))
    y = np.cumsum(speed * 0.5 * np.sin(h)) + np.linspace(0, rng.uniform(-5, 5), 9)[1:]
    return np.stack([x, y, h], 1), v0


@pytest.mark.parametrize("on_route", [False, True])
def test_action_margin_is_non_negative_exactly_where_the_classifier_agrees(on_route):
    rng = np.random.default_rng(0)
    route = _arc(60.0, np.linspace(-30, 120, 151))[:, :2] if on_route else None
    seen, checked = set(), 0
    for _ in range(300):
        traj, v0 = _random_trajectory(rng)
        label = classify_on_route(traj, route, v0=v0) if on_route else classify_trajectory(traj, v0=v0)
        seen.add(label)
        for a in ALL_ACTIONS:
            m = action_margin(traj, a, route=route, v0=v0)
            if abs(m) > 1e-9:  # ties on a threshold are the classifier's >= / < choice
                assert (m > 0) == (a == label), (format_action(a), format_action(label), m)
                checked += 1
    assert len(seen) >= 12 and checked > 5000


def test_action_margin_by_hand():
    """10 m/s on a straight route, ending 3 m to the left at heading 0: a lane change by
    3 / 2 - 1 = 0.5 lane-change thresholds; the speed change is 0 (Keep by 1 - 0 = 1); so
    <LeftChange, Keep> has margin min(0.5, 1) = 0.5 and <Straight, Keep> -0.5. At 4 m/s end speed
    (start 10), on the centre line at heading 0 (straight by 1: offset and heading each one
    threshold inside), the speed change is -6 m/s: Dec by 6 / 1.5 - 1 = 3, so <Straight, Dec>
    has min(1, 3) = 1; Keep by 1 - 4 = -3; Acc by -4 - 1 = -5."""
    route = [[-30.0, 0.0], [120.0, 0.0]]
    change = poses(10 * T, np.where(T == T[-1], 3.0, 0.0), 0.0)  # only the end point matters for direction
    change[-1, 0] = change[-2, 0] + np.sqrt(25.0 - 9.0)  # the last segment still 5 m long: 10 m/s
    assert action_margin(change, parse_action("<LeftChange, Keep>"), route=route, v0=10.0) == pytest.approx(0.5)
    assert action_margin(change, parse_action("<Straight, Keep>"), route=route, v0=10.0) == pytest.approx(-0.5)
    slow = poses(np.cumsum(np.linspace(9.25, 4.0, 8) * 0.5), 0.0, 0.0)  # end segment 2 m: 4 m/s
    assert action_margin(slow, parse_action("<Straight, Dec>"), route=route, v0=10.0) == pytest.approx(1.0)
    assert action_margin(slow, parse_action("<Straight, Acc>"), route=route, v0=10.0) == pytest.approx(-5.0)
    assert action_margin(slow, parse_action("<Straight, Keep>"), route=route, v0=10.0) == pytest.approx(-3.0)
    # Stopped (end speed 0 of 0.5 m/s, displacement 0 of 1 m): Stop by 1 and straight by 1.
    assert action_margin(poses(0.0, 0.0, 0.0), parse_action("<Straight, Stop>"), v0=3.0) == pytest.approx(1.0)

"""One synth-bev scene: :func:`generate_scene` draws the world, reads the intent off it, lets
the rule-based planner drive it (the ``reference``, the draw's checks: no collision, on the road,
the lane change done within 4 s, PDMS 1) and the logged driver (the ``expert``), and writes the
scene dict (:func:`_frame`): the map, route, command, ego state, agents, history and lights of
:func:`_scene_inputs`, the log's primitive, and the QA.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from laviplan.actions import classify_on_route, classify_trajectory, format_action
from laviplan.data.scenes import Scene
from laviplan.data.synth.bev.agents import _Agent
from laviplan.data.synth.bev.expert import (
    Driver,
    Intent,
    _drive,
    _expert_path,
    _human_drive,
    _human_path,
    _obstacles,
    _Plan,
    _with_stop_line,
    draw_driver,
    expert_intent,
)
from laviplan.data.synth.bev.paths import DT, HISTORY_T, Path2D, _shift
from laviplan.data.synth.bev.qa import _qa
from laviplan.data.synth.bev.world import _draw_world, _World
from laviplan.metrics.geometry import wrap_angle
from laviplan.metrics.pdms import FRONT as EGO_FRONT
from laviplan.metrics.pdms import HALF_W as EGO_HALF_W
from laviplan.metrics.pdms import REAR as EGO_REAR

#: The logged trajectories synth-bev writes: a human driver's (default) or the rule-based planner's.
LOGS = ("human", "rule-based")


def generate_scene(rng: np.random.Generator, token: str, intent: Intent | None = None,
                   intent_rng: np.random.Generator | None = None,
                   check: bool = True, log: str = "human", driver_rng: np.random.Generator | None = None,
                   driver: Driver | None = None) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """One scene dict (schema of :mod:`laviplan.data.scenes`, no image yet) and its facts, or None
    when the rule-based planner failed on this draw (collision, leaving the road, a lane change not
    done within 4 s, or a PDM score below 1 under the scorer).

    ``rng`` draws the world (:class:`_World`: everything the scene shows, present and past); then
    ``intent`` (default: :func:`expert_intent` drawn from ``intent_rng``, else from ``rng``) sets
    the plan. The rule-based planner drives it and is the scene's ``reference`` (EP's
    normaliser); the checks read it alone. With ``log="human"`` (the default) the logged
    trajectory (``expert``, the label's source) is a human driver's (:class:`Driver`, from
    ``intent.driver``, else ``driver``, else drawn from ``driver_rng``, else from ``rng``), never checked; with
    ``log="rule-based"`` the log is the rule-based planner itself and ``reference`` stays null (the
    scenes of earlier versions). With ``check=False`` the scene is returned whatever the planner
    did. The facts hold what :func:`follow_up_frames` needs to drive on: ``world``, ``intent`` and
    ``plan`` (the logged drive).
    """
    if log not in LOGS:
        raise ValueError(f"log must be one of {', '.join(LOGS)}, got {log!r}")
    world = _draw_world(rng)
    if intent is None:
        intent = expert_intent(world, intent_rng if intent_rng is not None else rng)
    if log == "human" and intent.driver is None:
        intent = dataclasses.replace(intent, driver=driver or draw_driver(driver_rng if driver_rng is not None else rng))
    if log == "rule-based":
        intent = dataclasses.replace(intent, driver=None)
    human = _human_path(world, intent, token) if intent.driver is not None else None
    return _frame(world, intent, _expert_path(world, intent, token), token, check, human)


def _frame(world: _World, intent: Intent, path: Path2D, token: str, check: bool,
           human_path: Path2D | None = None) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The scene of ``world`` with the rule-based planner driving ``path`` with ``intent`` and,
    with ``human_path``, the logged human driver ``intent.driver`` on it (see
    :func:`generate_scene`), or None when the planner's checks fail."""
    import shapely

    from laviplan.metrics.geometry import box_corners

    lay, v0 = world.lay, world.v0
    obst_s, obst_act = _obstacles(path, world.agents)
    if intent.stop and lay.stop_s is not None:
        # The stop line as a virtual stopped obstacle for the whole horizon.
        obst_s, obst_act = _with_stop_line(obst_s, obst_act, lay.stop_s)
    plan = _Plan(path, *_drive(path, v0, world.a0, max(intent.desired_speed, 2.0), obst_s, obst_act))
    poses = plan.states()[:, :3]  # (41, 3) rear-axle states of the expert
    if check:
        if _agents_hit(poses, world.agents):
            return None
        # Stay on the road: every corner inside the drivable area.
        area = shapely.Polygon(lay.drivable[0])
        corners = box_corners(poses, (EGO_FRONT + EGO_REAR) / 2, EGO_HALF_W, (EGO_FRONT - EGO_REAR) / 2).reshape(-1, 2)
        if not shapely.intersects_xy(area, corners[:, 0], corners[:, 1]).all():
            return None
    scene = _scene_inputs(world, token)
    reference = poses[5::5]
    route = np.asarray(scene["route"])
    changing = bool(intent.change) and world.route_lane == 0  # not yet in the lane it changes to
    ref_action = classify_on_route(reference, route, dt=0.5, v0=v0)
    if check and changing and ref_action.direction.value not in ("left_change", "right_change"):
        return None  # the lane change is not done within 4 s: its label would not say lane change
    log_plan = plan
    if human_path is not None:
        # The logged human: from the same present state, reading the same obstacles (the stop line
        # too) at each step's present, along its own path. Never checked: its failures are kept.
        h_s, h_act = _obstacles(human_path, world.agents)
        if intent.stop and lay.stop_s is not None:
            h_s, h_act = _with_stop_line(h_s, h_act, lay.stop_s)
        log_plan = _Plan(human_path, *_human_drive(human_path, v0, world.a0, world.speed_limit, intent.driver,
                                                   h_s, h_act))
        scene["reference"] = np.round(reference, 4).tolist()
    expert = log_plan.states()[5::5, :3]
    action = classify_on_route(expert, route, dt=0.5, v0=v0)
    primitive = format_action(action)
    scene["expert"] = np.round(expert, 4).tolist()
    scene["primitive"] = primitive
    side = "left" if intent.change > 0 else "right"
    if changing and action.direction.value.endswith("change"):
        scene["lane_change"] = side  # the log changed lanes within 4 s (its label says so)
    facts = dict(world.facts)
    if changing:
        facts["change"] = side  # the driver means to: the QA's answer
    facts.update({"kind": world.kind, "scenario": world.scenario, "command": scene["command"], "n_same": lay.n_same,
                  "v0": v0, "v_end": float((log_plan.s[-1] - log_plan.s[-2]) / DT), "agents": world.agents,
                  "red": world.red,
                  "box": lay.x0 if world.kind == "intersection" else None, "curve": lay.curve,
                  "speed_limit": world.speed_limit,
                  "primitive_pose_only": format_action(classify_trajectory(expert, dt=0.5, v0=v0)), "intent": intent,
                  "world": world, "plan": log_plan, "reference_plan": plan})
    scene["qa"] = _qa(facts, primitive)
    if check:
        # The expert must drive well under the scorer's own tracker: re-draw when it would not score
        # PDMS 1 (a tight turn tracked off the road, a lane change with a vehicle ahead in the target).
        from laviplan.metrics.pdms import score_scene

        checked = Scene.model_validate(scene)
        if score_scene(checked, [checked.reference_array if human_path is not None else checked.expert_array]
                       )["pdms"][0] < 1.0 - 1e-9:
            return None
    return scene, facts


def _agents_hit(path_poses: np.ndarray, agents: list[_Agent]) -> bool:
    from laviplan.metrics.geometry import boxes_overlap

    if not agents:
        return False
    P = np.stack([a.poses for a in agents])  # (N, 41, 3)
    half = np.array([[a.length / 2, a.width / 2] for a in agents])[:, None, :]
    c = path_poses.copy()
    off = (EGO_FRONT - EGO_REAR) / 2
    c[:, 0] += off * np.cos(c[:, 2])
    c[:, 1] += off * np.sin(c[:, 2])
    ego_half = np.array([(EGO_FRONT + EGO_REAR) / 2 + 0.3, EGO_HALF_W + 0.2])
    return bool(boxes_overlap(c[None], ego_half, P, half).any())


def _scene_inputs(world: _World, token: str) -> dict[str, Any]:
    """The scene dict's present and past: map, route, command, ego state, agents, history, lights."""
    lay, kind = world.lay, world.kind
    # The route is lane-level, as NAVSIM's centerline: the ego's current lane continued along the
    # lanes the route takes (through the intersection to the command's exit), never the expert's
    # own path (a lane change is the expert's choice, not part of the route). The command comes
    # from the route's layout: which exit it takes at an intersection, or where the road turns.
    command = lay.command if kind == "intersection" else _route_command(lay.ego_path)
    lane = lay.ego_path
    route = lane.pts[lane.cum >= _shift(lane, 0) - 30.0]
    route = route[:: max(1, len(route) // 80)]
    past = world.ego_past
    scene: dict[str, Any] = {
        "token": token,
        "dt": 0.1,
        "horizon": 4.0,
        "ego": {"velocity": [round(float(past[-1, 4]), 4), round(float(past[-1, 5]), 4)],
                "acceleration": [round(float(past[-1, 6]), 4), round(float(past[-1, 7]), 4)]},
        "command": command,
        "drivable_area": [np.round(p, 3).tolist() for p in lay.drivable],
        "lanes": lay.lanes,
        "route": np.round(route, 3).tolist(),
        "intersections": [np.round(p, 3).tolist() for p in lay.intersections],
        "agents": [{"id": a.id, "type": a.type, "length": round(a.length, 3), "width": round(a.width, 3),
                    "poses": np.round(a.poses, 4).tolist()} for a in world.agents],
        "reference": None,
        "history": {"ego": np.round(past, 4).tolist(),
                    "agents": {a.id: np.round(np.column_stack([HISTORY_T, a.past]), 4).tolist() for a in world.agents}},
        "speed_limit": round(world.speed_limit, 4),
    }
    if world.steering is not None:
        scene["ego"]["steering_angle"] = round(world.steering, 6)
    if world.red is not None:
        # The stop line at the box entry and the light of the route's connector lane (constant).
        scene["stop_lines"] = [np.round(p, 3).tolist() for p in lay.stop_lines]
        scene["traffic_lights"] = [{"lane_id": "connector", "red": [bool(world.red)] * 9}]
    return scene


#: The command's look-ahead along the route (m) and its turn threshold.
COMMAND_LOOKAHEAD, COMMAND_TURN_DEG = 30.0, 20.0


def _route_command(route: Path2D) -> str:
    """``left`` / ``right`` when the route's heading ``COMMAND_LOOKAHEAD`` m ahead of the ego differs
    from its heading at the ego by more than ``COMMAND_TURN_DEG``; else ``straight``. It reads the
    road only, not where the expert goes."""
    s0 = _shift(route, 0)
    _, _, h0 = route.at(s0)
    _, _, h1 = route.at(s0 + COMMAND_LOOKAHEAD)
    turn = float(wrap_angle(h1 - h0))
    return "left" if turn > np.radians(COMMAND_TURN_DEG) else "right" if turn < -np.radians(COMMAND_TURN_DEG) else "straight"

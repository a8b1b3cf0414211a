"""The description text of a scene: the manoeuvre first, then the hazards behind it."""

from __future__ import annotations

import numpy as np

from laviplan.data.synth.road.scene import (
    ARROW,
    BARRICADE,
    CONE,
    DRUM,
    SIGN,
    VEHICLE,
    WORKER,
    RoadObject,
    RoadScene,
)

__all__ = ["describe"]

_PLURAL = {
    CONE: "cones",
    DRUM: "drums",
    BARRICADE: "barricades",
    SIGN: "work-zone signs",
    ARROW: "an arrow board",
    VEHICLE: "a work vehicle",
    WORKER: "workers",
}
_SINGULAR = {
    CONE: "a cone",
    DRUM: "a drum",
    BARRICADE: "a barricade",
    SIGN: "a work-zone sign",
    ARROW: "an arrow board",
    VEHICLE: "a work vehicle",
    WORKER: "a worker",
}


def _lane_name(scene: RoadScene, lane: int) -> str:
    if lane == scene.ego_lane:
        return "our lane"
    rel = lane - scene.ego_lane
    side = "right" if rel > 0 else "left"
    return f"the {side} lane" if abs(rel) == 1 else f"the lane two to the {side}"


def _join(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _hazards(scene: RoadScene, objs: list[RoadObject]) -> str:
    kinds: dict[str, int] = {}
    for o in objs:
        kinds[o.kind] = kinds.get(o.kind, 0) + 1
    order = [CONE, DRUM, BARRICADE, VEHICLE, WORKER, ARROW, SIGN]
    names = [(_PLURAL if kinds[k] > 1 else _SINGULAR)[k] for k in order if k in kinds]
    return _join(names)


def describe(scene: RoadScene, visible: list[RoadObject]) -> str:
    """The templated reasoning: the manoeuvre, then the hazards behind it; consistent with the path.

    "Shift left into the open lane: cones close our lane ahead."
    """
    bend = ""
    if abs(scene.curvature) >= 0.003:
        bend = "right" if scene.curvature > 0 else "left"
    prefix = {"night": "At night, ", "dusk": "At dusk, "}.get(scene.daytime, "")
    if scene.weather == "fog":
        prefix = "In fog, " if not prefix else prefix[:-2] + " in fog, "
    elif scene.weather == "rain":
        prefix = "In the rain, " if not prefix else prefix[:-2] + " in the rain, "
    in_lane = [o for o in visible if o.lane is not None]
    shoulder = [o for o in visible if o.lane is None]
    parts = []
    if scene.closed_lane is not None and in_lane:
        verb = "close" if len(in_lane) > 1 else "closes"
        parts.append(
            f"{_hazards(scene, in_lane)} {verb} {_lane_name(scene, scene.closed_lane)} ahead"
        )
    elif scene.closed_lane is not None:
        parts.append(f"{_lane_name(scene, scene.closed_lane)} is closed ahead")
    if shoulder:
        side = "right" if np.mean([o.x - scene.road_x(o.z) for o in shoulder]) > 0 else "left"
        parts.append(f"{_hazards(scene, shoulder)} on the {side} shoulder")
    if bend:
        parts.append(f"the road curves {bend}")
    if not parts:
        parts.append("the road ahead is clear")
    scene_txt = _join(parts)
    if scene.shift:
        side = "right" if scene.shift > 0 else "left"
        act = f"shift {side} into the open lane"
        if bend:
            act += f" and follow the curve {bend}"
    elif bend:
        act = f"keep our lane and follow the curve {bend}"
    elif scene.closed_lane is not None or shoulder:
        act = "keep our lane and pass the work zone"
    else:
        act = "keep straight in our lane"
    # The manoeuvre comes first ("decide, then justify"): the deciding words then sit at a fixed
    # place, right after <think>, where a small model trained from scratch learns them from the
    # image (hazards-first, tiny models stayed image-blind: they answered one manoeuvre for every scene).
    scene_txt = prefix + scene_txt
    return f"{act[0].upper()}{act[1:]}: {scene_txt[0].lower()}{scene_txt[1:]}."

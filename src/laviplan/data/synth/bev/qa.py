"""The templated questions and answers of a synth-bev scene (the ``qa`` field, the template
teacher's answers): semantic questions (the traffic ahead, the kind of road) and driving ones
(turn, lane change, stop, the next primitive), each answer naming only what the picture (within
``VIEW``) or the prompt shows; the last answer is the log's primitive, the label.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from laviplan.data.synth.bev.agents import _Agent
from laviplan.data.synth.bev.paths import VIEW


def _in_view(agent: _Agent) -> bool:
    x, y = agent.poses[0, :2]
    return bool(VIEW[0] <= x <= VIEW[1] and abs(y) <= VIEW[2])


def _qa(f: dict[str, Any], primitive: str) -> list[dict[str, str]]:
    """Templated QA from the world and what the expert did. Each answer names only what the picture
    (within :data:`VIEW`) or the prompt (speed, acceleration, speed limit, command) shows; the last
    answer is the expert's primitive, the label."""
    ahead = []
    if "lead" in f:
        state, g = f["lead"]
        ahead.append(f"a {state} vehicle {g:.0f} m ahead in the ego lane")
    if "pedestrian" in f:
        ahead.append(f"a pedestrian crossing about {f['pedestrian']:.0f} m ahead")
    if "workzone" in f:
        ahead.append(f"work-zone cones and a barrier blocking the ego lane {f['workzone']:.0f} m ahead")
    if "workzone_beside" in f:
        side, g = f["workzone_beside"]
        ahead.append(f"work-zone cones and a barrier blocking the lane to the {side}"
                     + (f" {g:.0f} m ahead" if g >= 0.5 else ", beside the ego"))
    if f["red"] is True:
        ahead.append("a red light at the stop line, with cross traffic")
    elif f["red"] is False:
        ahead.append("a green light at the stop line")
    roles = Counter(a.role for a in f["agents"] if _in_view(a))
    if roles.get("queue"):
        ahead.append(f"{roles['queue']} stopped vehicle(s) in the other lane(s)")
    if roles.get("oncoming"):
        ahead.append(f"{roles['oncoming']} oncoming vehicle(s)")
    if roles.get("parked"):
        ahead.append(f"{roles['parked']} parked car(s) on the right")
    condition = ("The traffic ahead: " + "; ".join(ahead) + ".") if ahead else "The road ahead is clear."
    if f["kind"] == "intersection":
        road = f"A four-way intersection about {f['box']:.0f} m ahead; the route goes {f['command']}."
    elif f["kind"] == "curve":
        road = f"A road curving to the {'left' if f['curve'] > 0 else 'right'} with {f['n_same']} lane(s) in the ego direction."
    else:
        road = f"A straight road with {f['n_same']} lane(s) in the ego direction."
    qa = [
        {"family": "semantic", "question": "What is the traffic condition ahead?", "answer": condition},
        {"family": "semantic", "question": "What kind of road is the ego vehicle on?", "answer": road},
    ]
    for turn in ("left", "right"):
        if f["command"] == turn:
            why = "the route turns " + turn + (" at the intersection ahead." if f["kind"] == "intersection" else " along the road.")
            ans = f"Yes, {why}"
        else:
            ans = f"No, the route goes {f['command']}" + (", not " + turn + "." if f["command"] != "unknown" else ".")
        qa.append({"family": "driving", "question": f"Should the ego vehicle prepare for a {turn} turn? Why?", "answer": ans})
    if "change" in f:
        qa.append({"family": "driving", "question": "Should the ego vehicle change lanes? Why?",
                   "answer": f"Yes, to the {f['change']}, to pass the work zone blocking its lane."})
    else:
        reason = ("no lane beside it is free to pass the work zone" if "workzone" in f else
                  "the other lanes are queued too" if roles.get("queue") else "its lane leads along the route")
        qa.append({"family": "driving", "question": "Should the ego vehicle change lanes? Why?",
                   "answer": f"No, {reason}."})
    if f["v_end"] < 0.5:
        cause = ("the stopped vehicle ahead" if f.get("lead", ("",))[0] == "stopped" else "the crossing pedestrian"
                 if "pedestrian" in f else "the work zone" if "workzone" in f else "the red light"
                 if f["red"] else "the vehicle ahead")
        qa.append({"family": "driving", "question": "Should the ego vehicle stop? Why?", "answer": f"Yes, for {cause}."})
    else:
        v, limit = f["v0"], f["speed_limit"]
        rel = "below" if v < limit - 1.0 else "above" if v > limit + 1.0 else "at"
        qa.append({"family": "driving", "question": "Should the ego vehicle stop? Why?",
                   "answer": f"No, its path is free to proceed; its speed {v:.1f} m/s is {rel} the "
                             f"{limit:.1f} m/s speed limit."})
    qa.append({"family": "driving", "question": "What should the ego vehicle do next?",
               "answer": f"{primitive}"})
    return qa

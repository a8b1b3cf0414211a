"""Procedural BEV scenes for Driving with Advice (``laviplan data synth-bev``).

Layouts (right-hand traffic, lanes 3.5 m wide, everything in the ego rear-axle frame at t=0):

- ``straight``: 1-3 lanes in the ego direction, 0-2 oncoming lanes, optional parking strip;
- ``curve``: the same road bending left or right (radius 30-120 m) after a short straight;
- ``intersection``: a 4-way crossing 1-40 m ahead; the route turns left, right or goes straight
  (the driving ``command``). The crossing box (where the roads overlap) is the scene's
  ``intersections`` polygon, which switches on the PDM score's intersection rule for TTC; a stop
  line at its entry (``stop_lines``) and the light of the route's connector lane
  (``traffic_lights``, red in ``red_light`` scenes, with cross traffic, green otherwise).

Lanes carry NAVSIM v2's ``on_route`` (the lanes of the ego direction; at an intersection the
approach lanes, the route's ``connector`` and the exit lanes of the command) and ``kind`` (the
connector is the one ``lane_connector``).

Each lane has a speed limit (``speed_limit``, m/s, stated in the advisor prompt as a map gives it).

A scene is drawn in two parts, from two random streams:

1. **The world** (:class:`_World`), everything a model may read: layout, scenario, speed limit,
   agents (lead vehicles moving or stopped at the end of a queue, traffic in the other lanes,
   oncoming traffic, parked cars, crossing pedestrians, work-zone drums and a barrier blocking the
   ego lane, cross traffic), and the past. The ego drove its lane with a constant acceleration
   (a driver's own variation, drawn in [-1, 1] m/s^2, 0 at rest), and the present ``ego``
   velocity and acceleration are what that past measures at t = 0; agents keep their speed along
   their paths. ``history`` stores both at t = -1.5, -1.0, -0.5, 0 s (NAVSIM's frames), and every
   agent's track runs through the past into its 4 s future (41 poses at 0.1 s).
2. **The expert's intent** (:class:`Intent`: desired speed, lane change, stopping), read off the
   world by :func:`expert_intent`: the desired speed is the speed limit, a work zone is passed in
   the free lane beside it (the left one where there is one), a red light is stopped for.

Two drivers drive the intent, from the same present and past (the world's, the ego's state at
t = 0 and the map), as in NAVSIM, where the logged human is scored against the PDM-Closed
reference:

- **The reference** (the scene's ``reference``, EP's normaliser): a rule-based planner along its
  path (lane keeping, the lane change, or the turn of the command): an IDM speed controller from
  the present state (its acceleration moves from the present one at most 3 m/s^3; braking capped
  at 3.8 m/s^2) that follows leads, stops for stopped leads, pedestrians in its corridor,
  blockers and red lights, and slows for curvature (lateral acceleration <= 2.5 m/s^2). A draw
  whose reference touches an agent, leaves the drivable area, does not finish its lane change
  within 4 s or scores below PDMS 1 is re-drawn (the ``rejected`` count); the filter reads the
  reference only.
- **The log** (the scene's ``expert``, the schema's name for the logged trajectory; the label's
  source): a human-like driver (:class:`Driver`, drawn per drive from ``[seed, i, 2]``) with its
  own preferred speed (a share of the limit), time gap and standstill gap, comfort limits, a
  reaction delay (it sees the others as they were a reaction time earlier) and an imperfect lane
  centring, on the same intent. It is never checked or filtered: its collisions and slow
  progress are kept. ``log="rule-based"`` makes the reference the log (``reference`` null),
  which gives the scenes of earlier versions byte for byte.

Every scene carries the generator extras of the schema: ``image`` (the BEV raster PNG of
:func:`laviplan.data.raster.render_bev`), ``primitive`` (the label: the logged 8 poses read
against the route, :func:`laviplan.actions.classify_on_route`), ``lane_change`` (``left`` /
``right`` when the log changes lanes within its 4 s, so that its label is a lane change), ``qa`` (templated semantic and driving questions,
answered naming only what the picture and the prompt show) and ``split``.

A scene can start a drive (:func:`follow_up_frames`, ``synth-bev --follow-up-frames K``): its
next frames at +0.5 s are the same world re-expressed in the frame of the expert's rear axle
then, the ego's history taken from the expert's plans as driven, each with its own expert (the
same driver, the same intent) and the drive's ``log_name`` / ``timestamp_us`` / ``prev_token``, so
that NAVSIM v2's two-frame extended comfort can be scored. Lights stay constant.

The package, one module per concern (each imports only the ones above it):
:mod:`~laviplan.data.synth.bev.paths` (time grids, :class:`Path2D`, frame changes, odometry),
:mod:`~laviplan.data.synth.bev.layout` (roads and intersections),
:mod:`~laviplan.data.synth.bev.agents` (agents of each scenario),
:mod:`~laviplan.data.synth.bev.world` (the world: present and past),
:mod:`~laviplan.data.synth.bev.expert` (the intent, the reference planner and the logged driver),
:mod:`~laviplan.data.synth.bev.qa` (templated QA),
:mod:`~laviplan.data.synth.bev.scene` (one scene: drive, check, write the dict),
:mod:`~laviplan.data.synth.bev.frames` (the follow-up frames of a drive) and
:mod:`~laviplan.data.synth.bev.writer` (the dataset and its files).
"""

from __future__ import annotations

from laviplan.data.raster import render_bev
from laviplan.data.synth.bev.expert import DRIVER_RANGES, Driver, Intent, draw_driver, expert_intent
from laviplan.data.synth.bev.frames import follow_up_frames
from laviplan.data.synth.bev.paths import (
    DS,
    DT,
    FRAME_DT,
    FRAME_STEPS,
    HISTORY_T,
    LANE_W,
    MAX_FOLLOW_UP,
    N_PAST,
    SPEED_LIMITS_KMH,
    T_AGENT,
    T_TRACK,
    VIEW,
    Path2D,
)
from laviplan.data.synth.bev.scene import COMMAND_LOOKAHEAD, COMMAND_TURN_DEG, LOGS, generate_scene
from laviplan.data.synth.bev.writer import generate_scenes, synth_bev
from laviplan.metrics.pdms import FRONT as EGO_FRONT
from laviplan.metrics.pdms import REAR as EGO_REAR

__all__ = ["generate_scene", "generate_scenes", "follow_up_frames", "synth_bev", "render_bev", "EGO_FRONT", "EGO_REAR",
           "MAX_FOLLOW_UP", "Driver", "DRIVER_RANGES", "draw_driver", "LOGS", "Intent", "expert_intent", "Path2D",
           "LANE_W", "DT", "DS", "T_AGENT", "HISTORY_T", "N_PAST", "FRAME_DT", "FRAME_STEPS", "T_TRACK",
           "SPEED_LIMITS_KMH", "VIEW", "COMMAND_LOOKAHEAD", "COMMAND_TURN_DEG"]

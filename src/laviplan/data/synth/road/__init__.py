"""Synthetic work-zone scenes written in the official ROADWork pathways format.

``laviplan data synth-road --out DIR`` writes::

    DIR/images/synth_s<seed>_<i>.jpg
    DIR/annotations/trajectories_{train,val}_equidistant.json     (official schema)
    DIR/scene/annotations/instances_{train,val}_gps_split.json     (COCO-like scene tags)
    DIR/coda_lm/{test/images/*.jpg, CODA-LM/Mini/test_*.json}      (optional OOD scenes)

so :func:`laviplan.data.roadwork.load_roadwork` reads it exactly like the real download.

A scene is a forward camera over a flat road (pinhole camera at 1.6 m, horizon at 36 % of the
height). The road has 2 to 4 lanes, is straight or curved (constant curvature), and may hold a
work zone: a taper of cones, drums or barricades that closes a lane, with signs, an arrow board,
a work vehicle and workers. The ground-truth path is the one a careful driver takes: keep the lane,
follow the curve, and shift into the open neighbour lane before a closure of the ego lane. Points
are projected to pixels, ordered near-to-far and equally spaced by image arc length. The
``description`` names the manoeuvre and the hazards behind it ("Shift left into the open lane:
cones close our lane ahead."), so it is a consistent SFT reasoning target. Rain, fog, dusk and night
variants are drawn on a share of the scenes (all of the CODA-LM-style OOD scenes).

Every scene draws from its own generator ``np.random.default_rng([seed, index])``: a dataset is
a pure function of ``(seed, n, config)``, and scene ``i`` does not depend on ``n``.

The package, by concern:

- :mod:`~laviplan.data.synth.road.scene`: the camera, :class:`RoadScene` and its geometry;
- :mod:`~laviplan.data.synth.road.sampling`: :func:`make_scene` (layout, work zone, path, weather);
- :mod:`~laviplan.data.synth.road.draw`: :func:`render_scene` (OpenCV, one function per object kind);
- :mod:`~laviplan.data.synth.road.describe`: :func:`describe`, the description text;
- :mod:`~laviplan.data.synth.road.writers`: :class:`SynthRoadConfig`, :func:`scene_record` and
  :func:`generate_road_dataset` (the ROADWork pathways files and the CODA-LM-style OOD scenes).
"""

from laviplan.data.synth.road.describe import describe
from laviplan.data.synth.road.draw import render_scene
from laviplan.data.synth.road.sampling import make_scene
from laviplan.data.synth.road.scene import RoadObject, RoadScene
from laviplan.data.synth.road.writers import SynthRoadConfig, generate_road_dataset, scene_record

__all__ = [
    "SynthRoadConfig",
    "RoadScene",
    "RoadObject",
    "make_scene",
    "render_scene",
    "describe",
    "scene_record",
    "generate_road_dataset",
]

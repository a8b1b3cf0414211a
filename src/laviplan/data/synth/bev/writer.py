"""The synth-bev dataset: :func:`generate_scenes` draws ``n`` scenes (and their drives) from
the per-scene random streams ``[seed, i]`` (world), ``[seed, i, 1]`` (intent) and ``[seed, i, 2]``
(the logged driver), with their splits and generation stats, and :func:`synth_bev` writes them
as ``scenes.jsonl``, the BEV raster PNGs (:func:`laviplan.data.raster.render_bev`) and
``summary.json`` (``laviplan data synth-bev``).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from laviplan.data.raster import render_bev
from laviplan.data.scenes import Scene, write_scenes
from laviplan.data.synth.bev.expert import draw_driver
from laviplan.data.synth.bev.frames import follow_up_frames
from laviplan.data.synth.bev.paths import FRAME_DT, MAX_FOLLOW_UP
from laviplan.data.synth.bev.scene import generate_scene


def _split(i: int) -> str:
    r = i % 10
    return "train" if r < 8 else "val" if r == 8 else "test"


def generate_scenes(n: int, seed: int = 0, max_tries: int = 20,
                    follow_up: int = 0, log: str = "human") -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``n`` scene dicts (no images) and generation stats. Deterministic in ``seed``: scene ``i``
    draws its world from the stream ``[seed, i]``, the planner's intent from ``[seed, i, 1]`` and
    the logged human driver (``log="human"``, :class:`Driver`) from ``[seed, i, 2]``; the re-draw
    filter reads the rule-based planner (the ``reference``) only, so ``log="rule-based"`` keeps
    the same worlds and writes the scenes of earlier versions (the planner as the log).

    With ``follow_up`` = K > 0 each scene starts a drive: it is followed by the next K frames of
    the drive (:func:`follow_up_frames`, tokens ``<token>-f1`` ..; fewer where the drive ends
    early), and every frame of the drive carries ``log_name`` (the first frame's token),
    ``timestamp_us`` (500,000 us apart from 0), ``prev_token`` (the frame before) and
    ``scene_type: original``, and the split of its first frame. With K = 0 (the default) none of
    these fields is written and the scenes are those of earlier versions.

    Stats: ``rejected`` draws, ``layouts`` (kind/scenario counts) and ``pose_only_differs``, the
    labels that the pose-only reading (:func:`laviplan.actions.classify_trajectory`) would give
    differently, by ``"pose-only -> map-aware"`` pair (first frames only); with K > 0 also
    ``frames`` (all frames) and ``drives_ended_early`` (by reason).
    """
    if not 0 <= follow_up <= MAX_FOLLOW_UP:
        raise ValueError(f"follow_up must be in 0 .. {MAX_FOLLOW_UP} frames, got {follow_up}")
    scenes, rejected = [], 0
    kinds: Counter = Counter()
    changed: Counter = Counter()
    ended: Counter = Counter()
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        intent_rng = np.random.default_rng([seed, i, 1])
        driver = draw_driver(np.random.default_rng([seed, i, 2])) if log == "human" else None
        for _ in range(max_tries):
            out = generate_scene(rng, f"synth-bev-{seed}-{i:06d}", intent_rng=intent_rng, log=log, driver=driver)
            if out is not None:
                break
            rejected += 1
        else:
            raise RuntimeError(f"scene {i}: the expert failed {max_tries} draws in a row")
        scene, facts = out
        kinds[f"{facts['kind']}/{facts['scenario']}"] += 1
        if facts["primitive_pose_only"] != scene["primitive"]:
            changed[f"{facts['primitive_pose_only']} -> {scene['primitive']}"] += 1
        drive = [scene]
        if follow_up:
            later, why = follow_up_frames(out, follow_up)
            drive += [d for d, _ in later]
            ended[why] += why is not None
            for j, d in enumerate(drive):
                d.update(log_name=scene["token"], timestamp_us=j * int(FRAME_DT * 1e6), scene_type="original")
                if j:
                    d["prev_token"] = drive[j - 1]["token"]
        for d in drive:
            d["split"] = _split(i)
        scenes += drive
    stats = {"rejected": rejected, "layouts": dict(sorted(kinds.items())),
             "pose_only_differs": dict(changed.most_common())}
    if follow_up:
        stats.update(frames=len(scenes), drives_ended_early={k: v for k, v in ended.items() if k})
    return scenes, stats


def synth_bev(out: str | Path, n: int = 2000, seed: int = 0, image_size: int = 224, meters: float = 64.0,
              progress: bool = True, follow_up_frames: int = 0, log: str = "human") -> dict[str, Any]:
    """Write ``out/scenes.jsonl``, ``out/images/<token>.png`` and ``out/summary.json``; with
    ``follow_up_frames`` = K > 0, each of the ``n`` scenes is followed by the next K frames of its
    drive (:func:`generate_scenes`). ``log``: the logged trajectory, ``human`` (a human driver's,
    the rule-based planner in ``reference``) or ``rule-based`` (the planner's: earlier versions).

    Returns the summary: counts per split, layout/scenario and primitive (over all frames), and
    rejected draws.
    """
    import cv2
    from tqdm import tqdm

    from laviplan.config import write_json_atomic

    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    scenes, stats = generate_scenes(n, seed, follow_up=follow_up_frames, log=log)
    validated = []
    for d in tqdm(scenes, desc="synth-bev", disable=not progress):
        d["image"] = f"images/{d['token']}.png"
        sc = Scene.model_validate(d)
        img = render_bev(sc, size=image_size, meters=meters)
        cv2.imwrite(str(out / d["image"]), img[..., ::-1])
        validated.append(sc)
    write_scenes(out / "scenes.jsonl", validated)
    prim = Counter(s.primitive for s in validated)
    summary = {
        "n": n,
        "seed": seed,
        "image_size": image_size,
        "meters": meters,
        **({"follow_up_frames": follow_up_frames} if follow_up_frames else {}),
        "log": log,
        "splits": dict(Counter(s.split for s in validated)),
        "lane_changes": dict(Counter(str(d.get("lane_change")) for d in scenes if d.get("lane_change"))),
        "primitives": dict(sorted(prim.items(), key=lambda kv: -kv[1])),
        "directions": dict(Counter(p.split(",")[0].strip("<") for p in prim.elements())),
        "speeds": dict(Counter(p.split(",")[1].strip(" >") for p in prim.elements())),
        **stats,
    }
    write_json_atomic(out / "summary.json", summary)
    return summary

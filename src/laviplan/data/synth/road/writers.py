"""The two dataset formats synth-road writes: ROADWork pathways (trajectories, scene tags, images)
and CODA-LM-style OOD scenes; the generator's settings and the per-scene record."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from laviplan.config import ConfigError, StrictModel, write_json_atomic
from laviplan.data.roadwork import resample_polyline
from laviplan.data.synth.road.describe import _SINGULAR, _lane_name, describe
from laviplan.data.synth.road.draw import render_scene
from laviplan.data.synth.road.sampling import make_scene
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
    _box,
)

__all__ = ["SynthRoadConfig", "scene_record", "generate_road_dataset"]


class SynthRoadConfig(StrictModel):
    """Settings of the synthetic ROADWork-format generator."""

    n: int = Field(default=2000, ge=1, description="number of pathway scenes (train + val)")
    seed: int = Field(default=0, description="dataset seed; scene i uses rng([seed, i])")
    width: int = Field(default=320, ge=64, le=4096, description="image width in pixels")
    height: int = Field(default=192, ge=48, le=4096, description="image height in pixels")
    val_fraction: float = Field(
        default=0.2, ge=0, lt=1, description="share written to the val file"
    )
    points_per_path: int = Field(default=20, ge=2, description="points written per trajectory")
    weather_fraction: float = Field(
        default=0.15,
        ge=0,
        le=1,
        description="share of pathway scenes with rain, fog, dusk or night",
    )
    coda_n: int = Field(default=0, ge=0, description="CODA-LM-style OOD scenes to write (0: none)")
    jpeg_quality: int = Field(default=90, ge=10, le=100, description="JPEG quality of the images")


def _bbox(scene: RoadScene, obj: RoadObject) -> list[float] | None:
    size = {
        CONE: (0.4, 0.75),
        DRUM: (0.6, 1.0),
        BARRICADE: (1.6, 1.1),
        SIGN: (0.9, 2.2),
        ARROW: (2.0, 2.4),
        VEHICLE: (2.3, 2.6),
        WORKER: (0.5, 1.75),
    }[obj.kind]
    x0, y0, x1, y1 = _box(scene, obj.x, obj.z, *size)
    x0, y0 = max(x0, 0.0), max(y0, 0.0)
    x1, y1 = min(x1, scene.width - 1.0), min(y1, scene.height - 1.0)
    if x1 - x0 < 1 or y1 - y0 < 1:
        return None
    return [round(x0, 1), round(y0, 1), round(x1 - x0, 1), round(y1 - y0, 1)]


def _visible(scene: RoadScene) -> list[tuple[RoadObject, list[float]]]:
    out = []
    for o in scene.objects:
        if o.z <= scene.z_near:
            continue
        b = _bbox(scene, o)
        if b is not None:
            out.append((o, b))
    return out


def scene_record(scene: RoadScene, sid: str, image_rel: str, num_points: int) -> tuple[dict, dict]:
    """(ROADWork pathway record, scene-annotation image entry) for a scene."""
    vis = _visible(scene)
    traj = scene.trajectory(num_points)
    desc = describe(scene, [o for o, _ in vis])
    record = {
        "id": sid,
        "image": image_rel,
        "description": desc,
        "objects": [{"category_id": o.kind, "bbox": b, "score": 1.0} for o, b in vis],
        "trajectory": [{"x": round(float(x), 2), "y": round(float(y), 2)} for x, y in traj],
    }
    tags = {
        "travel_alteration": ["lane_shift"]
        if scene.shift
        else (["lane_closure"] if scene.closed_lane is not None else []),
        "weather": scene.weather,
        "daytime": scene.daytime,
        "scene_environment": "highway" if scene.n_lanes >= 3 else "suburban",
    }
    entry = {
        "file_name": Path(image_rel).name,
        "width": scene.width,
        "height": scene.height,
        "scene_description": desc,
        "scene_level_tags": tags,
    }
    return record, entry


# --------------------------------------------------------------------------- dataset


def _write_jpeg(path: Path, img: np.ndarray, quality: int) -> None:
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise OSError(f"could not encode {path}")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def generate_road_dataset(
    out: str | os.PathLike, cfg: SynthRoadConfig | None = None, progress: bool = True
) -> dict[str, Any]:
    """Write the synthetic dataset to ``out`` (see the module docstring); returns its summary.

    The summary (also written to ``out/summary.json``) holds the counts per split, the Easy/Hard
    counts at the 0.04 threshold, and the weather mix.
    """
    from tqdm import tqdm

    from laviplan.metrics import HARD_THRESHOLD, lateral_std

    cfg = cfg or SynthRoadConfig()
    out = Path(out)
    ann_dir = out / "annotations"
    for f in ("train", "val"):
        if (ann_dir / f"trajectories_{f}_equidistant.json").exists():
            raise ConfigError(f"{out} already holds a dataset; choose an empty --out folder")
    (out / "images").mkdir(parents=True, exist_ok=True)
    n_val = int(round(cfg.n * cfg.val_fraction))
    records: dict[str, list] = {"train": [], "val": []}
    entries: dict[str, list] = {"train": [], "val": []}
    stds = []
    weather: dict[str, int] = {}
    for i in tqdm(range(cfg.n), desc="synth-road", disable=not progress, mininterval=1.0):
        rng = np.random.default_rng([cfg.seed, i])
        scene = make_scene(rng, cfg.width, cfg.height, cfg.weather_fraction)
        sid = f"synth_s{cfg.seed}_{i:05d}"
        rel = f"images/{sid}.jpg"
        _write_jpeg(out / rel, render_scene(scene), cfg.jpeg_quality)
        rec, entry = scene_record(scene, sid, rel, cfg.points_per_path)
        split = "val" if i >= cfg.n - n_val else "train"
        entry["id"] = len(entries[split]) + 1
        records[split].append(rec)
        entries[split].append(entry)
        written = np.array([[p["x"], p["y"]] for p in rec["trajectory"]])
        # Counted as the loader will see the path (re-spaced along its chords).
        stds.append(float(lateral_std(resample_polyline(written, cfg.points_per_path), cfg.width)))
        key = f"{scene.weather}/{scene.daytime}"
        weather[key] = weather.get(key, 0) + 1
    cats = [CONE, DRUM, BARRICADE, SIGN, ARROW, VEHICLE, WORKER]
    for split in ("train", "val"):
        coco_ann = []
        for entry, rec in zip(entries[split], records[split]):
            for o in rec["objects"]:
                coco_ann.append(
                    {
                        "id": len(coco_ann) + 1,
                        "image_id": entry["id"],
                        "category_id": cats.index(o["category_id"]) + 1,
                        "bbox": o["bbox"],
                    }
                )
        write_json_atomic(
            out / "scene" / "annotations" / f"instances_{split}_gps_split.json",
            {
                "images": entries[split],
                "annotations": coco_ann,
                "categories": [{"id": k + 1, "name": c} for k, c in enumerate(cats)],
            },
        )
        write_json_atomic(ann_dir / f"trajectories_{split}_equidistant.json", records[split])
    hard = int((np.asarray(stds) > HARD_THRESHOLD).sum())
    summary = {
        "n": cfg.n,
        "train": len(records["train"]),
        "val": len(records["val"]),
        "easy": cfg.n - hard,
        "hard": hard,
        "hard_threshold": HARD_THRESHOLD,
        "lateral_std_median": float(np.median(stds)),
        "weather_daytime": dict(sorted(weather.items())),
        "config": cfg.model_dump(),
    }
    if cfg.coda_n:
        summary["coda_lm"] = _write_coda(out / "coda_lm", cfg, progress)
    write_json_atomic(out / "summary.json", summary)
    return summary


def _write_coda(root: Path, cfg: SynthRoadConfig, progress: bool) -> dict[str, int]:
    """CODA-LM-style OOD scenes: ``test/images/NNNN.jpg`` + ``CODA-LM/Mini/test_NNNN.json``."""
    from tqdm import tqdm

    (root / "test" / "images").mkdir(parents=True, exist_ok=True)
    ann = root / "CODA-LM" / "Mini"
    ann.mkdir(parents=True, exist_ok=True)
    groups = {
        CONE: "traffic cones",
        DRUM: "barriers",
        BARRICADE: "barriers",
        SIGN: "traffic signs",
        ARROW: "traffic signs",
        VEHICLE: "vehicles",
        WORKER: "vulnerable_road_users",
    }
    for i in tqdm(range(cfg.coda_n), desc="synth-coda", disable=not progress, mininterval=1.0):
        rng = np.random.default_rng([cfg.seed, 1_000_000 + i])
        scene = make_scene(rng, cfg.width, cfg.height, weather_p=1.0)
        _write_jpeg(
            root / "test" / "images" / f"{i:04d}.jpg", render_scene(scene), cfg.jpeg_quality
        )
        vis = _visible(scene)
        desc = describe(scene, [o for o, _ in vis])
        general: dict[str, Any] = {
            k: []
            for k in (
                "vehicles",
                "vulnerable_road_users",
                "traffic signs",
                "traffic lights",
                "traffic cones",
                "barriers",
                "other objects",
            )
        }
        region = {}
        for o, b in vis:
            where = (
                "in our lane"
                if o.lane == scene.ego_lane
                else ("on the shoulder" if o.lane is None else f"in {_lane_name(scene, o.lane)}")
            )
            item = {
                "description": f"{_SINGULAR[o.kind].capitalize()} {where}, "
                f"about {o.z:.0f} m ahead.",
                "explanation": "It narrows the drivable space; keep a safe distance."
                if o.lane is not None
                else "It marks the work zone edge; stay clear of it.",
            }
            general[groups[o.kind]].append(item)
            if len(region) < 3 and o.kind in (VEHICLE, WORKER, BARRICADE):
                region[str(len(region) + 1)] = {
                    "description and explanation": f"{item['description']} {item['explanation']}",
                    "box": b,
                    "category_name": o.kind.lower(),
                }
        general["description and explanation"] = desc
        action = desc.split("; ", 1)[-1].rstrip(".")
        data = {
            "general_perception": general,
            "region_perception": region,
            "driving_suggestion": f"Slow down for the work zone and {action}."
            if vis
            else f"{action[0].upper()}{action[1:]}.",
        }
        write_json_atomic(ann / f"test_{i:04d}.json", data)
    return {"n": cfg.coda_n}

"""ROADWork pathways: the official ``trajectories_{train,val}_equidistant.json``, read as it is.

Each record of the official file (a JSON list) looks like::

    {"id": "...", "image": "images/<name>.jpg", "description": "<text>" | "No Description",
     "objects": [{"category_id": "Cone", "bbox": [x, y, w, h], "score": 0.9}, ...],
     "trajectory": [{"x": px, "y": px}, ...]}

:func:`load_roadwork` turns it into :class:`RoadworkSample` objects:

- image sizes are read from the image files (never assumed);
- each path is resampled by arc length in the image plane to ``num_points`` points and ordered
  near-to-far (the near end is the one lower in the image, larger ``y``);
- ``"No Description"`` becomes ``None``;
- scene annotations (``instances_*_gps_split.json``, COCO-like) are joined by image file name;
- a bad record (missing or unreadable image, fewer than 2 points, NaN, strings, no trajectory) is
  reported with its id: all offenders at once by default, or skipped and counted with
  ``on_bad_record="skip"``. An image path that escapes the images root is always an error.

Image paths are resolved against ``images_root``; by default that is the folder above the
annotations folder (``pathways/`` for ``pathways/annotations/...json``), where the official
``images/<name>.jpg`` paths point. When ``root / image`` does not exist, ``root / basename`` is
tried too, so ``--images-root pathways/images`` works as well.

>>> resample_polyline([[0.0, 0.0], [0.0, 10.0]], 3).tolist()
[[0.0, 0.0], [0.0, 5.0], [0.0, 10.0]]
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
from pydantic import Field, field_validator, model_validator

from laviplan.config import ConfigError, StrictModel
from laviplan.metrics import HARD_THRESHOLD, is_hard, lateral_std

__all__ = [
    "RoadworkSample",
    "RoadworkDataConfig",
    "RoadworkDataError",
    "load_roadwork",
    "load_roadwork_config",
    "load_scene_annotations",
    "resample_polyline",
    "read_json_file",
    "NO_DESCRIPTION",
]

logger = logging.getLogger(__name__)

#: The official placeholder for an image without a description.
NO_DESCRIPTION = "No Description"
_MAX_LISTED = 20


class RoadworkDataError(ConfigError):
    """A ROADWork file or record that cannot be used (names the file and the record ids)."""


@dataclass
class RoadworkSample:
    """One ROADWork pathway: an image and the ego path drawn on it (pixels, near-to-far)."""

    id: str
    image_path: Path
    width: int
    height: int
    trajectory: np.ndarray
    description: str | None = None
    objects: list[dict] = field(default_factory=list)
    scene: dict | None = None

    @property
    def lateral_std(self) -> float:
        """``std(x / W)`` of the path: the Easy/Hard statistic."""
        return float(lateral_std(self.trajectory, self.width))

    def is_hard(self, threshold: float = HARD_THRESHOLD) -> bool:
        """Hard (curve or shift) iff ``std(x / W) > threshold``."""
        return bool(is_hard(self.trajectory, self.width, threshold))


class RoadworkDataConfig(StrictModel):
    """Where the ROADWork data is and how to read and split it (``data:`` section of a recipe)."""

    annotations: Path | list[Path] = Field(
        description="official trajectories_*_equidistant.json file(s); several files are pooled"
    )
    images_root: Path | None = Field(
        default=None,
        description="folder the records' 'image' paths are relative to; default: the folder "
        "above the annotations folder (ROADWork's pathways/)",
    )
    num_points: int = Field(default=20, ge=2, description="points per path after resampling")
    on_bad_record: Literal["fail", "skip"] = Field(
        default="fail", description="fail: list the bad records and stop; skip: drop and count them"
    )
    scene_annotations: Path | list[Path] | None = Field(
        default=None,
        description="optional instances_*_gps_split.json file(s) joined by image name",
    )
    hard_threshold: float = Field(
        default=HARD_THRESHOLD, gt=0, description="Hard iff std(x / W) of the path exceeds this"
    )
    protocol: Literal["official", "pooled"] = Field(
        default="official",
        description="official: SFT/RFT pools hashed from 'annotations' (the official train file), "
        "'val_annotations' (the official val file) held out as the test set; pooled: the paper's "
        "protocol, every file pooled and hashed into SFT/RFT, no held-out test set",
    )
    val_annotations: Path | None = Field(
        default=None,
        description="official val file: the held-out test set (protocol=official) or pooled (protocol=pooled)",
    )
    sft_fraction: float = Field(
        default=0.8, gt=0, lt=1, description="SFT pool: drives with split_unit(drive_key) < this (sha256; laviplan.data.splits)"
    )
    rft_easy_hard: tuple[int, int] = Field(
        default=(6, 4), description="easy:hard ratio of the RFT set, drawn from the RFT pool only (paper's best: 6:4)"
    )
    seed: int = Field(default=0, description="which RFT-pool rows fill the ratio (never moves a row between pools)")

    @model_validator(mode="before")
    @classmethod
    def _legacy_split(cls, v: Any) -> Any:
        """``split: laviplan | official`` (before ``protocol``) still loads: laviplan = pooled."""
        if isinstance(v, dict) and "split" in v and "protocol" not in v:
            v = dict(v)
            old = v.pop("split")
            if old not in ("laviplan", "official"):
                raise ValueError(f"split must be laviplan or official (now: protocol official | pooled), got {old!r}")
            v["protocol"] = "pooled" if old == "laviplan" else "official"
        return v

    @field_validator("rft_easy_hard")
    @classmethod
    def _ratio(cls, v: tuple[int, int]) -> tuple[int, int]:
        if min(v) < 0 or sum(v) == 0:
            raise ValueError("must be two non-negative integers, not both 0")
        return v

    def annotation_files(self) -> list[Path]:
        return list(self.annotations) if isinstance(self.annotations, list) else [self.annotations]


# --------------------------------------------------------------------------- geometry


def resample_polyline(points: Any, num_points: int) -> np.ndarray:
    """``num_points`` points equally spaced by arc length along a polyline (endpoints kept).

    A polyline of zero length (all points equal) gives that point repeated.

    >>> resample_polyline([[0, 0], [3, 4], [3, 14]], 4).tolist()
    [[0.0, 0.0], [3.0, 4.0], [3.0, 9.0], [3.0, 14.0]]
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ValueError(f"expected an (N >= 2, 2) polyline, got shape {p.shape}")
    if num_points < 2:
        raise ValueError(f"num_points must be >= 2, got {num_points}")
    seg = np.sqrt((np.diff(p, axis=0) ** 2).sum(1))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    if total <= 0:
        return np.repeat(p[:1], num_points, axis=0)
    keep = np.concatenate([[True], seg > 0])  # drop repeated points (np.interp needs increasing x)
    cum, p = cum[keep], p[keep]
    s = np.linspace(0.0, total, num_points)
    out = np.stack([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])], axis=1)
    out[0], out[-1] = p[0], p[-1]
    return out


def _near_to_far(p: np.ndarray) -> np.ndarray:
    """Order a path so that it starts at its near end (lower in the image = larger y)."""
    return p[::-1].copy() if p[0, 1] < p[-1, 1] else p


# --------------------------------------------------------------------------- files


def read_json_file(path: str | os.PathLike, what: str = "annotations") -> Any:
    """``json.load`` with one-line errors naming the file, line and column."""
    p = Path(path)
    if not p.is_file():
        raise RoadworkDataError(f"{what} file not found: {p}")
    try:
        with open(p, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise RoadworkDataError(
            f"{p}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg} "
            "(truncated or corrupt file?)"
        ) from None
    except UnicodeDecodeError as exc:
        raise RoadworkDataError(f"{p}: not UTF-8 text ({exc.reason})") from None


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            w, h = im.size
            im.verify()
    except (OSError, UnidentifiedImageError, SyntaxError) as exc:
        raise ValueError(f"unreadable image {path}: {exc}") from None
    return int(w), int(h)


def _resolve_image(root: Path, image: Any) -> Path:
    """The image file for a record's ``image`` field, refusing paths outside ``root``."""
    if not isinstance(image, str) or not image.strip():
        raise ValueError(f"'image' must be a non-empty string, got {image!r}")
    rel = Path(image)
    if rel.is_absolute() or rel.drive:
        raise _Escape(f"image path {image!r} is absolute; it must be relative to the images root")
    root_r = root.resolve()
    candidates = [root_r / rel, root_r / rel.name]
    for cand in candidates:
        resolved = cand.resolve()
        if not resolved.is_relative_to(root_r):
            raise _Escape(f"image path {image!r} escapes the images root {root_r}")
    for cand in candidates:
        resolved = cand.resolve()
        if resolved.is_file():
            return resolved
    raise ValueError(f"image not found: {candidates[0]}")


class _Escape(ValueError):
    """An image path outside the images root: never skipped."""


def _parse_points(traj: Any) -> np.ndarray:
    if traj is None:
        raise ValueError("no 'trajectory'")
    if not isinstance(traj, list):
        raise ValueError(f"'trajectory' must be a list, got {type(traj).__name__}")
    pts = []
    for k, pt in enumerate(traj):
        if isinstance(pt, dict):
            if "x" not in pt or "y" not in pt:
                raise ValueError(f"trajectory point {k} lacks 'x' or 'y': {pt!r}")
            xy = (pt["x"], pt["y"])
        elif isinstance(pt, (list, tuple)) and len(pt) == 2:
            xy = tuple(pt)
        else:
            raise ValueError(f"trajectory point {k} is not {{'x', 'y'}} or [x, y]: {pt!r}")
        for v in xy:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"trajectory point {k} has a non-number: {pt!r}")
        pts.append((float(xy[0]), float(xy[1])))
    if len(pts) < 2:
        raise ValueError(f"trajectory has {len(pts)} point(s), needs at least 2")
    arr = np.asarray(pts, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ValueError("trajectory has NaN or infinite values")
    return arr


def load_scene_annotations(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
) -> dict[str, dict]:
    """Scene annotations (COCO-like ``instances_*_gps_split.json``) keyed by image file name.

    Each value holds ``scene_description`` and ``scene_level_tags`` (travel_alteration, weather,
    daytime, scene_environment) from the file's ``images`` entries; other keys are ignored.
    """
    files = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    out: dict[str, dict] = {}
    for path in files:
        data = read_json_file(path, "scene annotations")
        images = data.get("images") if isinstance(data, dict) else None
        if not isinstance(images, list):
            raise RoadworkDataError(f"{path}: expected a COCO-like object with an 'images' list")
        for i, img in enumerate(images):
            if not isinstance(img, dict) or not isinstance(img.get("file_name"), str):
                raise RoadworkDataError(f"{path}: images[{i}] has no 'file_name' string")
            tags = img.get("scene_level_tags")
            if tags is not None and not isinstance(tags, dict):
                raise RoadworkDataError(
                    f"{path}: images[{i}] ({img['file_name']}): "
                    "'scene_level_tags' must be an object"
                )
            out[Path(img["file_name"]).name] = {
                "scene_description": img.get("scene_description"),
                "scene_level_tags": tags or {},
            }
    return out


def load_roadwork(
    annotations: str | os.PathLike | Sequence[str | os.PathLike],
    images_root: str | os.PathLike | None = None,
    num_points: int = 20,
    on_bad_record: str = "fail",
    scene_annotations: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
) -> list[RoadworkSample]:
    """Read official ROADWork pathway annotations (one file or several, pooled) into samples.

    See the module docstring for what is normalised. Raises :class:`RoadworkDataError` (a
    :class:`~laviplan.config.ConfigError`) naming the file and the bad record ids.
    """
    if on_bad_record not in ("fail", "skip"):
        raise RoadworkDataError(f"on_bad_record must be 'fail' or 'skip', got {on_bad_record!r}")
    if num_points < 2:
        raise RoadworkDataError(f"num_points must be >= 2, got {num_points}")
    files = (
        [Path(annotations)]
        if isinstance(annotations, (str, os.PathLike))
        else list(map(Path, annotations))
    )
    scenes = load_scene_annotations(scene_annotations) if scene_annotations else None
    samples: list[RoadworkSample] = []
    seen: dict[str, Path] = {}
    bad: list[str] = []
    for path in files:
        records = read_json_file(path)
        if not isinstance(records, list):
            raise RoadworkDataError(
                f"{path}: expected a JSON list of records, got {type(records).__name__}"
            )
        root = Path(images_root) if images_root is not None else path.resolve().parent.parent
        for i, rec in enumerate(records):
            rid = _record_id(rec, i)
            try:
                sample = _sample(rec, rid, root, num_points)
            except _Escape as exc:
                raise RoadworkDataError(f"{path}: record {rid}: {exc}") from None
            except ValueError as exc:
                bad.append(f"{rid}: {exc}")
                continue
            if sample.id in seen:
                raise RoadworkDataError(
                    f"{path}: record {rid}: duplicate id (also in {seen[sample.id]})"
                )
            seen[sample.id] = path
            if scenes is not None:
                sample.scene = scenes.get(sample.image_path.name)
            samples.append(sample)
        if bad and on_bad_record == "fail":
            shown = "; ".join(bad[:_MAX_LISTED])
            more = f" (+{len(bad) - _MAX_LISTED} more)" if len(bad) > _MAX_LISTED else ""
            raise RoadworkDataError(
                f"{path}: {len(bad)} bad record(s): {shown}{more} "
                "(set on_bad_record=skip to drop them)"
            )
    if bad:
        logger.warning("skipped %d bad ROADWork record(s); first: %s", len(bad), bad[0])
    if scenes is not None:
        joined = sum(s.scene is not None for s in samples)
        logger.info("scene annotations joined for %d of %d samples", joined, len(samples))
    return samples


def _record_id(rec: Any, index: int) -> str:
    if isinstance(rec, dict):
        if rec.get("id") is not None and not isinstance(rec.get("id"), (dict, list)):
            return str(rec["id"])
        if isinstance(rec.get("image"), str):
            return Path(rec["image"]).stem
    return f"#{index}"


def _sample(rec: Any, rid: str, root: Path, num_points: int) -> RoadworkSample:
    if not isinstance(rec, dict):
        raise ValueError(f"record is a {type(rec).__name__}, not an object")
    image_path = _resolve_image(root, rec.get("image"))
    points = _parse_points(rec.get("trajectory"))
    width, height = _image_size(image_path)
    desc = rec.get("description")
    if desc is not None and not isinstance(desc, str):
        raise ValueError(f"'description' must be a string, got {type(desc).__name__}")
    if desc is not None and (not desc.strip() or desc.strip() == NO_DESCRIPTION):
        desc = None
    objects = rec.get("objects") or []
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise ValueError("'objects' must be a list of objects")
    traj = resample_polyline(_near_to_far(points), num_points)
    if not math.isfinite(float(traj.sum())):
        raise ValueError("trajectory resampling produced non-finite values")
    return RoadworkSample(
        id=rid,
        image_path=image_path,
        width=width,
        height=height,
        trajectory=traj,
        description=desc,
        objects=objects,
    )


def load_roadwork_config(cfg: RoadworkDataConfig) -> list[RoadworkSample]:
    """All samples of ``cfg.annotations`` (pooled), read with the config's settings."""
    return load_roadwork(
        cfg.annotation_files(),
        images_root=cfg.images_root,
        num_points=cfg.num_points,
        on_bad_record=cfg.on_bad_record,
        scene_annotations=cfg.scene_annotations,
    )

"""CODA-LM: one JSON per image of road corner cases, for qualitative (OOD) prediction dumps.

The official layout (images come from CODA and are downloaded separately)::

    ROOT/val/images/*.jpg               CODA2022 val  (images of CODA-LM Train)
    ROOT/test/images/*.jpg              CODA2022 test (images of CODA-LM Val, Test, Mini)
    ROOT/CODA-LM/{Train,Val,Test,Mini}/{val,test}_NNNN.json

An annotation ``CODA-LM/<Split>/<prefix>_<NNNN>.json`` belongs to the image
``ROOT/<prefix>/images/<NNNN>.jpg``. Its keys are ``general_perception`` (per class a list of
``{description, explanation}``, plus ``"description and explanation"``), ``region_perception``
(region id -> ``{"description and explanation", box [x, y, w, h], category_name}``) and
``driving_suggestion``. There are no trajectories.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from laviplan.data.roadwork import RoadworkDataError, read_json_file

__all__ = ["CodaLMSample", "load_codalm", "CODALM_SPLITS"]

logger = logging.getLogger(__name__)

CODALM_SPLITS = ("Train", "Val", "Test", "Mini")


@dataclass
class CodaLMSample:
    """One CODA-LM image with its perception and driving-suggestion texts."""

    id: str
    image_path: Path
    general_perception: dict[str, list[dict]]
    summary: str | None
    region_perception: dict[str, dict] = field(default_factory=dict)
    driving_suggestion: str | None = None


def _check_general(gp: object, where: str) -> tuple[dict[str, list[dict]], str | None]:
    if not isinstance(gp, dict):
        raise ValueError(f"{where}: 'general_perception' must be an object")
    summary = gp.get("description and explanation")
    if summary is not None and not isinstance(summary, str):
        raise ValueError(
            f"{where}: general_perception 'description and explanation' must be a string"
        )
    classes: dict[str, list[dict]] = {}
    for key, items in gp.items():
        if key == "description and explanation":
            continue
        if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
            raise ValueError(f"{where}: general_perception '{key}' must be a list of objects")
        for i in items:
            for k in ("description", "explanation"):
                if k in i and not isinstance(i[k], str):
                    raise ValueError(f"{where}: general_perception '{key}' {k} must be a string")
        classes[key] = items
    return classes, summary


def _check_regions(rp: object, where: str) -> dict[str, dict]:
    if rp is None:
        return {}
    if not isinstance(rp, dict):
        raise ValueError(f"{where}: 'region_perception' must be an object")
    for rid, region in rp.items():
        box = region.get("box") if isinstance(region, dict) else None
        if (
            not isinstance(box, list)
            or len(box) != 4
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in box)
        ):
            raise ValueError(f"{where}: region {rid} needs 'box' = [x, y, w, h] numbers")
    return rp


def load_codalm(
    root: str | os.PathLike,
    split: str = "Mini",
    images_root: str | os.PathLike | None = None,
    on_bad_record: str = "fail",
) -> list[CodaLMSample]:
    """The CODA-LM annotations of ``split`` under ``root`` (sorted by file name).

    ``images_root`` defaults to ``root`` (where ``val/images`` and ``test/images`` live). A bad
    file (invalid JSON, wrong types, missing image) is reported by name; ``on_bad_record="skip"``
    drops it and logs a count.
    """
    if split not in CODALM_SPLITS:
        raise RoadworkDataError(f"CODA-LM split must be one of {CODALM_SPLITS}, got {split!r}")
    if on_bad_record not in ("fail", "skip"):
        raise RoadworkDataError(f"on_bad_record must be 'fail' or 'skip', got {on_bad_record!r}")
    root = Path(root)
    ann_dir = root / "CODA-LM" / split
    if not ann_dir.is_dir():
        raise RoadworkDataError(f"CODA-LM annotations not found: {ann_dir}")
    img_root = Path(images_root) if images_root is not None else root
    files = sorted(ann_dir.glob("*.json"))
    if not files:
        raise RoadworkDataError(f"no CODA-LM annotation files in {ann_dir}")
    out, bad = [], []
    for path in files:
        try:
            out.append(_sample(path, img_root))
        except RoadworkDataError as exc:  # invalid JSON
            bad.append(str(exc))
        except ValueError as exc:
            bad.append(str(exc))
    if bad and on_bad_record == "fail":
        more = f" (+{len(bad) - 10} more)" if len(bad) > 10 else ""
        raise RoadworkDataError(f"{len(bad)} bad CODA-LM file(s): {'; '.join(bad[:10])}{more}")
    if bad:
        logger.warning("skipped %d bad CODA-LM file(s); first: %s", len(bad), bad[0])
    return out


def _sample(path: Path, img_root: Path) -> CodaLMSample:
    where = path.name
    data = read_json_file(path, "CODA-LM annotation")
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object")
    prefix, _, number = path.stem.partition("_")
    if prefix not in ("val", "test") or not number:
        raise ValueError(f"{where}: file name must look like val_NNNN.json or test_NNNN.json")
    image = img_root / prefix / "images" / f"{number}.jpg"
    if not image.is_file():
        raise ValueError(f"{where}: image not found: {image}")
    general, summary = _check_general(data.get("general_perception", {}), where)
    suggestion = data.get("driving_suggestion")
    if suggestion is not None and not isinstance(suggestion, str):
        raise ValueError(f"{where}: 'driving_suggestion' must be a string")
    return CodaLMSample(
        id=path.stem,
        image_path=image.resolve(),
        general_perception=general,
        summary=summary,
        region_perception=_check_regions(data.get("region_perception"), where),
        driving_suggestion=suggestion,
    )

"""Which rows a model trained on, and the check that the next stage does not train on them again.

``laviplan sft`` writes the ids of every row it trained on (plus those its starting model had
trained on) next to the weights (:data:`TRAIN_IDS_FILE`, ``train_ids.json``), and ``laviplan rft``
refuses prompts that overlap them (:func:`check_prompt_overlap`) unless ``data.allow_overlap``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from laviplan.config import ConfigError, write_json_atomic
from laviplan.train.sections import DataSection

logger = logging.getLogger(__name__)

#: Written next to saved weights (and in the run dir): the ids of the rows the weights trained on.
TRAIN_IDS_FILE = "train_ids.json"

__all__ = ["TRAIN_IDS_FILE", "ids_digest", "train_ids_record", "read_train_ids", "write_train_ids",
           "check_prompt_overlap"]


def ids_digest(ids) -> str:
    """sha256 (hex) of the sorted, distinct ids joined by newlines: the set's fingerprint."""
    import hashlib

    return hashlib.sha256("\n".join(sorted(set(ids))).encode("utf-8")).hexdigest()


def train_ids_record(ids: list[str] | None, *, stage: str, data: DataSection,
                     init: dict[str, Any] | None = None, init_path: str | None = None) -> dict[str, Any]:
    """The ``train_ids.json`` content: ``ids`` (sorted, distinct) of this stage's rows united with
    what the starting model had trained on (``init``, its own record), their count and sha256.

    ``ids=None`` (rows without ids) gives ``ids: null``: nothing can be checked downstream."""
    stage_part = None if ids is None else {"n": len(set(ids)), "sha256": ids_digest(ids)}
    union: list[str] | None = None
    if ids is not None:
        inherited = set(init["ids"]) if init and init.get("ids") is not None else set()
        union = sorted(set(ids) | inherited)
    return {
        "n": None if union is None else len(union),
        "sha256": None if union is None else ids_digest(union),
        "stage": stage,
        "this_stage": {**(stage_part or {"n": None, "sha256": None}), "builder": data.builder,
                       "split": data.split, "protocol": data.protocol, "sft_fraction": data.sft_fraction},
        "init": None if not init else {"path": init_path, "n": init.get("n"), "sha256": init.get("sha256")},
        "ids": union,
    }


def read_train_ids(model_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The ``train_ids.json`` record of a saved model (in the folder, or for a ``checkpoint-N``
    folder in its run directory); None when there is none (e.g. a hub model)."""
    for p in (Path(model_dir) / TRAIN_IDS_FILE, Path(model_dir).parent / TRAIN_IDS_FILE):
        if p.is_file():
            try:
                record = json.loads(p.read_text())
            except json.JSONDecodeError as exc:
                raise ConfigError(f"{p}: invalid JSON ({exc.msg})") from None
            if not isinstance(record, dict) or "ids" not in record:
                raise ConfigError(f"{p}: not a training-row record (no 'ids')")
            return record
    return None


def write_train_ids(folder: str | os.PathLike, record: dict[str, Any]) -> Path:
    """``folder/train_ids.json`` (atomic)."""
    return write_json_atomic(Path(folder) / TRAIN_IDS_FILE, record)


def check_prompt_overlap(ids: list[str] | None, model_dir: str, allow: bool) -> dict[str, Any]:
    """Refuse (ConfigError, exit 2 on the CLI) prompt rows the model in ``model_dir`` trained on.

    Returns ``{"checked", "overlap", "n", "init"}``; with ``allow`` an overlap is only a warning.
    Nothing to compare (no record, or rows without ids) is a warning, not an error.
    """
    record = read_train_ids(model_dir)
    if record is None or record.get("ids") is None or ids is None:
        why = "rows have no 'id'" if ids is None else f"{model_dir} has no {TRAIN_IDS_FILE} with ids"
        logger.warning("prompt overlap with the starting model not checked: %s", why)
        return {"checked": False, "overlap": None, "n": None if ids is None else len(ids), "init": record}
    trained = set(record["ids"])
    prompts = set(ids)
    both = sorted(prompts & trained)
    out = {"checked": True, "overlap": len(both), "n": len(prompts), "init": record}
    if both:
        msg = (f"{len(both)} of the {len(prompts)} prompt rows are rows the model in model.name_or_path={model_dir} "
               f"trained on ({TRAIN_IDS_FILE}: {len(trained)} ids), e.g. {', '.join(both[:3])}")
        if not allow:
            raise ConfigError(
                f"data: {msg}; train on disjoint rows (laviplan: SFT with data.split=sft, RFT with data.split=rft "
                "on the same files and data.sft_fraction; advisor: scene_split sip / dag), or set "
                "data.allow_overlap=true"
            )
        logger.warning("data.allow_overlap=true: %s", msg)
    return out

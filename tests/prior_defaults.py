"""The values the trainers' config fields took by default before the defaults followed the tiny base
recipes (tests/test_recipe_defaults.py), as dotted overrides: the fields that became required and
the defaults that moved. A test that builds a config in Python, without a recipe, starts from these,
so it runs what it ran before; its own overrides come after them and win."""

from __future__ import annotations

import json

from laviplan.config import apply_overrides
from laviplan.data.prompts import DEFAULT_INSTRUCTION

_DATA = ["data.builder=roadwork", "data.images_root=null", "data.val_annotations=null", "data.split=sft",
         "data.options={}"]

#: ``laviplan sft`` (SFTRunConfig).
SFT = ["name=sft", "model.dtype=auto", "lora.enabled=true", *_DATA,
       f"data.prompt.instruction={json.dumps(DEFAULT_INSTRUCTION)}", "train.epochs=1", "train.max_steps=-1",
       "train.per_device_batch_size=4", "train.lr=1e-5", "train.warmup_ratio=0.0", "train.precision=auto",
       "train.save_steps=500", "train.save_total_limit=2"]

#: ``laviplan rft`` (RFTConfig).
RFT = ["name=rft", "model.dtype=auto", *_DATA, "rewards=[{name: format}, {name: planning}]",
       "monitor.well_formed={name: format}", "train.max_steps=-1", "train.per_device_batch_size=8", "train.lr=1e-6",
       "train.precision=auto", "train.save_steps=500", "train.save_total_limit=2", "grpo.num_generations=8",
       "grpo.temperature=1.2", "grpo.top_p=0.95", "grpo.repetition_penalty=1.2", "grpo.max_completion_length=1024",
       "grpo.steps_per_generation=null"]

#: ``laviplan diffusion pretrain`` (DiffusionPretrainConfig).
PRETRAIN = ["output_dir=null", "train.steps=1000", "train.log_every=20", "train.eval_every=200",
            "train.eval_repeats=4", "train.patience=null", "train.save_every=200"]

#: ``laviplan diffusion rft`` (DiffusionRFTConfig).
DRFT = ["output_dir=null", "reward.pdms=0.0", "train.steps=200", "train.kl_coef=0.05", "train.advantages=total",
        "train.eval_scenes=64"]


def merged(overrides: list[str], data: dict) -> dict:
    """``data`` (a config as a dict) over ``overrides``: section by section, ``data``'s values win."""
    def merge(base, over):
        out = dict(base)
        for k, v in over.items():
            out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
        return out

    return merge(apply_overrides({}, overrides), data)

"""The Python defaults against the tiny base recipes: a default is the value the base recipes of its
class set, or the field has none. The bases: configs/laviplan/tiny_sft.yaml and
configs/advice/tiny_sip.yaml (SFTRunConfig), configs/laviplan/tiny_rft.yaml and
configs/advice/tiny_dag.yaml (RFTConfig), configs/advice/tiny_dpretrain.yaml
(DiffusionPretrainConfig) and configs/advice/tiny_drft.yaml (DiffusionRFTConfig).

The rule: where every base of a class sets one value, that value is the default (for a field of a
section: the section's default, or the field's own); where two bases of one class set different
values, the field is required, so every recipe states it. Required so, for SFT and RFT: ``name``,
the task's data fields (``data.builder``, ``images_root``, ``val_annotations``, ``split``,
``options``), the run's length and batch (``train.max_steps``, ``per_device_batch_size``,
``save_steps``; SFT's ``train.epochs``, RFT's ``train.lr``); for SFT the prompt's
``instruction`` (the ROADWork twin asks a short one); for RFT ``rewards``, ``monitor.well_formed``
and ``grpo.num_generations``, ``top_p`` and ``max_completion_length``. A shipped recipe that took
an old default states it, so no recipe's resolved config moved."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from pydantic import BaseModel, Field

from laviplan.config import StrictModel, load_config

sys.path.insert(0, str(Path(__file__).parent))
from test_packaging import config_class  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_REQUIRED = object()


def differing_defaults(cfg: BaseModel) -> list[str]:
    """Dotted fields of ``cfg`` whose value differs from its default. The default of a field inside a
    section is the section's default (a ``default_factory`` may set it), else the field's own; a
    required field has none and never counts."""
    out: list[str] = []

    def walk(value, default, path):
        if isinstance(value, BaseModel):
            same = isinstance(default, BaseModel) and type(default) is type(value)
            for name, info in type(value).model_fields.items():
                if same:
                    sub = getattr(default, name)
                else:
                    sub = _REQUIRED if info.is_required() else info.get_default(call_default_factory=True)
                walk(getattr(value, name), sub, f"{path}{name}.")
        elif default is not _REQUIRED and value != default:
            out.append(path[:-1])

    walk(cfg, None, "")
    return out


def test_differing_defaults_reads_section_defaults():
    """Sampler's own default: steps 50, last step False; the section's factory sets last step True.
    Run(name required, sampler=factory): {name: x, sampler: {steps: 50, last: False}} differs in
    sampler.last only (steps equals both defaults; name has no default)."""

    class Sampler(StrictModel):
        steps: int = 50
        last: bool = False

    class Run(StrictModel):
        name: str
        sampler: Sampler = Field(default_factory=lambda: Sampler(last=True))

    assert differing_defaults(Run(name="x", sampler=Sampler(steps=50, last=False))) == ["sampler.last"]
    assert differing_defaults(Run(name="x")) == []


#: The tiny base recipes (see the module doc).
BASES = [
    "configs/laviplan/tiny_sft.yaml", "configs/laviplan/tiny_rft.yaml", "configs/advice/tiny_sip.yaml",
    "configs/advice/tiny_dag.yaml", "configs/advice/tiny_dpretrain.yaml", "configs/advice/tiny_drft.yaml",
]


def _differs(rel: str) -> list[str]:
    return differing_defaults(load_config(config_class(ROOT / rel), ROOT / rel))


@pytest.mark.parametrize("rel", BASES)
def test_python_defaults_equal_the_base_recipe(rel):
    assert _differs(rel) == [], f"{rel}: the Python defaults of these fields differ from the recipe"


def test_a_data_section_saved_before_its_fields_were_required_still_reads(tmp_path):
    """A laviplan_data.json written when builder, images_root, val_annotations, split and options
    had defaults (and so may lack them) reads with those defaults: roadwork, null, null, sft, {}."""
    import json

    from laviplan.train.run_dir import DATA_CARD_FILE
    from laviplan.train.trl_glue import read_data_section

    (tmp_path / DATA_CARD_FILE).write_text(json.dumps({"annotations": "a.json", "prompt": {"num_points": 4}}))
    data = read_data_section(tmp_path)
    assert (data.builder, data.images_root, data.val_annotations, data.split, data.options) == (
        "roadwork", None, None, "sft", {})
    assert data.prompt.num_points == 4

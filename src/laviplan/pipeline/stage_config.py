"""A stage's settings: the shipped recipes it runs, plus overrides in the CLI's dotted key names.

A stage (:mod:`laviplan.pipeline.laviplan`, ``.advisor``, ``.planner``) trains with shipped recipes
(``configs/laviplan/tiny_sft.yaml``, ``configs/advice/tiny_dag.yaml``, ...). Its settings file
(``configs/demo/<stage>.yaml``) holds, per recipe, a section of overrides whose keys are the
recipe's dotted keys, exactly what ``laviplan sft --config ... train.lr=2e-3`` takes::

    sft:                      # overrides of configs/laviplan/tiny_sft.yaml
      train.epochs: 16
      train.lr: 2.0e-3

and a ``stage:`` section for the stage's own sizes (scenes, evaluation samples, the control).
Each value replaces the recipe's value at that key whole (a mapping or a list too), as a
command-line override does. ``configs/demo/quick.yaml`` (``LAVIPLAN_DEMO_QUICK=1``) and
``laviplan reproduce``'s ``setup`` sections are further overrides in the same names, merged
section by section, key by key (:func:`merge_sections`).

pydantic only (no torch), so ``configs/reproduce.yaml`` validates without it. A misspelt key, of a
section or of a recipe, is a :class:`~laviplan.config.ConfigError` that names the key and the file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence, TypeVar

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from laviplan.config import ConfigError, StrictModel, load_config, resolve_yaml

__all__ = ["configs_dir", "as_overrides", "recipe", "check_recipe", "merge_sections", "read_stage", "quick",
           "QUICK_ENV", "ScenesStage", "PlannerStage", "AdvisorStage", "LaViPlanStage", "QuickStages", "STAGE_MODELS"]

M = TypeVar("M", bound=BaseModel)

#: Set (to anything but 0) by the test suite: every stage at its ``configs/demo/quick.yaml`` sizes.
QUICK_ENV = "LAVIPLAN_DEMO_QUICK"


def quick() -> bool:
    """True when ``LAVIPLAN_DEMO_QUICK`` asks for the seconds-size demo."""
    return os.environ.get(QUICK_ENV, "") not in ("", "0")


def configs_dir() -> Path:
    """The shipped ``configs/`` folder (of the checkout this package runs from, else ``./configs``)."""
    here = Path(__file__).resolve().parents[3] / "configs"
    return here if here.is_dir() else Path("configs")


def _scalar(value: Any) -> str:
    """``value`` as YAML text that reads back as the same value (``1e-05`` stays a float)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10**9).strip()
    return text.removesuffix("...").strip()


def as_overrides(section: dict[str, Any] | None) -> list[str]:
    """A section of dotted keys as command-line overrides (``train.lr`` 2e-3: ``["train.lr=0.002"]``)."""
    return [f"{key}={_scalar(value)}" for key, value in (section or {}).items()]


def recipe(model: type[M], path: str | os.PathLike, *sections: dict[str, Any] | None, paths: Sequence[str] = (),
           after: Sequence[str] = ()) -> M:
    """The shipped recipe ``path`` with ``paths`` (the run's own folders and seed, ``key=value``),
    then each section of dotted overrides in turn, then ``after`` (values the stage derives from
    another run's config, ``key=value``)."""
    overrides = list(paths)
    for section in sections:
        overrides += as_overrides(section)
    return load_config(model, path, [*overrides, *after])


def check_recipe(model: type[BaseModel], path: str | os.PathLike, *sections: dict[str, Any] | None) -> None:
    """ValueError (naming the recipe and the key) if a section's key is not one of the recipe's."""
    try:
        recipe(model, path, *sections)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None


def merge_sections(base: dict[str, Any], over: dict[str, Any] | None) -> dict[str, Any]:
    """``over`` on ``base``, section by section: a section's keys replace the base section's keys
    of the same name, each whole (the rule of a ``setup`` or a quick file)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for name, section in (over or {}).items():
        if isinstance(section, dict) and isinstance(out.get(name), dict):
            out[name] = {**out[name], **section}
        else:
            out[name] = section
    return out


def read_stage(model: type[M], name: str, extra: dict[str, Any] | None = None, extra_source: str = "",
               use_quick: bool | None = None) -> M:
    """``configs/demo/<name>.yaml``, then (when quick) ``configs/demo/quick.yaml``'s ``<name>``
    section, then ``extra`` (e.g. ``laviplan reproduce``'s ``setup``), validated as ``model``.
    An error names the key and the file its value came from."""
    folder = configs_dir() / "demo"
    path = folder / f"{name}.yaml"
    layers: list[tuple[str, dict[str, Any]]] = [(str(path), resolve_yaml(path))]
    if quick() if use_quick is None else use_quick:
        section = resolve_yaml(folder / "quick.yaml").get(name) or {}
        layers.append((f"{folder / 'quick.yaml'} ({name})", section))
    if extra:
        layers.append((extra_source or "overrides", extra))
    data: dict[str, Any] = {}
    for source, layer in layers:
        if not isinstance(layer, dict):
            raise ConfigError(f"{source}: must be a mapping of sections, got {type(layer).__name__}")
        data = merge_sections(data, layer)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()  # a misspelt key first: its correct spelling is then also "missing"
        err = next((e for e in errors if e.get("type") == "extra_forbidden"), errors[0])
        loc = [str(p) for p in err.get("loc", ())]
        msg = err.get("msg", "").removeprefix("Value error, ")
        if err.get("type") == "extra_forbidden":
            msg = f"unknown key (known: {', '.join(_known(model, loc[:-1]))})"
        raise ConfigError(f"{_origin(layers, loc, msg)}: {'.'.join(loc) or name}: {msg}") from None


def _origin(layers: list[tuple[str, dict[str, Any]]], loc: list[str], msg: str) -> str:
    """The last layer that set the erring section key (``loc``), or, for a recipe's error, a key
    the message names."""
    for source, layer in reversed(layers):
        section = layer.get(loc[0]) if loc else None
        if loc and loc[0] in layer and (len(loc) == 1 or (isinstance(section, dict) and loc[1] in section)):
            return source
        if not loc and any(f"'{key}'" in msg or f"{key}:" in msg
                           for body in layer.values() if isinstance(body, dict) for key in body):
            return source
    return layers[0][0]


def _known(model: type[BaseModel], loc: list[str]) -> list[str]:
    cls: Any = model
    for part in loc:
        field = getattr(cls, "model_fields", {}).get(part)
        if field is None:
            return []
        cls = field.annotation
    return list(getattr(cls, "model_fields", {}))


# --------------------------------------------------------------------------- the stages' settings

Section = dict[str, Any]


def _sections_apply(model: type[BaseModel], path: str, name: str, *sections: Section) -> None:
    try:
        check_recipe(model, configs_dir() / path, *sections)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _recipes(recipes: dict[str, str], roles: tuple[str, ...]) -> dict[str, str]:
    missing = [r for r in roles if r not in recipes]
    unknown = [r for r in recipes if r not in roles]
    if missing or unknown:
        raise ValueError(f"recipes must name exactly {', '.join(roles)}; missing {missing}, unknown {unknown}")
    return recipes


class ScenesStage(StrictModel):
    """The demo's one synth-bev scene set (``configs/demo/scenes.yaml``): the advisor and the
    planner train on its train split, the joint table reports its test split."""

    class Sizes(StrictModel):
        n: int = Field(gt=0, description="synth-bev scenes")
        image_size: int = Field(gt=0, description="raster size in pixels")

    stage: Sizes


class PlannerStage(StrictModel):
    """The planner stage (``configs/demo/planner.yaml``): the shipped diffusion recipes, each with
    sections of dotted overrides."""

    recipes: dict[str, str] = Field(description="the recipe of each run, relative to configs/: pretrain, rft, rft_pdms")
    pretrain: Section = Field(default_factory=dict, description="overrides of the reference's pretraining recipe")
    arms: Section = Field(default_factory=dict, description="overrides of both GRPO arms' recipes (and the control's)")
    rft: Section = Field(default_factory=dict, description="the DwA arm's own overrides (the control's too)")
    rft_pdms: Section = Field(default_factory=dict, description="the PDMS arm's own overrides")
    control: Section = Field(default_factory=dict, description="the control's overrides, after the DwA arm's")

    @model_validator(mode="after")
    def _check(self) -> PlannerStage:
        from laviplan.train.diffusion_config import DiffusionPretrainConfig, DiffusionRFTConfig

        r = _recipes(self.recipes, ("pretrain", "rft", "rft_pdms"))
        _sections_apply(DiffusionPretrainConfig, r["pretrain"], "pretrain", self.pretrain)
        _sections_apply(DiffusionRFTConfig, r["rft"], "arms, rft, control", self.arms, self.rft, self.control)
        _sections_apply(DiffusionRFTConfig, r["rft_pdms"], "arms, rft_pdms", self.arms, self.rft_pdms)
        return self


class AdvisorSizes(StrictModel):
    """The advisor stage's own settings (its ``stage:`` section)."""

    model: dict[str, Any] = Field(description="TinyVLMConfig fields of the advisor's tiny model")
    eval_split: str = Field(description="the synth-bev split every model is evaluated on")
    sip_same_steps: bool = Field(description="also train the equal-budget control of DAG (the control section)")
    control_lr: float | None = Field(
        gt=0, description="the control's lr, chosen on dev scenes like DAG's own (None: DAG-BAR's lr); its steps, "
        "rows per step and prompts stay DAG-BAR's")
    curriculum: bool = Field(description="train the curriculum section before SIP")
    freeze: list[str] = Field(description="regexes of parameters frozen in SIP, DAG and the control (not the curriculum)")
    curriculum_stop_loss: float | None = Field(
        description="stop the curriculum at the first check at which held-out SIP-pool stop rows score a mean NLL "
        "under this (its train.max_steps is then the cap); None: the fixed count")
    curriculum_check_every: int = Field(gt=0, description="steps between the criterion's checks")
    curriculum_holdout: float = Field(ge=0, lt=1, description="the share of SIP-pool scenes the criterion holds out")
    curriculum_holdout_rows: int = Field(gt=0, description="at most this many of their rows are scored at each check")


class AdvisorStage(StrictModel):
    """The advisor stage (``configs/demo/advisor.yaml``): the shipped SIP and DAG recipes, each
    with sections of dotted overrides."""

    recipes: dict[str, str] = Field(description="the recipe of each run, relative to configs/: sip, dag_bar, dag_regex")
    stage: AdvisorSizes
    curriculum: Section = Field(default_factory=dict, description="overrides of the SIP recipe for the curriculum "
                                "before SIP (when stage.curriculum)")
    sip: Section = Field(default_factory=dict, description="overrides of the SIP recipe")
    dag: Section = Field(default_factory=dict, description="overrides of both DAG recipes (BAR and regex)")
    control: Section = Field(default_factory=dict, description="overrides of the SIP recipe for the equal-budget "
                             "control; its steps and rows per step are DAG-BAR's, its lr stage.control_lr")

    @model_validator(mode="after")
    def _check(self) -> AdvisorStage:
        from laviplan.train.rft_config import RFTConfig
        from laviplan.train.sft_config import SFTRunConfig

        r = _recipes(self.recipes, ("sip", "dag_bar", "dag_regex"))
        for name in ("curriculum", "sip", "control"):
            _sections_apply(SFTRunConfig, r["sip"], name, getattr(self, name))
        for role in ("dag_bar", "dag_regex"):
            _sections_apply(RFTConfig, r[role], "dag", self.dag)
        return self


class LaViPlanSizes(StrictModel):
    """The LaViPlan stage's own settings (its ``stage:`` section)."""

    scenes: int = Field(gt=0, description="synth-road scenes, 20 % of them held out as the val (test) file")
    width: int = Field(gt=0, description="synth-road image width in pixels")
    height: int = Field(gt=0, description="synth-road image height in pixels")
    model: dict[str, Any] = Field(description="TinyVLMConfig fields of the tiny model")
    questions: bool = Field(description="train the questions section (short questions) before the full SFT")
    eval_samples: int = Field(gt=0, description="held-out val scenes every model is evaluated on (the first)")
    eval_max_new_tokens: int = Field(gt=0, description="the greedy evaluation's token budget per answer")
    rft_set_seed: int | None = Field(description="which RFT-pool rows fill the 6:4 RFT set; None: the run seed")
    data_dir: str | None = Field(None, description="an existing synth-road folder to use instead of generating one")


class LaViPlanStage(StrictModel):
    """The LaViPlan stage (``configs/demo/laviplan.yaml``): the shipped SFT and RFT recipes, each
    with sections of dotted overrides."""

    recipes: dict[str, str] = Field(description="the recipe of each run, relative to configs/: sft, rft")
    stage: LaViPlanSizes
    sft: Section = Field(default_factory=dict, description="overrides of the SFT recipe (every SFT run of the stage)")
    questions: Section = Field(default_factory=dict, description="the short-questions SFT's overrides, after sft's")
    rft: Section = Field(default_factory=dict, description="overrides of the RFT recipe")
    same_samples: Section = Field(default_factory=dict, description="the SFT + same samples control's overrides, "
                                  "after sft's; its steps, rows per step and lr are RFT's")

    @model_validator(mode="after")
    def _check(self) -> LaViPlanStage:
        from laviplan.train.rft_config import RFTConfig
        from laviplan.train.sft_config import SFTRunConfig

        r = _recipes(self.recipes, ("sft", "rft"))
        _sections_apply(SFTRunConfig, r["sft"], "sft, questions", self.sft, self.questions)
        _sections_apply(SFTRunConfig, r["sft"], "sft, same_samples", self.sft, self.same_samples)
        _sections_apply(RFTConfig, r["rft"], "rft", self.rft)
        return self


STAGE_MODELS: dict[str, type[BaseModel]] = {"scenes": ScenesStage, "laviplan": LaViPlanStage, "advisor": AdvisorStage,
                                            "planner": PlannerStage}


class QuickStages(StrictModel):
    """``configs/demo/quick.yaml``: per stage, the overrides of its ``configs/demo/<stage>.yaml``
    under ``LAVIPLAN_DEMO_QUICK=1``."""

    scenes: Section = Field(default_factory=dict)
    laviplan: Section = Field(default_factory=dict)
    advisor: Section = Field(default_factory=dict)
    planner: Section = Field(default_factory=dict)

    @model_validator(mode="after")
    def _check(self) -> QuickStages:
        for name, model in STAGE_MODELS.items():
            try:
                read_stage(model, name, getattr(self, name), f"quick.yaml ({name})", use_quick=False)
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
        return self

"""``laviplan reproduce`` settings (``configs/reproduce.yaml``): seeds, sizes of each system, gate.

pydantic only, so the file validates without torch. Every size is a field with its reason; no
field has a Python default value: the shipped ``configs/reproduce.yaml`` (the measured protocol:
5 seeds, 300 test scenes per system, the gate on development scenes) is read under whatever is
given (:meth:`ReproduceConfig._shipped_under`), so a run without a file, or with a file or
overrides that name only some keys, takes every other value from it. Its sections are merged key
by key; a system's ``setup`` (the overrides of its stage's ``configs/demo/<stage>.yaml``, in the
stage config's dotted key names) is merged section by section, key by key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

from pydantic import Field, field_validator, model_validator

from laviplan.config import ConfigError, StrictModel, resolve_yaml, yaml_chain
from laviplan.pipeline.stage_config import (
    AdvisorStage,
    LaViPlanStage,
    PlannerStage,
    configs_dir,
    merge_sections,
    read_stage,
)
from laviplan.reproduce.claims import CLAIMS, SYSTEMS

__all__ = ["ReproduceConfig", "LaViPlanSizes", "AdvisorSizes", "PlannerSizes", "GateSettings", "SYSTEMS",
           "SHIPPED", "stage_config"]

#: The shipped protocol, relative to ``configs/``: the values of every key not given.
SHIPPED = "reproduce.yaml"

Setup = dict[str, dict[str, Any]]

#: system -> (the stage config it overrides, the stage's name under configs/demo/)
STAGES = {"laviplan": (LaViPlanStage, "laviplan"), "advisor": (AdvisorStage, "advisor"),
          "planner": (PlannerStage, "planner")}


def stage_config(system: str, setup: Setup, extra: Setup | None = None):
    """The resolved stage config of ``system``: its ``configs/demo/<stage>.yaml`` (and
    ``configs/demo/quick.yaml`` under ``LAVIPLAN_DEMO_QUICK=1``), then ``setup``, then ``extra``."""
    model, name = STAGES[system]
    return read_stage(model, name, merge_sections(setup, extra), f"{system}.setup")


def recipe_files(cfg: ReproduceConfig) -> list[Path]:
    """Every YAML file a run of ``cfg`` reads besides the protocol itself: each system's
    ``configs/demo/<stage>.yaml`` and the shipped recipes it names, with their ``extends`` chains
    (sorted, no repeats). Their bytes go into the run's ``config_hash``."""
    root = configs_dir()
    files: set[Path] = set()
    for system in cfg.systems:
        files.update(yaml_chain(root / "demo" / f"{STAGES[system][1]}.yaml"))
        for rel in stage_config(system, getattr(cfg, system).setup).recipes.values():
            files.update(yaml_chain(root / rel))
    return sorted({f.resolve() for f in files})


def check_dev_runs(runs: Path, seeds: list[int]) -> None:
    """A dev sweep chooses recipe values, so it reads only exploratory data and seeds: ``seeds`` must
    be among the shipped ``dev_seeds``, and the ``laviplan reproduce`` folder ``runs`` (its
    ``config.yaml``, where it has one) made with ``dev_data_seed``. Raises :class:`ConfigError`
    naming the seed or the file."""
    shipped = ReproduceConfig()
    if bad := [s for s in seeds if s not in shipped.dev_seeds]:
        raise ConfigError(f"--seeds {bad}: not among dev_seeds {shipped.dev_seeds} (configs/reproduce.yaml); "
                          "a recipe choice never reads the confirmatory seeds")
    f = Path(runs) / "config.yaml"
    data_seed = resolve_yaml(f).get("data_seed") if f.is_file() else None
    if data_seed is not None and data_seed != shipped.dev_data_seed:
        raise ConfigError(f"{f}: data_seed {data_seed}, not dev_data_seed {shipped.dev_data_seed} "
                          "(configs/reproduce.yaml): a dev sweep reads an exploratory run, "
                          f"`laviplan reproduce data_seed={shipped.dev_data_seed} seeds=[...]`")


def _check_setup(system: str, setup: Setup) -> Setup:
    """A misspelt key of a stage's setup would otherwise be ignored without a word."""
    try:
        stage_config(system, setup)
    except ConfigError as exc:
        raise ValueError(str(exc)) from None
    return setup


class LaViPlanSizes(StrictModel):
    """LaViPlan on synth-road: SFT on the SFT pool, then RFT and "SFT + same samples" from it."""

    scenes: int = Field(gt=0, description="synth-road scenes: the val file holds exactly the test and dev "
                        "scenes (the last ones), the rest form the train split")
    test_scenes: int = Field(gt=0, description="test scenes scored per seed (the first of the val file)")
    dev_scenes: int = Field(gt=0, description="the gate's development scenes: the val file's scenes after the test scenes")
    setup: Setup = Field(description="overrides of configs/demo/laviplan.yaml, section by section (stage, sft, "
                         "questions, rft, same_samples), in its dotted key names")
    sample_prompts: int = Field(
        ge=0, description="diagnostic: dev prompts on which the SFT model samples num_generations completions"
    )
    pct_cap: float = Field(
        gt=0, description="every scene's ADE % and FDE % enter a claim capped at this value, in both "
        "variants (common ground and penalised), so that one wild answer cannot decide a seed's mean; set before "
        "the run, the uncapped means are reported beside",
    )

    @field_validator("setup")
    @classmethod
    def _setup_keys(cls, v: Setup) -> Setup:
        return _check_setup("laviplan", v)


class AdvisorSizes(StrictModel):
    """The advisor on synth-bev: SIP on the SIP pool, DAG (BAR / regex) on the DAG pool."""

    setup: Setup = Field(description="overrides of configs/demo/advisor.yaml, section by section (stage, curriculum, "
                         "sip, dag, control), in its dotted key names")
    dev_scenes: int = Field(gt=0, description="the gate's development scenes: synth-bev's val split (at most)")
    sample_prompts: int = Field(
        ge=0, description="diagnostic: test prompts on which the SIP model samples num_generations answers"
    )

    @field_validator("setup")
    @classmethod
    def _setup_keys(cls, v: Setup) -> Setup:
        return _check_setup("advisor", v)


class PlannerSizes(StrictModel):
    """The diffusion head on the same synth-bev scenes, fed the advisor's (DAG-BAR) advice."""

    setup: Setup = Field(description="overrides of configs/demo/planner.yaml, section by section (pretrain, arms, "
                         "rft, rft_pdms, control), in its dotted key names")

    @field_validator("setup")
    @classmethod
    def _setup_keys(cls, v: Setup) -> Setup:
        return _check_setup("planner", v)


class GateSettings(StrictModel):
    """When an SFT model may enter a comparison: its answers must depend on its input (measured on
    development scenes, :mod:`laviplan.reproduce.gate`)."""

    probe_rows: int = Field(gt=7, description="dev rows of the own-completion NLL image probe")
    roll: int = Field(gt=0, description="the probe pairs row i with the image of row i + roll")
    min_gap: float = Field(
        ge=0, description="minimum effect: the own-completion NLL gap's 95% lower bound must exceed it (nats/token)"
    )
    support: float = Field(gt=0, lt=1, description="a class counts if at least this share of dev scenes")
    min_recall: float = Field(gt=0, le=1, description="each supported class recalled on at least this share")


class ReproduceConfig(StrictModel):
    """Top level of ``configs/reproduce.yaml``."""

    #: the file (under ``configs/``) whose values are the defaults (:meth:`_shipped_under`)
    SHIPPED_DEFAULTS: ClassVar[str] = SHIPPED

    seeds: list[int] = Field(min_length=1, description="run seeds")
    data_seed: int = Field(description="seed of the generated datasets and of the RFT set's draw (shared by every run seed)")
    dev_seeds: list[int] = Field(description="the run seeds of the exploratory runs and dev sweeps that chose the "
                                 "recipes; a run is confirmatory only if it shares none of them and not dev_data_seed")
    dev_data_seed: int = Field(description="the data_seed of the exploratory runs and dev sweeps that chose the recipes "
                               "(the sweeps read only such runs)")
    bev_scenes: int = Field(gt=0, description="synth-bev scenes (10 % are test scenes)")
    bev_image_size: int = Field(gt=0, description="synth-bev raster size in pixels")
    jobs: int = Field(gt=0, description="jobs run in parallel (processes of one torch thread each)")
    n_boot: int = Field(gt=99, description="bootstrap draws per claim")
    systems: list[str] = Field(default_factory=lambda: list(SYSTEMS), description="systems to run (default: all)")
    laviplan: LaViPlanSizes
    advisor: AdvisorSizes
    planner: PlannerSizes
    gate: GateSettings
    primary: dict[str, str] = Field(
        description="the one primary claim of each system (the others are secondary; Holm adjusts the family)",
    )

    @model_validator(mode="before")
    @classmethod
    def _shipped_under(cls, data: Any) -> Any:
        """Every key not given takes ``configs/reproduce.yaml``'s value: its sections merged key by
        key, each system's ``setup`` section by section, key by key."""
        if not isinstance(data, dict):
            return data
        path = configs_dir() / SHIPPED
        if not path.is_file():
            return data  # a wheel without the configs: every key must be given
        shipped = resolve_yaml(path)
        out = merge_sections(shipped, {k: v for k, v in data.items() if k not in STAGES})
        for system in STAGES:
            mine, over = dict(shipped.get(system) or {}), data.get(system)
            if isinstance(over, dict):
                setup = merge_sections(mine.get("setup") or {}, over.get("setup")) if "setup" in over else mine.get("setup")
                mine = {**mine, **over, **({"setup": setup} if setup is not None else {})}
            elif over is not None:
                mine = over
            out[system] = mine
        return out

    def confirmatory(self) -> bool:
        """True when neither the data nor any run seed was used for a recipe choice."""
        return self.data_seed != self.dev_data_seed and not set(self.seeds) & set(self.dev_seeds)

    @field_validator("systems")
    @classmethod
    def _known_systems(cls, v: list[str]) -> list[str]:
        unknown = [s for s in v if s not in SYSTEMS]
        if unknown:
            raise ValueError(f"unknown system(s) {unknown}; known: {', '.join(SYSTEMS)}")
        if "planner" in v and "advisor" not in v:
            raise ValueError("the planner claim needs the advisor's advice: add 'advisor' to systems")
        return v

    @field_validator("primary")
    @classmethod
    def _known_primary(cls, v: dict[str, str]) -> dict[str, str]:
        missing = [s for s in SYSTEMS if s not in v]
        if missing:
            raise ValueError(f"every system names its primary claim; missing: {', '.join(missing)}")
        for system, claim in v.items():
            if system not in SYSTEMS:
                raise ValueError(f"unknown system {system!r}; known: {', '.join(SYSTEMS)}")
            if claim not in CLAIMS or CLAIMS[claim].system != system:
                mine = [k for k, c in CLAIMS.items() if c.system == system]
                raise ValueError(f"{system}: {claim!r} is not one of its claims ({', '.join(mine)})")
        return v

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"seeds must be distinct, got {v}")
        return v

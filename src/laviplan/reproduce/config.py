"""``laviplan reproduce`` settings (``configs/reproduce.yaml``): seeds, sizes of each system, gate.

pydantic only, so the file validates without torch. Every size is a field with its reason; the
defaults are the shipped file, the measured protocol (5 seeds, 300 test scenes per system, the
gate on development scenes), so a run without the file is the same run.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator

from laviplan.config import StrictModel
from laviplan.reproduce.claims import CLAIMS, PRIMARY, SYSTEMS

__all__ = ["ReproduceConfig", "LaViPlanSizes", "AdvisorSizes", "PlannerSizes", "GateSettings", "SYSTEMS"]


def _known_setup_keys(setup: dict[str, Any], stage: str, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """A misspelt key of a demo stage's SETUP would otherwise be ignored without a word."""
    import importlib

    known = set(importlib.import_module(f"laviplan.pipeline.{stage}").SETUP) | set(extra)
    unknown = sorted(k for k in setup if k not in known)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} of laviplan.pipeline.{stage}.SETUP; known: {', '.join(sorted(known))}")
    return setup


class LaViPlanSizes(StrictModel):
    """LaViPlan on synth-road: SFT on the SFT pool, then RFT and "SFT + same samples" from it."""

    scenes: int = Field(2200, gt=0, description="synth-road scenes: the val file holds exactly the test and dev "
                        "scenes (the last ones), the rest form the train split")
    test_scenes: int = Field(300, gt=0, description="test scenes scored per seed (the first of the val file)")
    dev_scenes: int = Field(
        300, gt=0, description="the gate's development scenes: the val file's scenes after the test scenes"
    )
    setup: dict[str, Any] = Field(
        default_factory=lambda: {"sft_epochs": 16, "rft_steps": 40, "rft_prompts_per_step": 2, "num_generations": 4},
        description="overrides of laviplan.pipeline.laviplan.SETUP (model, sft_epochs, rft_steps, ...)",
    )
    sample_prompts: int = Field(
        24, ge=0, description="diagnostic: dev prompts on which the SFT model samples num_generations completions"
    )
    pct_cap: float = Field(
        100.0, gt=0, description="every scene's ADE % and FDE % enter a claim capped at this value, in both "
        "variants (common ground and penalised), so that one wild answer cannot decide a seed's mean; set before "
        "the run, the uncapped means are reported beside",
    )

    @field_validator("setup")
    @classmethod
    def _setup_keys(cls, v: dict[str, Any]) -> dict[str, Any]:
        return _known_setup_keys(v, "laviplan", extra=("data_dir",))


class AdvisorSizes(StrictModel):
    """The advisor on synth-bev: SIP on the SIP pool, DAG (BAR / regex) on the DAG pool."""

    setup: dict[str, Any] = Field(
        default_factory=lambda: {"model": {"image_min_pixels": 50176, "image_max_pixels": 50176},
                                 "curriculum_steps": 2400, "curriculum_stop_loss": 0.10,
                                 "curriculum_questions": ["stop"], "freeze": ["visual"],
                                 "sip_epochs": 1, "sip_max_steps": 900, "dag_steps": 24, "dag_prompts_per_step": 2,
                                 "num_generations": 8, "sip_same_steps": True},
        description="overrides of laviplan.pipeline.advisor.SETUP (sip_epochs, dag_steps, ...)",
    )
    dev_scenes: int = Field(300, gt=0, description="the gate's development scenes: synth-bev's val split (at most)")
    sample_prompts: int = Field(
        32, ge=0, description="diagnostic: test prompts on which the SIP model samples num_generations answers"
    )

    @field_validator("setup")
    @classmethod
    def _setup_keys(cls, v: dict[str, Any]) -> dict[str, Any]:
        return _known_setup_keys(v, "advisor")


class PlannerSizes(StrictModel):
    """The diffusion head on the same synth-bev scenes, fed the advisor's (DAG-BAR) advice."""

    pretrain_steps: int = Field(
        6000, gt=0, description="most epsilon-MSE pretraining steps of the reference (it stops early on the val plateau)"
    )
    pretrain_schedule: Literal["cosine", "plateau"] = Field(
        "plateau", description="the reference's lr after warm-up: 'cosine' (to 10 % at pretrain_steps) or 'plateau' "
        "(halved at each of the first 3 val plateaus; the 4th stops it)"
    )
    rft_steps: int = Field(100, gt=0, description="GRPO steps; the BC-only control gets the same updates")


class GateSettings(StrictModel):
    """When an SFT model may enter a comparison: its answers must depend on its input (measured on
    development scenes, :mod:`laviplan.reproduce.gate`)."""

    probe_rows: int = Field(64, gt=7, description="dev rows of the own-completion NLL image probe")
    roll: int = Field(7, gt=0, description="the probe pairs row i with the image of row i + roll")
    min_gap: float = Field(
        0.01, ge=0, description="minimum effect: the own-completion NLL gap's 95% lower bound must exceed it (nats/token)"
    )
    support: float = Field(0.05, gt=0, lt=1, description="a class counts if at least this share of dev scenes")
    min_recall: float = Field(0.10, gt=0, le=1, description="each supported class recalled on at least this share")


class ReproduceConfig(StrictModel):
    """Top level of ``configs/reproduce.yaml``."""

    seeds: list[int] = Field(default_factory=lambda: [0, 1, 2, 3, 4], min_length=1, description="run seeds")
    data_seed: int = Field(
        0, description="seed of the generated datasets and of the RFT set's draw (shared by every run seed)"
    )
    bev_scenes: int = Field(3000, gt=0, description="synth-bev scenes (10 % are test scenes)")
    bev_image_size: int = Field(112, gt=0, description="synth-bev raster size in pixels")
    jobs: int = Field(2, gt=0, description="jobs run in parallel (processes of one torch thread each)")
    n_boot: int = Field(10_000, gt=99, description="bootstrap draws per claim")
    systems: list[str] = Field(default_factory=lambda: list(SYSTEMS), description="systems to run")
    laviplan: LaViPlanSizes = Field(default_factory=LaViPlanSizes)
    advisor: AdvisorSizes = Field(default_factory=AdvisorSizes)
    planner: PlannerSizes = Field(default_factory=PlannerSizes)
    gate: GateSettings = Field(default_factory=GateSettings)
    primary: dict[str, str] = Field(
        default_factory=lambda: dict(PRIMARY),
        description="the one primary claim of each system (the others are secondary; Holm adjusts the family)",
    )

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

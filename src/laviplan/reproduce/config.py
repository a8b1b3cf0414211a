"""``laviplan reproduce`` settings (``configs/reproduce.yaml``): seeds, sizes of each system, gate.

pydantic only, so the file validates without torch. Every size is a field with its reason; the
defaults are the shipped file, the measured protocol (3 seeds, at least 300 test scenes per system),
so a run without the file is the same run.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, field_validator

from laviplan.config import StrictModel

__all__ = ["ReproduceConfig", "LaViPlanSizes", "AdvisorSizes", "PlannerSizes", "GateSettings", "SYSTEMS"]

#: The systems, in report order.
SYSTEMS = ("laviplan", "advisor", "planner")


class LaViPlanSizes(StrictModel):
    """LaViPlan on synth-road: SFT on the SFT pool, then RFT and "SFT + same samples" from it."""

    scenes: int = Field(2000, gt=0, description="synth-road scenes (20 % form the val file, the test set)")
    test_scenes: int = Field(300, gt=0, description="test scenes scored per seed (the first of the val file)")
    setup: dict[str, Any] = Field(
        default_factory=lambda: {"sft_epochs": 6, "rft_steps": 40, "rft_prompts_per_step": 2, "num_generations": 4},
        description="overrides of laviplan.demo.laviplan.SETUP (model, sft_epochs, rft_steps, ...)",
    )
    sample_prompts: int = Field(
        24, ge=0, description="diagnostic: prompts on which the SFT model samples num_generations completions"
    )


class AdvisorSizes(StrictModel):
    """The advisor on synth-bev: SIP on the SIP pool, DAG (BAR / regex) on the DAG pool."""

    setup: dict[str, Any] = Field(
        default_factory=lambda: {"sip_epochs": 1, "sip_max_steps": 120, "dag_steps": 24, "dag_prompts_per_step": 2,
                                 "num_generations": 8},
        description="overrides of laviplan.demo.advice.SETUP (sip_epochs, dag_steps, ...)",
    )
    sample_prompts: int = Field(
        32, ge=0, description="diagnostic: test prompts on which the SIP model samples num_generations answers"
    )


class PlannerSizes(StrictModel):
    """The diffusion head on the same synth-bev scenes, fed the advisor's (DAG-BAR) advice."""

    pretrain_steps: int = Field(600, gt=0, description="epsilon-MSE pretraining steps (the reference)")
    rft_steps: int = Field(100, gt=0, description="GRPO steps; the BC-only control gets the same updates")


class GateSettings(StrictModel):
    """When an SFT model may enter a comparison: its answers must depend on its input."""

    probe_rows: int = Field(64, gt=7, description="test rows of the answer-NLL image probe")
    roll: int = Field(7, gt=0, description="the probe pairs row i with the image of row i + roll")
    support: float = Field(0.05, gt=0, lt=1, description="a class counts if at least this share of test scenes")


class ReproduceConfig(StrictModel):
    """Top level of ``configs/reproduce.yaml``."""

    seeds: list[int] = Field(default_factory=lambda: [0, 1, 2], min_length=1, description="run seeds")
    data_seed: int = Field(0, description="seed of the generated datasets (shared by every run seed)")
    bev_scenes: int = Field(3000, gt=0, description="synth-bev scenes (10 % are test scenes)")
    bev_image_size: int = Field(112, gt=0, description="synth-bev raster size in pixels")
    jobs: int = Field(2, gt=0, description="jobs run in parallel (processes of one torch thread each)")
    n_boot: int = Field(10_000, gt=99, description="bootstrap draws per claim")
    systems: list[str] = Field(default_factory=lambda: list(SYSTEMS), description="systems to run")
    laviplan: LaViPlanSizes = Field(default_factory=LaViPlanSizes)
    advisor: AdvisorSizes = Field(default_factory=AdvisorSizes)
    planner: PlannerSizes = Field(default_factory=PlannerSizes)
    gate: GateSettings = Field(default_factory=GateSettings)

    @field_validator("systems")
    @classmethod
    def _known_systems(cls, v: list[str]) -> list[str]:
        unknown = [s for s in v if s not in SYSTEMS]
        if unknown:
            raise ValueError(f"unknown system(s) {unknown}; known: {', '.join(SYSTEMS)}")
        if "planner" in v and "advisor" not in v:
            raise ValueError("the planner claim needs the advisor's advice: add 'advisor' to systems")
        return v

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"seeds must be distinct, got {v}")
        return v

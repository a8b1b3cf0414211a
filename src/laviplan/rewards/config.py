"""Config section for a weighted list of rewards (shared by every GRPO stage)."""

from __future__ import annotations

from typing import Any, Callable

from pydantic import Field, field_validator

from laviplan.config import ConfigError, StrictModel

__all__ = ["RewardSpec", "RewardsConfig", "build_rewards"]


class RewardSpec(StrictModel):
    name: str = Field(description="registry name (format, planning, ...) or dotted import path")
    weight: float = Field(1.0, description="weight of this reward in the sum (trl reward_weights)")
    params: dict[str, Any] = Field(default_factory=dict, description="factory keyword arguments")


class RewardsConfig(StrictModel):
    """A weighted sum of rewards, e.g. LaViPlan's ``R = R_format + R_planning``."""

    rewards: list[RewardSpec] = Field(
        default_factory=lambda: [RewardSpec(name="format"), RewardSpec(name="planning")],
        description="rewards and their weights",
    )

    @field_validator("rewards")
    @classmethod
    def _non_empty(cls, v: list[RewardSpec]) -> list[RewardSpec]:
        if not v:
            raise ValueError("at least one reward is required")
        return v


def build_rewards(
    specs: list[RewardSpec], key: str = "rewards"
) -> tuple[list[Callable[..., list]], list[float]]:
    """Reward functions and weights for trl, or a ConfigError naming ``<key>[i].name``."""
    from laviplan.rewards.registry import get_reward

    funcs, weights = [], []
    for i, spec in enumerate(specs):
        try:
            funcs.append(get_reward(spec.name, **spec.params))
        except KeyError as exc:
            raise ConfigError(f"{key}[{i}].name: {exc.args[0]}") from None
        except TypeError as exc:
            raise ConfigError(f"{key}[{i}].params: {exc}") from None
        weights.append(spec.weight)
    return funcs, weights

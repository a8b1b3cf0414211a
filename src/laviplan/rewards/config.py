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


def reward_parameters(spec: RewardSpec) -> set[str]:
    """The parameter names of a reward spec: its factory's keyword arguments and its ``params``."""
    import inspect

    from laviplan.rewards.registry import REWARD_FACTORIES, _import_dotted

    names = set(spec.params)
    factory = REWARD_FACTORIES.get(spec.name)
    if factory is None and spec.params:  # a dotted path with params is a factory
        try:
            factory = _import_dotted(spec.name)
        except (ImportError, AttributeError):
            factory = None
    if factory is not None:
        try:
            names |= {p.name for p in inspect.signature(factory).parameters.values()
                      if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        except (TypeError, ValueError):
            pass
    return names


def check_reward_columns(specs: list[RewardSpec], columns, key: str = "rewards") -> None:
    """A dataset column named like a reward's parameter is a :class:`ConfigError` naming both.

    Parameters come from the factory (the config's ``params``); only dataset columns come from trl's
    keyword arguments. A column that shadows a parameter means one of the two was meant and the
    other is silently ignored, so the run stops before a model loads.
    """
    cols = set(columns)
    for i, spec in enumerate(specs):
        clash = sorted(cols & reward_parameters(spec))
        if clash:
            raise ConfigError(
                f"{key}[{i}] ({spec.name}): dataset column '{clash[0]}' has the name of the reward's parameter "
                f"'{clash[0]}' (parameters come from {key}[{i}].params, columns from the data); rename the column"
            )

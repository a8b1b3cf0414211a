"""Reward registry: a name -> factory table with a dotted-path fallback for user rewards.

A config lists rewards by name (``format``, ``planning``) or by dotted path
(``mypkg.rewards.lane_keeping`` or ``mypkg.rewards:lane_keeping``). A dotted path may name a
reward function, or a factory when ``params`` are given. Each reward is called with trl's
signature ``f(completions, <dataset columns>, **kwargs) -> list[float | None]``.

>>> f = get_reward("format", num_points=2)
>>> f(["<think>x</think><answer>[[1, 2], [3, 4]]</answer>"])
[1.0]
>>> try:
...     get_reward("fromat")
... except KeyError as exc:
...     print(exc.args[0].split(";")[0])
unknown reward 'fromat' (did you mean 'format'?)
"""

from __future__ import annotations

import difflib
import functools
import importlib
from typing import Any, Callable

from laviplan.rewards.consistency import make_consistency_reward
from laviplan.rewards.primitive import (
    make_advice_format_reward,
    make_binary_alignment_reward,
    make_regex_reward,
)
from laviplan.rewards.trajectory import make_format_reward, make_planning_reward

__all__ = ["REWARD_FACTORIES", "register_reward", "get_reward", "available_rewards"]

RewardFunc = Callable[..., list]

#: name -> factory(**params) -> reward function.
REWARD_FACTORIES: dict[str, Callable[..., RewardFunc]] = {
    "format": make_format_reward,
    "planning": make_planning_reward,
    "binary_alignment": make_binary_alignment_reward,
    "regex": make_regex_reward,
    "advice_format": make_advice_format_reward,
    "consistency": make_consistency_reward,
}


def register_reward(name: str, factory: Callable[..., RewardFunc]) -> None:
    """Register a reward factory under ``name`` (later registrations replace earlier ones)."""
    REWARD_FACTORIES[name] = factory


def available_rewards() -> list[str]:
    return sorted(REWARD_FACTORIES)


def _import_dotted(path: str) -> Any:
    module, sep, attr = path.partition(":")
    if not sep:
        module, _, attr = path.rpartition(".")
    if not module or not attr:
        raise ImportError(path)
    return getattr(importlib.import_module(module), attr)


def get_reward(name: str, **params: Any) -> RewardFunc:
    """The reward function for ``name`` (registry first, then a dotted import path)."""
    if name in REWARD_FACTORIES:
        func = REWARD_FACTORIES[name](**params)
    elif "." in name or ":" in name:
        try:
            obj = _import_dotted(name)
        except (ImportError, AttributeError) as exc:
            raise KeyError(f"cannot import reward '{name}': {exc}") from None
        if not callable(obj):
            raise KeyError(f"reward '{name}' is not callable")
        func = obj(**params) if params else obj
        if not callable(func):
            raise KeyError(f"reward factory '{name}' did not return a callable")
        return func
    else:
        hint = difflib.get_close_matches(name, REWARD_FACTORIES, n=1)
        did = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise KeyError(
            f"unknown reward '{name}'{did}; known: {', '.join(available_rewards())}; "
            "or give a dotted path 'package.module.function'"
        )
    # Name the function after the registry entry, so trl logs it as rewards/<name>.
    named = functools.wraps(func)(lambda *a, **k: func(*a, **k))
    named.__name__ = named.__qualname__ = f"{name}_reward"
    return named

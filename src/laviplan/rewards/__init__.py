"""Reward functions with trl's signature. Pure numpy: no torch or transformers import.

>>> from laviplan.rewards import format_reward, planning_reward
"""

from laviplan.rewards.consistency import consistency_reward, make_consistency_reward
from laviplan.rewards.primitive import advice_format_reward, binary_alignment_reward, regex_reward
from laviplan.rewards.registry import available_rewards, get_reward, register_reward
from laviplan.rewards.trajectory import (
    DEFAULT_FLOOR_ERROR_PX,
    DEFAULT_NUM_POINTS,
    completion_text,
    format_reward,
    make_format_reward,
    make_planning_reward,
    parse_trajectory,
    planning_reward,
)

__all__ = [
    "advice_format_reward",
    "binary_alignment_reward",
    "regex_reward",
    "DEFAULT_FLOOR_ERROR_PX",
    "DEFAULT_NUM_POINTS",
    "available_rewards",
    "completion_text",
    "consistency_reward",
    "make_consistency_reward",
    "format_reward",
    "get_reward",
    "make_format_reward",
    "make_planning_reward",
    "parse_trajectory",
    "planning_reward",
    "register_reward",
]

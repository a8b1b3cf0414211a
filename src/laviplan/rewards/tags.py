"""The ``<think>...</think><answer>...</answer>`` completion layout shared by every text reward.

>>> split_think_answer(" <think>cones</think>\\n<answer>[[1, 2]]</answer> ")
('cones', '[[1, 2]]')
>>> split_think_answer("<think>a</think>b<answer>c</answer>") is None
True
"""

from __future__ import annotations

THINK_OPEN, THINK_CLOSE = "<think>", "</think>"
ANSWER_OPEN, ANSWER_CLOSE = "<answer>", "</answer>"
_TAGS = (THINK_OPEN, THINK_CLOSE, ANSWER_OPEN, ANSWER_CLOSE)

__all__ = ["split_think_answer", "answer_body", "THINK_OPEN", "THINK_CLOSE", "ANSWER_OPEN", "ANSWER_CLOSE"]


def split_think_answer(text: str) -> tuple[str, str] | None:
    """``(reasoning, answer)`` iff ``text`` is exactly one think block then one answer block.

    Whitespace around and between the blocks is allowed, nothing else; each tag appears once.
    """
    t = text.strip()
    if not (t.startswith(THINK_OPEN) and t.endswith(ANSWER_CLOSE)):
        return None
    for tag in _TAGS:
        if t.count(tag) != 1:
            return None
    i = t.index(THINK_CLOSE)
    j = t.index(ANSWER_OPEN)
    if j < i or t[i + len(THINK_CLOSE) : j].strip():
        return None
    return t[len(THINK_OPEN) : i], t[j + len(ANSWER_OPEN) : -len(ANSWER_CLOSE)]


def answer_body(text: str) -> str | None:
    """The body of the single ``<answer>`` block; None if missing, repeated or nested.

    >>> answer_body("<think>x</think><answer> <Left, Acc> </answer>")
    ' <Left, Acc> '
    """
    if text.count(ANSWER_OPEN) != 1 or text.count(ANSWER_CLOSE) != 1:
        return None
    i = text.index(ANSWER_OPEN) + len(ANSWER_OPEN)
    j = text.index(ANSWER_CLOSE)
    return text[i:j] if j >= i else None

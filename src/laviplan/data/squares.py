"""The square task: a text-free check that a VLM's image path carries *what* and *where*.

Each image is a grey square canvas (112 x 112 pixels by default) with one coloured square on it.
The prompt is the same for every row, so only the image can tell the answer:

- ``quadrant``: "Where is the square?" -> ``top-left``, ``top-right``, ``bottom-left`` or
  ``bottom-right`` (the square lies wholly inside that quadrant; its colour is random);
- ``colour``: "What colour is the square?" -> ``red``, ``green``, ``blue`` or ``yellow`` (the square
  lies anywhere).

Both tasks have four balanced classes (chance 25 %). A model that reads colour but not quadrant
sees *what* but not *where*. It is the ``squares`` builder of ``laviplan sft`` (and ``laviplan
rft``: the ``answer`` column carries the label):

    laviplan sft --config configs/laviplan/tiny_squares_sft.yaml data.options.task=colour

``data.options`` (:class:`SquareOptions`) picks the task, the number of rows and the part: ``train``
and ``test`` images come from different random streams (``numpy.random.default_rng([seed, part,
i])``), so the test part is held out whatever the row count. Images are drawn in memory (no files);
``data.annotations`` only names the set in the model card.

>>> rows = square_rows(_Data(options={"task": "quadrant", "n": 4}), seed=0)
>>> [r["completion"][0]["content"] for r in rows] == [r["answer"] for r in rows]
True
>>> rows[0]["prompt"][0]["content"][1]["text"], rows[0]["images"][0].size
('Where is the square?', (112, 112))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator

from laviplan.config import ConfigError, StrictModel

__all__ = ["QUADRANTS", "COLOURS", "QUESTIONS", "SquareOptions", "draw_square", "square_rows"]

QUADRANTS = ("top-left", "top-right", "bottom-left", "bottom-right")
COLOURS = {"red": (220, 40, 40), "green": (40, 190, 60), "blue": (40, 80, 230), "yellow": (235, 215, 40)}
QUESTIONS = {"quadrant": "Where is the square?", "colour": "What colour is the square?"}
BACKGROUND = 128
_PARTS = {"train": 0, "test": 1}


class SquareOptions(StrictModel):
    """``data.options`` of the ``squares`` builder."""

    task: Literal["quadrant", "colour"] = Field("quadrant", description="what the answer names")
    n: int = Field(512, gt=0, description="rows (images) to draw; the classes take turns, so they are balanced")
    part: Literal["train", "test"] = Field("train", description="which random stream: test is held out")
    image_size: int = Field(112, ge=32, description="side of the square canvas in pixels")
    min_side: int = Field(16, gt=0, description="smallest square side in pixels")
    max_side: int = Field(36, gt=0, description="largest square side in pixels")

    @model_validator(mode="after")
    def _check(self) -> "SquareOptions":
        if self.min_side > self.max_side:
            raise ValueError("min_side must be <= max_side")
        if 2 * self.max_side > self.image_size:
            raise ValueError(f"max_side {self.max_side} does not fit in a quadrant of image_size {self.image_size}")
        return self


def draw_square(label: str, rng: np.random.Generator, opts: SquareOptions):
    """One RGB PIL image whose answer is ``label`` (a quadrant or a colour name)."""
    from PIL import Image

    size = opts.image_size
    side = int(rng.integers(opts.min_side, opts.max_side + 1))
    if opts.task == "quadrant":
        colour = COLOURS[list(COLOURS)[int(rng.integers(len(COLOURS)))]]
        half = size // 2
        row, col = divmod(QUADRANTS.index(label), 2)
        y0 = row * half + int(rng.integers(0, half - side + 1))
        x0 = col * half + int(rng.integers(0, half - side + 1))
    else:
        colour = COLOURS[label]
        y0, x0 = (int(v) for v in rng.integers(0, size - side + 1, size=2))
    img = np.full((size, size, 3), BACKGROUND, np.uint8)
    img[y0 : y0 + side, x0 : x0 + side] = colour
    return Image.fromarray(img)


def _options(data: Any) -> SquareOptions:
    try:
        return SquareOptions.model_validate(getattr(data, "options", None) or {})
    except ValidationError as exc:
        err = exc.errors()[0]
        key = "".join(f".{p}" for p in err["loc"])
        raise ConfigError(f"data.options{key}: {err['msg']}") from None


def square_rows(data: Any, seed: int, with_completion: bool = True) -> list[dict[str, Any]]:
    """The ``squares`` row builder: ``data.options.n`` rows of trl's conversational format, with the
    label in an ``answer`` column (and as the completion when ``with_completion``)."""
    opts = _options(data)
    if getattr(data, "images_root", None) is not None:
        raise ConfigError("data.images_root: the squares builder draws its images in memory; leave it unset")
    labels = QUADRANTS if opts.task == "quadrant" else tuple(COLOURS)
    question = QUESTIONS[opts.task]
    rows = []
    for i in range(opts.n):
        label = labels[i % len(labels)]
        image = draw_square(label, np.random.default_rng([seed, _PARTS[opts.part], i]), opts)
        row = {
            "id": f"{opts.task}-{opts.part}-{i}",
            "prompt": [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": question}]}],
            "images": [image],
            "answer": label,
        }
        if with_completion:
            row["completion"] = [{"role": "assistant", "content": label}]
        rows.append(row)
    return rows


@dataclass
class _Data:
    """A stand-in ``data`` section for the doctest."""

    options: dict = field(default_factory=dict)
    images_root: str | None = None

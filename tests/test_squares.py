"""The square task and the vision-path check: every tiny family reads *what* and *where* from its image."""

from pathlib import Path

import numpy as np
import pytest

from laviplan.config import ConfigError, load_config
from laviplan.data.squares import BACKGROUND, COLOURS, QUADRANTS, square_rows
from laviplan.train.sections import DataSection

RECIPE = Path(__file__).resolve().parents[1] / "configs" / "laviplan" / "tiny_squares_sft.yaml"


def _data(**options):
    return DataSection(builder="squares", annotations="squares", options=options, images_root=None, val_annotations=None,
                       split="sft")


def _square_box(image):
    """(y0, y1, x0, x1, rgb) of the one non-background square, found by hand from the pixels."""
    px = np.asarray(image)
    ys, xs = np.nonzero((px != BACKGROUND).any(-1))
    return ys.min(), ys.max() + 1, xs.min(), xs.max() + 1, tuple(px[ys[0], xs[0]])


def test_quadrant_rows_put_the_square_in_the_named_quadrant():
    rows = square_rows(_data(task="quadrant", n=40), seed=3)
    assert [r["answer"] for r in rows[:4]] == list(QUADRANTS)  # the classes take turns: balanced
    for r in rows:
        y0, y1, x0, x1, rgb = _square_box(r["images"][0])
        assert 16 <= y1 - y0 == x1 - x0 <= 36 and rgb in COLOURS.values()
        top, left = y1 <= 56, x1 <= 56
        assert (y0 >= 56 or top) and (x0 >= 56 or left)  # wholly inside one quadrant
        assert r["answer"] == f"{'top' if top else 'bottom'}-{'left' if left else 'right'}"
        assert r["completion"] == [{"role": "assistant", "content": r["answer"]}]
        assert r["prompt"][0]["content"][1]["text"] == "Where is the square?"


def test_colour_rows_name_the_square_colour_and_parts_differ():
    rows = square_rows(_data(task="colour", n=8), seed=0)
    assert [_square_box(r["images"][0])[4] for r in rows] == [COLOURS[r["answer"]] for r in rows]
    assert {r["prompt"][0]["content"][1]["text"] for r in rows} == {"What colour is the square?"}
    again = square_rows(_data(task="colour", n=8), seed=0)
    test = square_rows(_data(task="colour", n=8, part="test"), seed=0)
    assert all(np.array_equal(a["images"][0], b["images"][0]) for a, b in zip(rows, again))  # deterministic
    assert not any(np.array_equal(a["images"][0], b["images"][0]) for a, b in zip(rows, test))  # held out
    assert "completion" not in square_rows(_data(n=2), 0, with_completion=False)[0]


def test_bad_square_options_name_the_key():
    with pytest.raises(ConfigError, match="data.options.task"):
        square_rows(_data(task="shape"), 0)
    with pytest.raises(ConfigError, match="does not fit in a quadrant"):
        square_rows(_data(max_side=60), 0)
    with pytest.raises(ConfigError, match="data.options.colour"):
        square_rows(_data(colour="red"), 0)
    with pytest.raises(ConfigError, match="data.images_root"):
        square_rows(DataSection(builder="squares", annotations="squares", images_root=".", val_annotations=None,
                                split="sft", options={}), 0)


def _check(tmp_path, family, task, steps, every):
    from laviplan.eval.squares import run_square_check
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.train.sft_config import SFTRunConfig

    model = tmp_path / family
    if not model.exists():
        build_tiny_vlm(TinyVLMConfig(family=family), model)  # the `laviplan model tiny --family F` defaults
    cfg = load_config(SFTRunConfig, RECIPE, [f"model.name_or_path={model}", f"output_dir={tmp_path / task}",
                                             f"data.options.task={task}", f"train.max_steps={steps}"])
    return run_square_check(cfg, every=every, n_test=64)


def _assert_reads_the_image(result, steps):
    assert result["accuracy"] >= 0.9, result
    assert result["accuracy_shuffled"] <= 0.45, result  # chance is 0.25: the answer comes from the image
    if result["history"][:-1]:
        assert result["steps_to_threshold"] is not None and result["steps_to_threshold"] <= steps, result


def test_qwen2_vl_reads_quadrant_and_colour_through_laviplan_sft(tmp_path):
    """The default tiny twin, through `laviplan sft` with tiny_sft's optimiser: >= 90 % held-out
    within 400 steps (quadrant) and 100 steps (colour), chance with the images shuffled."""
    _assert_reads_the_image(_check(tmp_path, "qwen2_vl", "quadrant", 400, every=0), 400)
    _assert_reads_the_image(_check(tmp_path, "qwen2_vl", "colour", 100, every=0), 100)


@pytest.mark.slow
@pytest.mark.parametrize("family", ["qwen2_vl", "qwen2_5_vl", "mllama"])
def test_every_family_reads_quadrant_and_colour(tmp_path, family):
    quadrant = _check(tmp_path, family, "quadrant", 400, every=25)
    _assert_reads_the_image(quadrant, 400)
    colour = _check(tmp_path, family, "colour", 100, every=25)
    _assert_reads_the_image(colour, 100)

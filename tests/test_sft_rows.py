"""Prompt/completion rows: hand-checked contents, answer frames, and acceptance by trl's GRPOTrainer."""

import sys
from pathlib import Path

import numpy as np
import pytest

from laviplan.data.prompts import (
    PromptConfig,
    from_answer_frame,
    reasoning_target,
    sample_to_row,
    to_answer_frame,
)
from laviplan.rewards import format_reward, parse_trajectory

sys.path.insert(0, str(Path(__file__).parent))
from sft_helpers import make_samples  # noqa: E402


def test_row_contents(tmp_path):
    s = make_samples(tmp_path, n=2)[1]
    row = sample_to_row(s)
    assert row["id"] == "s1" and row["width"] == 160 and row["height"] == 90
    assert row["prompt"][0]["role"] == "user"
    assert row["prompt"][0]["content"][0] == {"type": "image"}
    assert "160 x 90 pixels" in row["prompt"][0]["content"][1]["text"]
    assert row["images"] == [s.image_path]
    text = row["completion"][0]["content"]
    assert text.startswith("<think>Cones on the right.</think><answer>[[80, 89], ")
    assert format_reward([text]) == [1.0]
    np.testing.assert_allclose(parse_trajectory(text), np.rint(s.trajectory))
    assert "completion" not in sample_to_row(s, with_completion=False)


def test_reasoning_fallback_and_no_think(tmp_path):
    s = make_samples(tmp_path, n=1)[0]  # description None
    assert sample_to_row(s)["completion"][0]["content"].startswith("<think>Work zone objects: 1 Cone.</think>")
    bare = sample_to_row(s, PromptConfig(think=False))["completion"][0]["content"]
    assert bare.startswith("<answer>[[") and "<think>" not in bare
    assert reasoning_target("  No Description ", None) == "No work zone objects are visible."


def test_resized_answer_frame_roundtrip(tmp_path):
    cfg = PromptConfig(answer_frame="resized", resized_longest_edge=80)
    s = make_samples(tmp_path, n=1)[0]  # 160 x 90 -> 80 x 45
    row = sample_to_row(s, cfg)
    assert (row["width"], row["height"]) == (80, 45)
    assert "80 x 45 pixels" in row["prompt"][0]["content"][1]["text"]
    np.testing.assert_allclose(row["trajectory"][0], [40.0, 44.5])
    pts = to_answer_frame(s.trajectory, 160, 90, cfg)
    np.testing.assert_allclose(from_answer_frame(pts, 160, 90, cfg), s.trajectory)


def test_rows_work_in_grpo_trainer(tmp_path):
    """The same rows (without completion) drive trl's GRPOTrainer; columns reach the rewards."""
    pytest.importorskip("trl")
    from trl import GRPOConfig, GRPOTrainer

    from laviplan.data.prompts import samples_to_dataset
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.models.vlm import load_processor, load_vlm

    build_tiny_vlm(TinyVLMConfig(hidden_size=32, num_layers=1, intermediate_size=64), tmp_path / "m")
    ds = samples_to_dataset(make_samples(tmp_path / "img", n=2), with_completion=False)
    seen = {}

    def probe(completions, trajectory, width, height, id, **kwargs):
        seen.update(n=len(completions), width=list(width), ids=list(id), points=len(trajectory[0]))
        return [0.0] * len(completions)

    args = GRPOConfig(output_dir=str(tmp_path / "out"), max_steps=1, per_device_train_batch_size=2,
                      num_generations=2, max_completion_length=4, report_to="none", bf16=False,
                      use_cpu=True, remove_unused_columns=False, disable_tqdm=True, save_strategy="no")
    trainer = GRPOTrainer(model=load_vlm(str(tmp_path / "m")), reward_funcs=[probe, format_reward], args=args,
                          train_dataset=ds, processing_class=load_processor(str(tmp_path / "m")))
    trainer.train()
    assert seen["n"] == 2 and seen["width"] == [160, 160] and seen["points"] == 20
    assert seen["ids"][0] in {"s0", "s1"}


def test_scene_question_rows_answer_from_the_scene(tmp_path):
    """The roadwork_questions builder: per sample of the roadwork pools, the manoeuvre clause of its
    description and the last point of its path, as short answers to fixed questions."""
    from laviplan.config import ConfigError
    from laviplan.data.prompts import roadwork_rows, scene_question_rows
    from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset
    from laviplan.train.sections import DataSection

    generate_road_dataset(tmp_path, SynthRoadConfig(n=12, seed=0, width=160, height=96), progress=False)
    data = DataSection(builder="roadwork_questions", images_root=str(tmp_path), split="all", val_annotations=None, options={},
                       annotations=str(tmp_path / "annotations" / "trajectories_train_equidistant.json"))
    main = roadwork_rows(data.model_copy(update={"builder": "roadwork"}), 0)
    rows = scene_question_rows(data, 0)
    assert len(rows) == 2 * len(main)
    by_id = {r["id"]: r for r in rows}
    for m in main:
        way, end = by_id[m["id"] + "/maneuver"], by_id[m["id"] + "/path_end"]
        assert way["source_id"] == end["source_id"] == m["id"] and way["images"] == m["images"]
        reasoning = m["completion"][0]["content"].split("<think>")[1].split("</think>")[0]
        assert way["completion"][0]["content"] == reasoning.split(":")[0] + "."
        assert reasoning.startswith(("Keep", "Shift"))
        x, y = m["trajectory"][-1]
        assert end["completion"][0]["content"] == f"[{round(x)}, {round(y)}]"
        assert [p["text"] for p in end["prompt"][0]["content"][1:]] == ["Where does our path end?"]
    only = scene_question_rows(data.model_copy(update={"options": {"questions": ["maneuver"]}}), 0)
    assert [r["id"] for r in only] == [m["id"] + "/maneuver" for m in main]
    with pytest.raises(ConfigError, match=r"data.options.questions.0"):
        scene_question_rows(data.model_copy(update={"options": {"questions": ["lanes"]}}), 0)

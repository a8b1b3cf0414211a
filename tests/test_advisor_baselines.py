"""The advisor's baselines: the text-only lookup (hand-built) and the image probe (a picture that
decides the answer, true vs shuffled)."""

from types import SimpleNamespace

import numpy as np
import pytest

from laviplan.data.scenes import example_scene_dict, write_scenes


def test_text_only_lookup_hand_built(monkeypatch):
    """Keys (command, speed bin, acceleration sign, speed limit) from train scenes, backed off to
    (command, speed bin, limit) and then the command when a key has fewer than 3 train scenes."""
    from laviplan.reproduce import baselines

    def scene(split, cmd, v, a, prim, limit=13.9):
        return SimpleNamespace(split=split, command=cmd, primitive=prim, speed_limit=limit,
                               ego=SimpleNamespace(speed=v, acceleration=[a, 0.0]))

    fake = [scene("train", "left", 4.0, -1.0, "<Left, Dec>"), scene("train", "left", 4.2, -0.9, "<Left, Dec>"),
            scene("train", "left", 3.8, -0.5, "<Left, Dec>"), scene("train", "left", 4.1, -0.8, "<Left, Keep>"),
            scene("train", "left", 4.0, 0.0, "<Left, Keep>", limit=8.3),
            scene("train", "straight", 10.0, 0.0, "<Straight, Keep>"),
            scene("train", "straight", 10.0, 0.9, "<Straight, Acc>"),
            scene("train", "straight", 10.2, 0.0, "<Straight, Keep>"),
            scene("val", "left", 4.0, -1.0, "<Right, Stop>"),              # never fitted, never scored
            scene("test", "left", 3.9, -1.2, "<Left, Dec>"),               # full key, 4 scenes: Dec (3 of 4)
            scene("test", "straight", 10.1, 0.1, "<Straight, Keep>"),      # 2 scenes -> (straight, 5, 13.9): Keep
            scene("test", "left", 4.0, 0.0, "<Left, Keep>", limit=8.3),   # 1 scene, twice -> (left,): Dec (3 of 5)
            scene("test", "right", 6.0, 1.0, "<Left, Dec>")]               # unseen -> overall majority: Dec
    monkeypatch.setattr("laviplan.data.scenes.read_scenes", lambda path: fake)
    res = baselines.text_only_advice("scenes.jsonl")
    assert res["n"] == 4 and res["keys"] == 4 and res["all_match"] == pytest.approx(0.75)
    assert res["majority_share"] == pytest.approx(0.5)


def _scene_set(tmp_path, n=240, size=32):
    """Scenes alike in every number of the prompt; the picture alone decides: a bright block in
    the top half is a stop, in the bottom half a go."""
    import cv2

    rng = np.random.default_rng(0)
    (tmp_path / "images").mkdir()
    scenes = []
    for i in range(n):
        stop = bool(rng.random() < 0.5)
        img = rng.integers(0, 60, (size, size, 3), dtype=np.uint8)
        r0 = int(rng.integers(0, size // 2 - 6)) + (0 if stop else size // 2)
        c0 = int(rng.integers(0, size - 6))
        img[r0 : r0 + 6, c0 : c0 + 6] = 255
        cv2.imwrite(str(tmp_path / f"images/{i}.png"), img)
        split = "train" if i % 6 < 4 else "val" if i % 6 == 4 else "test"
        scenes.append(example_scene_dict() | {"token": f"s{i}", "image": f"images/{i}.png", "split": split,
                                              "primitive": "<Straight, Stop>" if stop else "<Straight, Acc>"})
    write_scenes(tmp_path / "scenes.jsonl", scenes)
    return tmp_path / "scenes.jsonl"


def test_image_probe_reads_the_picture_and_falls_back_when_shuffled(tmp_path):
    from laviplan.eval.image_probe import ProbeConfig, image_probe

    path = _scene_set(tmp_path)
    cfg = ProbeConfig(epochs=12, batch_size=16, width=8)
    true = image_probe(path, config=cfg)
    shuffled = image_probe(path, shuffle=True, config=cfg)
    assert true["n"] == 40 and true["all_match"] >= 0.9, true
    assert shuffled["all_match"] <= 0.75, shuffled  # the numbers alone: about the majority share
    assert true["shuffled"] is False and shuffled["shuffled"] is True and 1 <= true["best_epoch"] <= 12


def test_image_probe_names_a_missing_image(tmp_path):
    from laviplan.eval.image_probe import ProbeConfig, image_probe

    path = _scene_set(tmp_path, n=12)
    (tmp_path / "images/3.png").unlink()
    with pytest.raises(FileNotFoundError, match="scene s3"):
        image_probe(path, config=ProbeConfig(epochs=1))


def test_prompt_numbers_are_the_prompt_s():
    from laviplan.data.advice import ego_status_text
    from laviplan.data.scenes import Scene
    from laviplan.eval.image_probe import prompt_numbers

    s = Scene.model_validate(example_scene_dict() | {"speed_limit": 13.8889,
                                                     "ego": {"velocity": [5.04, 0.0], "acceleration": [-0.66, 0.0]}})
    assert ego_status_text(s) == ("Ego speed 5.0 m/s, acceleration -0.7 m/s^2, speed limit 13.9 m/s, "
                                  "driving command: go straight.")
    assert prompt_numbers(s) == [5.0, -0.7, 13.9, 0.0, 0.0, 1.0, 0.0, 0.0]

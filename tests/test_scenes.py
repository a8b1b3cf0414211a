"""Scene schema, reader/writer, query API, BEV raster and the synth-bev generator."""

import json
from collections import Counter

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.actions import parse_action
from laviplan.cli import app
from laviplan.data.scenes import Scene, SceneError, example_scene_dict, read_scenes, render_bev, write_scenes
from laviplan.data.synth.bev import generate_scenes
from laviplan.metrics.pdms import score_scene


def test_roundtrip_and_extras(tmp_path):
    d = example_scene_dict() | {"my_extra": {"a": 1}, "split": "val"}
    write_scenes(tmp_path / "s.jsonl", [d])
    (s,) = read_scenes(tmp_path / "s.jsonl")
    assert s.split == "val" and s.model_extra["my_extra"] == {"a": 1}
    assert s.agent_poses.shape == (1, 41, 3) and s.reference_array.shape == (8, 3)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["agents"][0]["poses"].pop(), "expected 41 poses"),
        (lambda d: d["expert"].pop(), "expected 8 poses"),
        (lambda d: d.__setitem__("drivable_area", [[[0, 0], [1, 1], [1, 0], [0, 1]]]), "not a valid polygon"),
        (lambda d: d["agents"][0].__setitem__("type", "car"), "agents.0.type"),
        (lambda d: d.__setitem__("dt", 0.5), "dt must be 0.1"),
        (lambda d: d["agents"].append(dict(d["agents"][0])), "duplicate agent id"),
    ],
)
def test_reader_errors_name_line_and_token(tmp_path, mutate, message):
    good, bad = example_scene_dict(), example_scene_dict()
    bad["token"] = "broken"
    mutate(bad)
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(SceneError, match=rf"line 2 \(token 'broken'\).*{message}"):
        read_scenes(p)


def test_queries():
    s = Scene.model_validate(example_scene_dict())
    a = s.agents_at(4.5)[0]  # past the log: constant velocity (5 m/s)
    assert a["x"] == pytest.approx(20 + 5 * 4.5)
    assert [lane.id for lane in s.lanes_at(0.0, 3.0)] == ["l1"]
    assert s.lanes_at(0.0, 10.0) == []


def test_render_bev_channels():
    s = Scene.model_validate(example_scene_dict())
    img = render_bev(s, size=128, meters=64.0)
    assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    # Lead car 20 m ahead -> red channel above the ego (row 96 - 20*2 = 56), ego in blue at row ~93.
    assert img[50:62, 60:68, 0].max() >= 200 and img[:40, :, 0].max() == 0
    assert img[88:96, 62:66, 2].max() >= 200
    assert img[..., 1].max() >= 200  # route


@pytest.fixture(scope="module")
def generated():
    return generate_scenes(60, seed=3)


def test_generator_is_deterministic(generated):
    again, _ = generate_scenes(5, seed=3)
    assert json.dumps(again) == json.dumps(generated[0][:5])
    other, _ = generate_scenes(5, seed=4)
    assert json.dumps(other) != json.dumps(again)


def test_generated_scenes_validate_and_expert_scores_one(generated):
    scenes, stats = generated
    parsed = [Scene.model_validate(d) for d in scenes]
    assert {s.split for s in parsed} <= {"train", "val", "test"}
    for s in parsed:
        assert parse_action(s.primitive) is not None
        fams = Counter(q.family for q in s.qa)
        assert fams["semantic"] >= 1 and fams["driving"] >= 1
    pdms = [score_scene(s, s.expert_array[None])["pdms"][0] for s in parsed[:20]]
    assert np.mean(pdms) == pytest.approx(1.0)
    # Several directions and speeds appear even in 60 scenes.
    prims = Counter(s.primitive for s in parsed)
    assert len({p.split(",")[0] for p in prims}) >= 4 and len({p.split(",")[1] for p in prims}) >= 3


def test_synth_bev_cli(tmp_path):
    res = CliRunner().invoke(app, ["data", "synth-bev", "--out", str(tmp_path), "--n", "6", "--image-size", "64"])
    assert res.exit_code == 0, res.output
    scenes = read_scenes(tmp_path / "scenes.jsonl")
    assert len(scenes) == 6 and all((tmp_path / s.image).is_file() for s in scenes)
    assert json.loads((tmp_path / "summary.json").read_text())["n"] == 6

"""The synthetic ROADWork-format generator: round trip through the loader, determinism, balance."""

import hashlib
import json

import numpy as np
import pytest

from laviplan.config import ConfigError
from laviplan.data.roadwork import load_roadwork, resample_polyline
from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset


def _digest(folder):
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != "summary.json":
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    summary = generate_road_dataset(out, SynthRoadConfig(n=60, seed=3, coda_n=3), progress=False)
    return out, summary


def test_round_trip_through_the_official_loader(synth):
    out, summary = synth
    ann = out / "annotations"
    train = json.loads((ann / "trajectories_train_equidistant.json").read_text())
    val = json.loads((ann / "trajectories_val_equidistant.json").read_text())
    assert (len(train), len(val)) == (48, 12) == (summary["train"], summary["val"])
    samples = load_roadwork(
        [ann / "trajectories_train_equidistant.json", ann / "trajectories_val_equidistant.json"],
        scene_annotations=sorted((out / "scene" / "annotations").glob("*.json")),
    )
    assert len(samples) == 60
    for s, rec in zip(samples, train + val):
        assert s.id == rec["id"] and (s.width, s.height) == (320, 192)
        written = np.array([[p["x"], p["y"]] for p in rec["trajectory"]])
        # The file is equidistant along the dense path; the loader re-spaces along its chords.
        np.testing.assert_allclose(s.trajectory, resample_polyline(written, 20))
        np.testing.assert_allclose(s.trajectory, written, atol=4.0)
        np.testing.assert_allclose(s.trajectory[[0, -1]], written[[0, -1]])
        assert s.trajectory[0, 1] > s.trajectory[-1, 1]  # near-to-far
        assert (s.trajectory[:, 0] >= 0).all() and (s.trajectory[:, 0] < 320).all()
        assert s.description and s.scene["scene_description"] == s.description
        for obj in s.objects:
            x, y, w, h = obj["bbox"]
            assert 0 <= x and 0 <= y and x + w <= 320 and y + h <= 192


def test_descriptions_match_the_path(synth):
    out, _ = synth
    samples = load_roadwork(out / "annotations" / "trajectories_train_equidistant.json")
    n_shift = 0
    for s in samples:
        dx = s.trajectory[-1, 0] - s.trajectory[0, 0]
        text = s.description.lower()
        if "shift left" in text:
            n_shift += 1
            mid = s.trajectory[len(s.trajectory) // 2, 0] - s.trajectory[0, 0]
            assert min(dx, mid) < -5, (s.id, s.description, dx)
        elif "shift right" in text:
            n_shift += 1
            mid = s.trajectory[len(s.trajectory) // 2, 0] - s.trajectory[0, 0]
            assert max(dx, mid) > 5, (s.id, s.description, dx)
        if "keep straight" in text:
            assert not s.is_hard()
    assert n_shift >= 5


def test_easy_hard_mix_is_balanced(synth):
    _, summary = synth
    assert summary["easy"] + summary["hard"] == 60
    assert 0.25 <= summary["hard"] / 60 <= 0.6


def test_generation_is_deterministic_per_seed(tmp_path, synth):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    generate_road_dataset(a, SynthRoadConfig(n=6, seed=1), progress=False)
    generate_road_dataset(b, SynthRoadConfig(n=6, seed=1), progress=False)
    generate_road_dataset(c, SynthRoadConfig(n=6, seed=2), progress=False)
    assert _digest(a) == _digest(b) != _digest(c)
    # Scene i does not depend on n: the first scene equals the first of a larger set.
    d = tmp_path / "d"
    generate_road_dataset(d, SynthRoadConfig(n=9, seed=1, val_fraction=0.5), progress=False)
    assert (a / "images" / "synth_s1_00000.jpg").read_bytes() == (
        d / "images" / "synth_s1_00000.jpg"
    ).read_bytes()


def test_refuses_to_overwrite(synth):
    out, _ = synth
    with pytest.raises(ConfigError, match="already holds a dataset"):
        generate_road_dataset(out, SynthRoadConfig(n=2), progress=False)


def test_image_size_is_configurable(tmp_path):
    generate_road_dataset(
        tmp_path, SynthRoadConfig(n=2, width=160, height=96, val_fraction=0), progress=False
    )
    (s0, s1) = load_roadwork(tmp_path / "annotations" / "trajectories_train_equidistant.json")
    assert (s0.width, s0.height) == (160, 96)
    assert (
        json.loads((tmp_path / "annotations" / "trajectories_val_equidistant.json").read_text())
        == []
    )

"""LaViPlan's SFT/RFT partition: counts, ratios, determinism, the official split switch."""

import json
from pathlib import Path

import numpy as np
import pytest

from laviplan.config import ConfigError
from laviplan.data.roadwork import RoadworkDataConfig, RoadworkSample
from laviplan.data.splits import laviplan_split, split_counts, split_roadwork
from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset


def _pool(n_easy, n_hard):
    out = []
    for i in range(n_easy + n_hard):
        dx = 0.0 if i < n_easy else 10.0 + i  # hard: std(x/W) > 0.04 for W=100
        out.append(
            RoadworkSample(
                f"s{i}", Path("x.jpg"), 100, 100, np.array([[50.0, 99.0], [50.0 + dx, 10.0]])
            )
        )
    return out


def test_counts_and_ratio():
    pool = _pool(700, 300)
    parts = laviplan_split(pool)
    counts = split_counts(parts)
    assert counts["rft"] == {"n": 200, "easy": 120, "hard": 80}  # 20 %, 6:4
    assert counts["sft"] == {"n": 800, "easy": 580, "hard": 220}
    ids = [s.id for s in parts["sft"]] + [s.id for s in parts["rft"]]
    assert sorted(ids) == sorted(s.id for s in pool) and len(set(ids)) == 1000  # a partition
    # Input order is kept inside each split.
    assert [s.id for s in parts["rft"]] == sorted(
        (s.id for s in parts["rft"]), key=lambda x: int(x[1:])
    )


def test_other_ratio_and_fraction():
    counts = split_counts(laviplan_split(_pool(500, 500), sft_fraction=0.7, rft_easy_hard=(1, 1)))
    assert counts["rft"] == {"n": 300, "easy": 150, "hard": 150}


def test_short_class_is_filled_by_the_other():
    counts = split_counts(laviplan_split(_pool(95, 5), rft_easy_hard=(6, 4)))
    assert counts["rft"] == {"n": 20, "easy": 15, "hard": 5}


def test_rft_spans_the_difficulty_range_and_is_seeded():
    pool = _pool(0, 1000)
    a = laviplan_split(pool, rft_easy_hard=(0, 1), seed=0)["rft"]
    b = laviplan_split(pool, rft_easy_hard=(0, 1), seed=0)["rft"]
    c = laviplan_split(pool, rft_easy_hard=(0, 1), seed=1)["rft"]
    assert [s.id for s in a] == [s.id for s in b] != [s.id for s in c]
    stds = sorted(s.lateral_std for s in a)
    all_stds = sorted(s.lateral_std for s in pool)
    assert stds[0] <= all_stds[10] and stds[-1] >= all_stds[-11]  # both ends covered


def test_bad_arguments():
    with pytest.raises(ConfigError, match="sft_fraction"):
        laviplan_split(_pool(5, 5), sft_fraction=1.0)
    with pytest.raises(ConfigError, match="rft_easy_hard"):
        laviplan_split(_pool(5, 5), rft_easy_hard=(0, 0))


def test_official_switch_keeps_val_out(tmp_path):
    generate_road_dataset(
        tmp_path, SynthRoadConfig(n=20, seed=0, val_fraction=0.25), progress=False
    )
    ann = tmp_path / "annotations"
    train, val = (
        ann / "trajectories_train_equidistant.json",
        ann / "trajectories_val_equidistant.json",
    )
    official = split_roadwork(
        RoadworkDataConfig(annotations=train, val_annotations=val, split="official")
    )
    assert [len(official[k]) for k in ("sft", "rft", "val")] == [12, 3, 5]
    val_ids = {r["id"] for r in json.loads(val.read_text())}
    assert {s.id for s in official["val"]} == val_ids
    assert not val_ids & {s.id for s in official["sft"] + official["rft"]}
    pooled = split_roadwork(RoadworkDataConfig(annotations=[train, val]))
    assert [len(pooled[k]) for k in ("sft", "rft", "val")] == [16, 4, 0]
    with pytest.raises(ConfigError, match="val_annotations"):
        split_roadwork(RoadworkDataConfig(annotations=train, split="official"))


def test_cli_roadwork_info_prints_counts_and_splits(tmp_path):
    from typer.testing import CliRunner

    from laviplan.cli import app

    generate_road_dataset(
        tmp_path, SynthRoadConfig(n=20, seed=0, val_fraction=0.25), progress=False
    )
    ann = tmp_path / "annotations"
    res = CliRunner().invoke(
        app,
        [
            "data",
            "roadwork-info",
            "--data",
            str(ann / "trajectories_train_equidistant.json"),
            "--val",
            str(ann / "trajectories_val_equidistant.json"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "samples: 15" in res.output and "'rft': {'n': 4" in res.output
    assert "split=official" in res.output and "'val': {'n': 5" in res.output

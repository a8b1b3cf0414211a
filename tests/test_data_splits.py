"""Splits that cannot leak: hash-based SFT / RFT pools, ratio sets from the RFT pool only, the
held-out test file, the shipped recipes' SFT -> RFT check, and the CLI's counts."""

import json
import random
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from laviplan.config import ConfigError, load_config
from laviplan.data.roadwork import RoadworkDataConfig, RoadworkSample
from laviplan.data.splits import (
    laviplan_split,
    partition_ids,
    ratio_counts,
    split_counts,
    split_roadwork,
    split_unit,
)
from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset

ROOT = Path(__file__).resolve().parents[1]


def _sample(sid, hard):
    dx = 30.0 if hard else 0.0  # hard: std(x/W) = 0.15 > 0.04 for W=100
    return RoadworkSample(sid, Path("x.jpg"), 100, 100, np.array([[50.0, 99.0], [50.0 + dx, 10.0]]))


def _pool(n_easy, n_hard):
    return [_sample(f"s{i}", i >= n_easy) for i in range(n_easy + n_hard)]


def _ids(xs):
    return [x.id for x in xs]


def test_split_unit_is_sha256_of_the_id():
    import hashlib

    for sid in ("s0", "synth_s0_00001", "ü/ß", ""):
        expected = int.from_bytes(hashlib.sha256(sid.encode("utf-8")).digest()[:8], "big") / 2**64
        assert split_unit(sid) == expected and 0 <= split_unit(sid) < 1
    # a fixed value: the rule never changes silently (it would move rows between pools)
    assert split_unit("s0") == pytest.approx(0.9222552051863626, abs=1e-15)


def test_pools_ratio_and_order():
    pool = _pool(700, 300)
    parts = laviplan_split(pool)
    assert _ids(parts["sft"]) == [i for i in _ids(pool) if split_unit(i) < 0.8]
    assert sorted(_ids(parts["sft"]) + _ids(parts["rft_pool"])) == sorted(_ids(pool))  # a partition
    assert 740 <= len(parts["sft"]) <= 860
    counts = split_counts(parts)
    # 6:4 exactly, as large as the pool allows: every hard pool row (the short class) is used
    assert counts["rft"]["hard"] == counts["rft_pool"]["hard"]
    assert counts["rft"]["hard"] == round(counts["rft"]["n"] * 0.4)
    assert set(_ids(parts["rft"])) <= set(_ids(parts["rft_pool"]))
    # input order kept inside each part
    for part in parts.values():
        assert _ids(part) == sorted(_ids(part), key=lambda x: int(x[1:]))


def test_ratio_counts_are_exact_and_maximal():
    assert ratio_counts(205, 115, (6, 4)) == (173, 115)
    assert ratio_counts(205, 115, (10, 0)) == (205, 0) and ratio_counts(205, 115, (0, 10)) == (0, 115)
    assert ratio_counts(95, 5, (6, 4)) == (8, 5)  # short of hard: the set shrinks, the ratio holds
    assert ratio_counts(0, 5, (6, 4)) == (0, 0)
    with pytest.raises(ConfigError, match="rft_easy_hard"):
        ratio_counts(5, 5, (0, 0))


def test_seed_picks_rows_inside_the_pool_only():
    pool = _pool(200, 800)  # hard is the larger class at 1:1, so the seed chooses which hard rows
    a = laviplan_split(pool, rft_easy_hard=(1, 1), seed=0)
    b = laviplan_split(pool, rft_easy_hard=(1, 1), seed=0)
    c = laviplan_split(pool, rft_easy_hard=(1, 1), seed=1)
    assert _ids(a["rft"]) == _ids(b["rft"]) != _ids(c["rft"])
    assert _ids(a["sft"]) == _ids(c["sft"]) and _ids(a["rft_pool"]) == _ids(c["rft_pool"])
    counts = split_counts(a)["rft"]
    assert counts["easy"] == counts["hard"] == split_counts(a)["rft_pool"]["easy"]


def test_rft_spans_the_difficulty_range():
    pool = [RoadworkSample(f"h{i}", Path("x.jpg"), 100, 100, np.array([[50.0, 99.0], [60.0 + i / 20, 10.0]]))
            for i in range(1000)]
    pool += _pool(300, 0)
    rft = laviplan_split(pool, rft_easy_hard=(1, 1), seed=3)["rft"]
    stds = sorted(s.lateral_std for s in rft if s.is_hard())
    all_stds = sorted(s.lateral_std for s in laviplan_split(pool)["rft_pool"] if s.is_hard())
    assert stds[0] <= all_stds[10] and stds[-1] >= all_stds[-11]  # both ends covered


def test_bad_arguments():
    with pytest.raises(ConfigError, match="sft_fraction"):
        laviplan_split(_pool(5, 5), sft_fraction=1.0)
    with pytest.raises(ConfigError, match="rft_easy_hard"):
        laviplan_split(_pool(5, 5), rft_easy_hard=(0, 0))


# ----------------------------------------------------------------------------- properties

_ID = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-/", min_size=1, max_size=16)
_RATIO = st.tuples(st.integers(0, 10), st.integers(0, 10)).filter(lambda r: sum(r) > 0)


@settings(max_examples=60, deadline=None)
@given(
    ids=st.lists(_ID, min_size=2, max_size=120, unique=True),
    hard=st.randoms(use_true_random=False),
    seeds=st.lists(st.integers(0, 2**31), min_size=2, max_size=3),
    ratios=st.lists(_RATIO, min_size=2, max_size=3),
    frac=st.sampled_from([0.5, 0.8, 0.9]),
)
def test_property_sft_is_one_set_for_every_seed_and_ratio(ids, hard, seeds, ratios, frac):
    samples = [_sample(i, hard.random() < 0.4) for i in ids]
    runs = [laviplan_split(samples, frac, r, s) for s in seeds for r in ratios]
    sft = set(_ids(runs[0]["sft"]))
    pool = set(_ids(runs[0]["rft_pool"]))
    assert sft == {i for i in ids if split_unit(i) < frac} and not sft & pool and sft | pool == set(ids)
    for parts in runs:
        assert set(_ids(parts["sft"])) == sft  # identical for every seed and ratio
        assert set(_ids(parts["rft_pool"])) == pool
        assert set(_ids(parts["rft"])) <= pool  # RFT subset of the RFT pool ...
        assert not set(_ids(parts["rft"])) & sft  # ... so RFT and SFT never intersect


@settings(max_examples=60, deadline=None)
@given(
    ids=st.lists(_ID, min_size=4, max_size=120, unique=True),
    extra=st.lists(_ID, max_size=40, unique=True),
    order=st.randoms(use_true_random=False),
)
def test_property_membership_stable_when_samples_are_added_or_reordered(ids, extra, order):
    base = partition_ids(ids)
    grown = ids + [i for i in extra if i not in ids]
    order.shuffle(grown)
    more = partition_ids(grown)
    for part in ("sft", "rft_pool"):
        assert set(more[part]) & set(ids) == set(base[part])
    samples = [_sample(i, n % 3 == 0) for n, i in enumerate(ids)]
    shuffled = samples[:]
    order.shuffle(shuffled)
    a, b = laviplan_split(samples), laviplan_split(shuffled)
    assert set(_ids(a["sft"])) == set(_ids(b["sft"])) and set(_ids(a["rft_pool"])) == set(_ids(b["rft_pool"]))


@settings(max_examples=40, deadline=None)
@given(ids=st.lists(_ID, min_size=2, max_size=80, unique=True), test=st.lists(_ID, max_size=40, unique=True))
def test_property_test_never_meets_sft_or_rft(ids, test):
    from laviplan.data.splits import check_disjoint

    test = [i for i in test if i not in ids]
    check_disjoint(ids, test, "here")  # distinct files: accepted, and never hashed into a pool
    parts = laviplan_split([_sample(i, False) for i in ids])
    assert not set(test) & set(_ids(parts["sft"]) + _ids(parts["rft"]))
    if ids:
        with pytest.raises(ConfigError, match="1 id"):
            check_disjoint(ids, test + ids[:1], "here")


# ----------------------------------------------------------------------------- files and recipes


@pytest.fixture(scope="module")
def road(tmp_path_factory):
    out = tmp_path_factory.mktemp("road")
    generate_road_dataset(out, SynthRoadConfig(n=60, seed=0, val_fraction=0.25, width=160, height=96),
                          progress=False)
    return out


def _files(road):
    ann = road / "annotations"
    return ann / "trajectories_train_equidistant.json", ann / "trajectories_val_equidistant.json"


def test_generated_data_sft_is_identical_across_seeds_and_ratios(road):
    train, val = _files(road)
    runs = [split_roadwork(RoadworkDataConfig(annotations=train, val_annotations=val, seed=seed, rft_easy_hard=r))
            for seed in (0, 1, 2) for r in ((6, 4), (10, 0), (0, 10))]
    sft = set(_ids(runs[0]["sft"]))
    test = set(_ids(runs[0]["test"]))
    assert test == {r["id"] for r in json.loads(val.read_text())} and len(test) == 15
    for parts in runs:
        assert set(_ids(parts["sft"])) == sft
        assert not set(_ids(parts["rft"])) & sft and not test & sft and not test & set(_ids(parts["rft"]))
        assert set(_ids(parts["rft"])) <= set(_ids(parts["rft_pool"]))
    pooled = split_roadwork(RoadworkDataConfig(annotations=[train, val], protocol="pooled"))
    assert pooled["test"] == [] and len(pooled["sft"]) + len(pooled["rft_pool"]) == 60
    # the train file's rows sit in the same pool under both protocols (the rule looks at the id only)
    assert sft <= set(_ids(pooled["sft"]))
    with pytest.raises(ConfigError, match="val_annotations"):
        split_roadwork(RoadworkDataConfig(annotations=train))
    with pytest.raises(ConfigError, match="in both the training files and the held-out test file"):
        split_roadwork(RoadworkDataConfig(annotations=[train, val], val_annotations=val))
    # the pre-protocol key still loads: split=laviplan is the pooled protocol
    assert RoadworkDataConfig(annotations=train, split="laviplan").protocol == "pooled"
    assert RoadworkDataConfig(annotations=train, split="official").protocol == "official"


def _section(cls, config, road, *more):
    train, val = _files(road)
    return load_config(cls, config, [
        f"data.annotations={train}", f"data.val_annotations={val}", f"data.images_root={road}",
        "model.name_or_path=unused", *more,
    ]).data


def test_shipped_tiny_recipes_pass_the_overlap_check(road, tmp_path):
    """tiny_sft.yaml's rows -> train_ids.json; every tiny RFT recipe's prompts (any seed) avoid them."""
    from laviplan.train.provenance import check_prompt_overlap, train_ids_record, write_train_ids
    from laviplan.train.rft_config import RFTConfig
    from laviplan.train.rows import build_rows, row_ids
    from laviplan.train.sft_config import SFTRunConfig

    sft_data = _section(SFTRunConfig, ROOT / "configs/laviplan/tiny_sft.yaml", road)
    assert sft_data.split == "sft" and sft_data.protocol == "official"
    sft_ids = row_ids(build_rows(sft_data, 0))
    model = tmp_path / "sft_final"
    model.mkdir()
    write_train_ids(model, train_ids_record(sft_ids, stage="sft", data=sft_data))
    test_ids = {r["id"] for r in json.loads(_files(road)[1].read_text())}
    assert not test_ids & set(sft_ids)
    configs = sorted((ROOT / "configs/laviplan").glob("tiny_rft*.yaml"))
    assert len(configs) == 4
    for config in configs:
        for seed in (0, 1, 2):
            data = _section(RFTConfig, config, road, f"seed={seed}")
            ids = row_ids(build_rows(data, seed, with_completion=False))
            assert check_prompt_overlap(ids, str(model), allow=False)["overlap"] == 0, config.name
            assert not test_ids & set(ids)
    # the old tiny_sft (split: all) trained on every RFT prompt: refused, naming the count
    all_ids = row_ids(build_rows(_section(SFTRunConfig, ROOT / "configs/laviplan/tiny_sft.yaml", road,
                                          "data.split=all"), 0))
    write_train_ids(model, train_ids_record(all_ids, stage="sft", data=sft_data))
    rft_ids = row_ids(build_rows(_section(RFTConfig, configs[0], road), 0, with_completion=False))
    with pytest.raises(ConfigError, match=rf"data: {len(rft_ids)} of the {len(rft_ids)} prompt rows .*allow_overlap"):
        check_prompt_overlap(rft_ids, str(model), allow=False)
    assert check_prompt_overlap(rft_ids, str(model), allow=True)["overlap"] == len(rft_ids)


def test_roadwork_builder_protocols(road):
    from laviplan.train.rows import build_rows, row_ids
    from laviplan.train.sft_config import SFTRunConfig

    cfg = ROOT / "configs/laviplan/tiny_sft.yaml"
    train, val = _files(road)
    test_ids = {r["id"] for r in json.loads(val.read_text())}
    official_all = set(row_ids(build_rows(_section(SFTRunConfig, cfg, road, "data.split=all"), 0)))
    assert len(official_all) == 45 and not official_all & test_ids  # the val file never becomes a row
    pooled_all = set(row_ids(build_rows(_section(SFTRunConfig, cfg, road, "data.split=all",
                                                 "data.protocol=pooled"), 0)))
    assert pooled_all == official_all | test_ids  # the paper's protocol: nothing held out
    with pytest.raises(ConfigError, match="data.val_annotations: file not found"):
        build_rows(_section(SFTRunConfig, cfg, road, "data.val_annotations=/nope.json"), 0)
    with pytest.raises(ConfigError, match="in both the training files and the held-out test file"):
        build_rows(_section(SFTRunConfig, cfg, road, f"data.annotations=[{train}, {val}]"), 0)


def test_cli_roadwork_info_prints_pools_sets_and_test(road):
    from typer.testing import CliRunner

    from laviplan.cli import app

    train, val = _files(road)
    res = CliRunner().invoke(app, ["data", "roadwork-info", "--data", str(train), "--val", str(val)])
    assert res.exit_code == 0, res.output
    parts = split_roadwork(RoadworkDataConfig(annotations=train, val_annotations=val))
    assert "samples: 45" in res.output
    assert f"'sft': {{'n': {len(parts['sft'])}" in res.output and "'test': {'n': 15" in res.output
    assert f"'rft_pool': {{'n': {len(parts['rft_pool'])}" in res.output
    assert "protocol=official" in res.output and "protocol=pooled" in res.output and "NO held-out test" in res.output
    assert "'6:4'" in res.output and "'10:0'" in res.output and "'0:10'" in res.output


def test_shuffled_files_keep_every_membership(road, tmp_path):
    """Reordering (and cutting) the annotations file moves no sample between pools."""
    train, _ = _files(road)
    records = json.loads(train.read_text())
    random.Random(0).shuffle(records)
    shuffled = tmp_path / "annotations" / "shuffled.json"
    shuffled.parent.mkdir()
    shuffled.write_text(json.dumps(records[:30]))
    a = split_roadwork(RoadworkDataConfig(annotations=train, protocol="pooled"))
    b = split_roadwork(RoadworkDataConfig(annotations=shuffled, images_root=road, protocol="pooled"))
    assert set(_ids(b["sft"])) == set(_ids(a["sft"])) & {r["id"] for r in records[:30]}


def test_frames_of_one_drive_share_a_pool():
    """Real ROADWork names (<city>_<seq>_<video>_<frame>_<relframe>.jpg): every frame of a sequence
    is hashed by <city>_<seq>, so one drive never sits in both SFT and RFT; other names by id."""
    from laviplan.data.splits import drive_key

    def frame(city, seq, video, f):
        name = f"{city}_{seq:04d}_{video}_{f:06d}_{f % 150:03d}.jpg"
        return RoadworkSample(f"{city}/{seq}/{video}/{f}", Path("images") / name, 100, 100,
                              np.array([[50.0, 99.0], [50.0 + (f % 3) * 15.0, 10.0]]))

    samples = [frame(city, seq, video, f) for city in ("pittsburgh", "new_york") for seq in range(40)
               for video in (1, 2) for f in range(0, 50, 5)]
    assert drive_key(samples[0]) == "pittsburgh_0000" and drive_key(samples[-1]) == "new_york_0039"
    parts = laviplan_split(samples)
    pool = {s.id: "sft" for s in parts["sft"]} | {s.id: "rft" for s in parts["rft_pool"]}
    by_drive: dict[str, set[str]] = {}
    for s in samples:
        by_drive.setdefault(drive_key(s), set()).add(pool[s.id])
    assert len(by_drive) == 80 and all(len(v) == 1 for v in by_drive.values())
    assert 0.6 < len(parts["sft"]) / len(samples) < 0.95
    # hashed one by one (the old rule), the same frames would land in both pools for most drives
    split_by_id = {s.id: split_unit(s.id) < 0.8 for s in samples}
    mixed = sum(len({split_by_id[s.id] for s in samples if drive_key(s) == d}) == 2 for d in by_drive)
    assert mixed > 40
    # a name without the pattern is hashed by its id
    assert drive_key(_sample("a7", False)) == "a7"

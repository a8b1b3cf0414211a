"""CODA-LM loader: the official layout written by hand, bad files, the synthetic OOD folder."""

import json

import pytest
from PIL import Image

from laviplan.data.codalm import load_codalm
from laviplan.data.roadwork import RoadworkDataError
from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset

RECORD = {
    "general_perception": {
        "vehicles": [
            {"description": "A white truck parked ahead.", "explanation": "It blocks the lane."}
        ],
        "traffic cones": [],
        "description and explanation": "A truck blocks the lane.",
    },
    "region_perception": {
        "1": {
            "description and explanation": "A truck.",
            "box": [1, 2, 30, 20],
            "category_name": "truck",
        }
    },
    "driving_suggestion": "Slow down and pass on the left.",
}


@pytest.fixture
def coda(tmp_path):
    (tmp_path / "test" / "images").mkdir(parents=True)
    Image.new("RGB", (40, 30)).save(tmp_path / "test" / "images" / "0001.jpg")
    ann = tmp_path / "CODA-LM" / "Mini"
    ann.mkdir(parents=True)
    (ann / "test_0001.json").write_text(json.dumps(RECORD))
    return tmp_path, ann


def test_reads_the_official_layout(coda):
    root, _ = coda
    (s,) = load_codalm(root, "Mini")
    assert s.id == "test_0001" and s.image_path == (root / "test" / "images" / "0001.jpg").resolve()
    assert s.general_perception["vehicles"][0]["explanation"] == "It blocks the lane."
    assert s.summary == "A truck blocks the lane."
    assert s.region_perception["1"]["box"] == [1, 2, 30, 20]
    assert s.driving_suggestion == "Slow down and pass on the left."


def test_bad_files_are_named_or_skipped(coda):
    root, ann = coda
    (ann / "test_0002.json").write_text(json.dumps(RECORD))  # no image 0002.jpg
    (ann / "test_0003.json").write_text(json.dumps(RECORD)[:30])  # truncated
    bad = dict(RECORD, region_perception={"1": {"box": "oops"}})
    Image.new("RGB", (4, 4)).save(root / "test" / "images" / "0004.jpg")
    (ann / "test_0004.json").write_text(json.dumps(bad))
    with pytest.raises(RoadworkDataError) as err:
        load_codalm(root, "Mini")
    msg = str(err.value)
    assert "3 bad" in msg and "test_0002.json: image not found" in msg
    assert "test_0003.json: invalid JSON" in msg and "test_0004.json: region 1" in msg
    assert [s.id for s in load_codalm(root, "Mini", on_bad_record="skip")] == ["test_0001"]
    with pytest.raises(RoadworkDataError, match="split must be one of"):
        load_codalm(root, "mini")


def test_synthetic_ood_folder_loads(tmp_path):
    generate_road_dataset(tmp_path, SynthRoadConfig(n=2, coda_n=4, seed=5), progress=False)
    samples = load_codalm(tmp_path / "coda_lm", "Mini")
    assert len(samples) == 4
    for s in samples:
        assert s.image_path.is_file() and s.driving_suggestion and s.summary
        assert set(s.general_perception) >= {"vehicles", "traffic cones", "barriers"}

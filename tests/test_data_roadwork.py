"""ROADWork loader: the official format written by hand, messy records, resampling, security."""

import json

import numpy as np
import pytest
from PIL import Image

from laviplan.config import ConfigError
from laviplan.data.roadwork import (
    RoadworkDataConfig,
    RoadworkDataError,
    load_roadwork,
    load_roadwork_config,
    resample_polyline,
)


def _image(path, size=(64, 48)):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, (90, 90, 90)).save(path)


@pytest.fixture
def pathways(tmp_path):
    """A hand-written official-format folder: pathways/{images,annotations}."""
    root = tmp_path / "pathways"
    _image(root / "images" / "pit_0001_a_10_0.jpg", (64, 48))
    _image(root / "images" / "pit_0002_a_20_0.jpg", (100, 50))
    records = [
        {  # far-to-near in the file, 3 points
            "id": "a",
            "image": "images/pit_0001_a_10_0.jpg",
            "description": "Cones on the right; keep left.",
            "objects": [{"category_id": "Cone", "bbox": [1, 2, 3, 4], "score": 0.9}],
            "trajectory": [{"x": 30.0, "y": 20.0}, {"x": 32.0, "y": 30.0}, {"x": 32.0, "y": 47.0}],
        },
        {  # near-to-far already, "No Description"
            "id": 7,
            "image": "images/pit_0002_a_20_0.jpg",
            "description": "No Description",
            "objects": [],
            "trajectory": [{"x": 50, "y": 49}, {"x": 50, "y": 9}],
        },
    ]
    ann = root / "annotations" / "trajectories_train_equidistant.json"
    ann.parent.mkdir(parents=True)
    ann.write_text(json.dumps(records))
    return root, ann, records


def _write(ann, records):
    ann.write_text(json.dumps(records))
    return ann


def test_official_format_fixture(pathways):
    root, ann, _ = pathways
    samples = load_roadwork(ann, num_points=5)
    assert [s.id for s in samples] == ["a", "7"]
    a, b = samples
    assert (a.width, a.height) == (64, 48) and (b.width, b.height) == (100, 50)  # from the files
    assert a.image_path == (root / "images" / "pit_0001_a_10_0.jpg").resolve()
    assert a.trajectory.shape == (5, 2)
    # Near-to-far: the first point is the lowest in the image (largest y).
    np.testing.assert_allclose(a.trajectory[0], [32.0, 47.0])
    np.testing.assert_allclose(a.trajectory[-1], [30.0, 20.0])
    assert a.description == "Cones on the right; keep left."
    assert a.objects[0]["category_id"] == "Cone"
    assert b.description is None
    np.testing.assert_allclose(b.trajectory[:, 1], [49, 39, 29, 19, 9])
    assert a.scene is None


def test_images_root_override_and_basename_fallback(pathways, tmp_path):
    root, ann, _ = pathways
    samples = load_roadwork(ann, images_root=root / "images")  # images/<name> -> <name>
    assert samples[0].image_path == (root / "images" / "pit_0001_a_10_0.jpg").resolve()


def test_resampling_keeps_endpoints_and_equal_spacing():
    poly = np.array([[0.0, 100.0], [0.0, 60.0], [30.0, 20.0], [30.0, 20.0], [30.0, 0.0]])
    out = resample_polyline(poly, 20)
    np.testing.assert_allclose(out[0], poly[0])
    np.testing.assert_allclose(out[-1], poly[-1])
    steps = np.sqrt((np.diff(out, axis=0) ** 2).sum(1))
    # Total length 40 + 50 + 20 = 110, 19 equal steps (chords shrink only across the corners).
    total = 110.0
    assert np.all(steps <= total / 19 + 1e-9)
    on_straight = steps[np.abs(steps - total / 19) < 1e-9]
    assert len(on_straight) >= 16
    # A zero-length path repeats its point; too few points is an error.
    np.testing.assert_allclose(resample_polyline([[1, 2], [1, 2]], 3), [[1, 2]] * 3)
    with pytest.raises(ValueError):
        resample_polyline([[1, 2]], 3)


@pytest.mark.parametrize(
    "bad, message",
    [
        (
            {"id": "m", "image": "images/missing.jpg", "trajectory": [[1, 2], [3, 4]]},
            "image not found",
        ),
        (
            {"id": "one", "image": "images/pit_0001_a_10_0.jpg", "trajectory": [{"x": 1, "y": 2}]},
            "at least 2",
        ),
        (
            {
                "id": "nan",
                "image": "images/pit_0001_a_10_0.jpg",
                "trajectory": [[1, 2], [float("nan"), 4]],
            },
            "NaN",
        ),
        (
            {
                "id": "str",
                "image": "images/pit_0001_a_10_0.jpg",
                "trajectory": [{"x": "1", "y": 2}, {"x": 3, "y": 4}],
            },
            "non-number",
        ),
        ({"id": "notraj", "image": "images/pit_0001_a_10_0.jpg"}, "no 'trajectory'"),
        (
            {"id": "corrupt", "image": "images/corrupt.jpg", "trajectory": [[1, 2], [3, 4]]},
            "unreadable image",
        ),
    ],
)
def test_bad_records_fail_with_their_id_or_skip(pathways, bad, message):
    root, ann, records = pathways
    (root / "images" / "corrupt.jpg").write_bytes(b"not a jpeg at all")
    _write(ann, records + [bad])
    with pytest.raises(RoadworkDataError) as err:
        load_roadwork(ann)
    assert f"{bad['id']}: " in str(err.value) and message in str(err.value)
    assert isinstance(err.value, ConfigError)
    assert [s.id for s in load_roadwork(ann, on_bad_record="skip")] == ["a", "7"]


def test_all_offenders_are_listed(pathways):
    root, ann, records = pathways
    bad = [
        {"id": f"b{i}", "image": "images/nope.jpg", "trajectory": [[0, 0], [1, 1]]}
        for i in range(3)
    ]
    _write(ann, records + bad)
    with pytest.raises(RoadworkDataError, match="3 bad record") as err:
        load_roadwork(ann)
    for i in range(3):
        assert f"b{i}:" in str(err.value)


@pytest.mark.parametrize("image", ["../../etc/passwd", "/etc/passwd", "images/../../outside.jpg"])
def test_image_path_escaping_the_root_is_refused(pathways, tmp_path, image):
    root, ann, records = pathways
    _image(tmp_path / "outside.jpg")
    _write(ann, records + [{"id": "evil", "image": image, "trajectory": [[0, 0], [1, 1]]}])
    for mode in ("fail", "skip"):  # never skipped silently
        with pytest.raises(RoadworkDataError, match="record evil: .*(escapes|absolute)"):
            load_roadwork(ann, on_bad_record=mode)


def test_symlink_out_of_the_root_is_refused(pathways, tmp_path):
    root, ann, records = pathways
    _image(tmp_path / "secret.jpg")
    (root / "images" / "link.jpg").symlink_to(tmp_path / "secret.jpg")
    _write(
        ann, records + [{"id": "ln", "image": "images/link.jpg", "trajectory": [[0, 0], [1, 1]]}]
    )
    with pytest.raises(RoadworkDataError, match="record ln: .*escapes"):
        load_roadwork(ann)


def test_truncated_json_and_wrong_top_level(pathways):
    root, ann, records = pathways
    ann.write_text(json.dumps(records)[:-40])
    with pytest.raises(RoadworkDataError, match=r"invalid JSON at line 1, column \d+.*truncated"):
        load_roadwork(ann)
    ann.write_text(json.dumps({"records": records}))
    with pytest.raises(RoadworkDataError, match="expected a JSON list"):
        load_roadwork(ann)
    with pytest.raises(RoadworkDataError, match="not found"):
        load_roadwork(root / "nope.json")


def test_duplicate_ids_across_pooled_files(pathways):
    root, ann, records = pathways
    other = _write(ann.with_name("trajectories_val_equidistant.json"), records[:1])
    with pytest.raises(RoadworkDataError, match="record a: duplicate id"):
        load_roadwork([ann, other])


def test_scene_annotations_join_by_image_name(pathways):
    root, ann, _ = pathways
    scene = root.parent / "scene" / "annotations" / "instances_train_gps_split.json"
    scene.parent.mkdir(parents=True)
    scene.write_text(
        json.dumps(
            {
                "images": [
                    {
                        "id": 1,
                        "file_name": "pit_0001_a_10_0.jpg",
                        "scene_description": "A work zone.",
                        "scene_level_tags": {"weather": "clear", "daytime": "day"},
                    }
                ],
                "annotations": [],
                "categories": [],
            }
        )
    )
    a, b = load_roadwork(ann, scene_annotations=scene)
    assert a.scene == {
        "scene_description": "A work zone.",
        "scene_level_tags": {"weather": "clear", "daytime": "day"},
    }
    assert b.scene is None


def test_config_is_strict_and_loads(pathways):
    root, ann, _ = pathways
    cfg = RoadworkDataConfig(annotations=ann, num_points=4)
    assert cfg.hard_threshold == 0.04 and cfg.protocol == "official"
    assert all(s.trajectory.shape == (4, 2) for s in load_roadwork_config(cfg))
    with pytest.raises(Exception, match="extra"):
        RoadworkDataConfig(annotations=ann, num_point=4)

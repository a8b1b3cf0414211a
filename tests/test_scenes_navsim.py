"""The optional NAVSIM adapter: pure helpers always; the devkit path only when navsim is installed."""

import os

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.data import navsim as nv


def test_to_local_roundtrip():
    origin = (100.0, -20.0, 0.7)
    pts = np.array([[105.0, -18.0, 1.0], [90.0, -25.0, -2.5]])
    local = nv.to_local(pts, origin)
    c, s = np.cos(origin[2]), np.sin(origin[2])
    back = np.stack([origin[0] + c * local[:, 0] - s * local[:, 1], origin[1] + s * local[:, 0] + c * local[:, 1]], 1)
    assert np.allclose(back, pts[:, :2])
    assert np.allclose(nv.wrap_angle(local[:, 2] + origin[2] - pts[:, 2]), 0)


def test_polygon_pose_of_a_box():
    x, y, h, length, width = nv.polygon_pose([[0, 0], [4, 0], [4, 2], [0, 2]])
    assert (x, y, length, width) == pytest.approx((2, 1, 4, 2))
    assert np.sin(h) == pytest.approx(0, abs=1e-9)


@pytest.mark.skipif(nv.navsim_available(), reason="navsim is installed")
def test_clear_error_without_the_devkit(tmp_path):
    with pytest.raises(ImportError, match="navsim devkit"):
        nv.convert_cache_dir(tmp_path, tmp_path / "x.jsonl")
    res = CliRunner().invoke(app, ["data", "convert-navsim", "--metric-cache", str(tmp_path), "--out", str(tmp_path / "x.jsonl")])
    assert res.exit_code == 2 and "navsim devkit" in res.output


@pytest.mark.skipif(not os.environ.get("LAVIPLAN_NAVSIM_CACHE"), reason="set LAVIPLAN_NAVSIM_CACHE to a metric cache")
def test_convert_real_metric_cache(tmp_path):
    pytest.importorskip("navsim")
    from laviplan.data.scenes import read_scenes
    from laviplan.metrics.pdms import score_scene

    path = nv.convert_cache_dir(os.environ["LAVIPLAN_NAVSIM_CACHE"], tmp_path / "navsim.jsonl")
    scenes = read_scenes(path)
    assert scenes
    r = score_scene(scenes[0], scenes[0].reference_array[None])
    assert r["pdms"].shape == (1,)

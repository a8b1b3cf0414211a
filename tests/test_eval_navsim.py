"""``laviplan eval navsim`` and ``laviplan viz scenes``."""

import json

import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.config import ConfigError
from laviplan.data.scenes import example_scene_dict, write_scenes
from laviplan.eval.navsim import evaluate_navsim


@pytest.fixture()
def scenes_file(tmp_path):
    a, b = example_scene_dict(), example_scene_dict()
    b["token"] = "second"
    write_scenes(tmp_path / "scenes.jsonl", [a, b])
    return tmp_path / "scenes.jsonl"


def write_preds(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def test_planners_and_outputs(scenes_file, tmp_path):
    m = evaluate_navsim(scenes_file, planner="expert", output=tmp_path / "out")
    assert m["count"] == 2 and m["pdms"] == 1.0
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(saved) >= {"nc", "dac", "ttc", "ep", "c", "pdms", "count"}
    rows = [json.loads(x) for x in (tmp_path / "out" / "scenes.jsonl").read_text().splitlines()]
    assert [r["token"] for r in rows] == ["example", "second"]
    stop = evaluate_navsim(scenes_file, planner="stop")
    assert stop["ep"] < 0.5 and stop["pdms"] < 1.0  # braking from 5 m/s vs the expert's 20 m


def test_prediction_errors_name_the_token(scenes_file, tmp_path):
    ok = {"token": "example", "trajectory": example_scene_dict()["expert"]}
    with pytest.raises(ConfigError, match="no prediction for token 'second'"):
        evaluate_navsim(scenes_file, write_preds(tmp_path / "p1.jsonl", [ok]))
    extra = {"token": "nope", "trajectory": ok["trajectory"]}
    second = dict(ok, token="second")
    with pytest.raises(ConfigError, match="unknown token 'nope'"):
        evaluate_navsim(scenes_file, write_preds(tmp_path / "p2.jsonl", [ok, second, extra]))
    short = {"token": "second", "trajectory": ok["trajectory"][:7]}
    with pytest.raises(ConfigError, match=r"token 'second'.*shape \(7, 3\)"):
        evaluate_navsim(scenes_file, write_preds(tmp_path / "p3.jsonl", [ok, short]))


def test_cli_table_and_exit_code(scenes_file, tmp_path):
    preds = write_preds(tmp_path / "p.jsonl", [
        {"token": t, "trajectory": example_scene_dict()["expert"]} for t in ("example", "second")])
    runner = CliRunner()
    res = runner.invoke(app, ["eval", "navsim", "--scenes", str(scenes_file), "--predictions", str(preds),
                              "--output", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "| Method" in res.output and "PDMS" in res.output and "100.0" in res.output
    res = runner.invoke(app, ["eval", "navsim", "--scenes", str(scenes_file), "--planner", "teleport"])
    assert res.exit_code == 2 and "teleport" in res.output
    res = runner.invoke(app, ["viz", "scenes", "--scenes", str(scenes_file), "--out", str(tmp_path / "v"),
                              "--predictions", str(preds), "--size", "128"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "v" / "second.png").stat().st_size > 1000


def test_non_finite_prediction_exits_2_naming_the_token(scenes_file, tmp_path):
    ok = {"token": "example", "trajectory": example_scene_dict()["expert"]}
    bad = {"token": "second", "trajectory": [[float("nan"), 0.0, 0.0]] + ok["trajectory"][1:]}
    preds = write_preds(tmp_path / "nan.jsonl", [ok, bad])  # json writes NaN, which json reads back
    res = CliRunner().invoke(app, ["eval", "navsim", "--scenes", str(scenes_file), "--predictions", str(preds)])
    assert res.exit_code == 2 and "token 'second'" in res.output and "finite" in res.output


def run_file(tmp_path, gaps_us=(0, 500_000, 1_100_000)):
    """Three frames of one drive: b follows a 0.5 s after it, c follows b 0.6 s after (too far
    apart for EC)."""
    frames = []
    for name, ts, prev in zip("abc", gaps_us, (None, "a", "b")):
        d = example_scene_dict() | {"token": name, "log_name": "log0", "timestamp_us": ts, "prev_token": prev}
        frames.append(d)
    write_scenes(tmp_path / "run.jsonl", frames)
    return tmp_path / "run.jsonl"


def test_epdms_pairs_consecutive_frames_for_extended_comfort(tmp_path):
    path = run_file(tmp_path)
    m = evaluate_navsim(path, planner="expert", metric="epdms", output=tmp_path / "o")
    assert m["count"] == 3 and m["ec_count"] == 1 and m["ec"] == 1.0 and m["epdms"] == 1.0
    rows = [json.loads(x) for x in (tmp_path / "o" / "scenes.jsonl").read_text().splitlines()]
    assert [r["ec"] for r in rows] == [None, 1.0, None]
    # b brakes to a stop while a kept 5 m/s: their plans disagree (EC 0); b's EPDMS takes EC in.
    preds = write_preds(tmp_path / "p.jsonl", [
        {"token": "a", "trajectory": example_scene_dict()["expert"]},
        {"token": "b", "trajectory": [[0.0, 0.0, 0.0]] * 8},
        {"token": "c", "trajectory": example_scene_dict()["expert"]}])
    evaluate_navsim(path, preds, metric="epdms", output=tmp_path / "o2")
    b = [json.loads(x) for x in (tmp_path / "o2" / "scenes.jsonl").read_text().splitlines()][1]
    weighted = 5 * b["ep"] + 5 * b["ttc"] + 2 * b["lk"] + 2 * b["hc"] + 2 * b["ec"]
    assert b["ec"] == 0.0 and b["epdms"] == pytest.approx(b["nc"] * b["dac"] * b["ddc"] * b["tlc"] * weighted / 16)


def test_epdms_cli_table_and_bad_pairs(tmp_path):
    path = run_file(tmp_path)
    res = CliRunner().invoke(app, ["eval", "navsim", "--scenes", str(path), "--planner", "stop", "--metric", "epdms"])
    assert res.exit_code == 0, res.output
    assert "EPDMS" in res.output and "  DDC |" in res.output and "EC over the 1 with a previous frame" in res.output
    bad = run_file(tmp_path, gaps_us=(0, 0, 500_000))
    res = CliRunner().invoke(app, ["eval", "navsim", "--scenes", str(bad), "--planner", "stop", "--metric", "epdms"])
    assert res.exit_code == 2 and "scene 'b'" in res.output and "not after" in res.output
    res = CliRunner().invoke(app, ["eval", "navsim", "--scenes", str(path), "--planner", "stop", "--metric", "cdms"])
    assert res.exit_code == 2 and "unknown metric 'cdms'" in res.output

"""Charts: every plot kind rendered from small hand-made inputs, with its axes read off the figure."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.viz.plots import (
    bars_figure,
    confusion_figure,
    curves_figure,
    default_panels,
    forest_figure,
    plot_runs,
    read_run,
    rolling_mean,
    save_figure,
    write_run_curves,
)

PNG = b"\x89PNG\r\n\x1a\n"


def _write_run(folder: Path, rows: list[dict], name: str = "demo_rft") -> Path:
    folder.mkdir(parents=True)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"step": 99, "train/lo')
    (folder / "config.yaml").write_text(f"name: {name}\nseed: 0\n")
    return folder


def _grpo_rows(n: int = 30, offset: float = 0.0) -> list[dict]:
    rows = []
    for s in range(1, n + 1):
        rows.append({"step": s, "train/loss": 0.1 / s, "train/reward": offset + 0.01 * s,
                     "train/rewards/planning_reward/mean": -3 + 0.05 * s, "train/reward_group_std": 0.5,
                     "train/kl": 0.001 * s, "train/learning_rate": 1e-4, "train/reward_check/x/constant": 0.0,
                     "train/total_flos": 1.0, "epoch": 1.0})
        if s % 10 == 0:
            rows[-1].update({"eval/reward": 0.2 * s, "eval/reward/ci95": [0.2 * s - 0.1, 0.2 * s + 0.3]})
    return rows


def test_rolling_mean_by_hand():
    assert rolling_mean([0.0, 3.0, 6.0, 9.0], 3).tolist() == [1.5, 3.0, 6.0, 7.5]
    assert rolling_mean([1.0, float("nan"), 3.0], 3).tolist() == [1.0, 2.0, 3.0]
    assert rolling_mean([2.0, 4.0], 1).tolist() == [2.0, 4.0]


def test_default_panels_pick_quantities_in_order_and_skip_bookkeeping():
    panels = default_panels(_grpo_rows(10))
    titles = [p.title for p in panels]
    assert titles == ["reward (total)", "reward: planning_reward", "reward std within groups",
                      "KL to the reference", "loss", "learning rate"]
    reward = panels[0]
    assert reward.keys == ["train/reward", "eval/reward"] and reward.unit == "reward"
    assert panels[3].unit == "nats"
    assert not any("reward_check" in k or "flos" in k for p in panels for k in p.keys)


def test_curves_figure_axes_units_smoothing_and_eval_intervals(tmp_path):
    run = _write_run(tmp_path / "a", _grpo_rows())
    label, rows = read_run(run)
    assert label == "a (demo_rft)" and len(rows) == 30  # the line cut by a kill is skipped
    fig = curves_figure([(label, rows)], title="GRPO run a")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes][:4] == ["reward (total)", "reward: planning_reward",
                                                  "reward std within groups", "KL to the reference"]
    assert [ax.get_ylabel() for ax in axes] == ["reward", "reward", "reward", "nats", "loss", "lr"]
    bottom = {ax.get_subplotspec().colspan.start: ax for ax in axes}  # the last visible per column
    assert all(ax.get_xlabel() == "optimiser step" for ax in bottom.values())
    assert fig.get_suptitle() == "GRPO run a"
    reward_ax = axes[0]
    lines = reward_ax.get_lines()
    raw = [ln for ln in lines if ln.get_alpha() == 0.25]
    smooth = [ln for ln in lines if ln.get_label() == "train/reward (mean of 3)"]  # a tenth of 30 steps
    assert len(raw) == 1 and np.allclose(raw[0].get_ydata(), [0.01 * s for s in range(1, 31)])
    assert len(smooth) == 1 and np.isclose(smooth[0].get_ydata()[0], 0.015)  # (0.01 + 0.02) / 2 at the edge
    # eval points with their interval as error bars: bar from 1.9 to 2.3 at step 10
    containers = reward_ax.containers
    assert len(containers) == 1
    seg = containers[0].lines[2][0].get_segments()[0]
    assert np.allclose(seg, [[10, 1.9], [10, 2.3]])
    out = save_figure(fig, tmp_path / "c.png", pdf=True)
    assert out[0].read_bytes()[:8] == PNG and out[1].read_bytes()[:5] == b"%PDF-"


def test_window_smooths_and_runs_overlay(tmp_path):
    a = _write_run(tmp_path / "x" / "rft", _grpo_rows(40))
    b = _write_run(tmp_path / "y" / "rft", _grpo_rows(40, offset=1.0))
    paths = plot_runs([a, b], tmp_path / "both.png", keys=["train/reward", "train/kl"], window=5)
    assert paths == [tmp_path / "both.png"] and paths[0].read_bytes()[:8] == PNG
    fig = curves_figure([read_run(a), read_run(b)], window=5)
    ax = fig.axes[0]
    means = [ln for ln in ax.get_lines() if "(mean of 5)" in ln.get_label()]
    assert len(means) == 2
    # centred window of 5 over 0.01 * s: interior points equal the raw value (linear series)
    assert np.allclose(means[0].get_ydata()[2:-2], [0.01 * s for s in range(3, 39)])
    assert means[0].get_color() != means[1].get_color()


def test_write_run_curves_never_fails_a_run(tmp_path, caplog):
    run = _write_run(tmp_path / "r", _grpo_rows(5))
    assert write_run_curves(run) == run / "curves.png" and (run / "curves.png").read_bytes()[:8] == PNG
    empty = tmp_path / "empty"
    empty.mkdir()
    assert write_run_curves(empty) is None
    assert "no metrics.jsonl" in caplog.text


def test_confusion_counts_shares_and_labels():
    m = np.zeros((3, 4), dtype=int)
    m[0, 0], m[0, 1], m[2, 2], m[2, 3] = 3, 1, 2, 2  # class 1 is predicted once, never seen
    fig = confusion_figure(m, ["a", "b", "c"], ["a", "b", "c", "none"], "confusion")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "predicted primitive" and ax.get_ylabel() == "expert primitive"
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b", "c"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b", "c", "none"]
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == ["1\n25%", "2\n50%", "2\n50%", "3\n75%"]
    assert np.allclose(ax.images[0].get_array(), [[0.75, 0.25, 0, 0], [0, 0, 0, 0], [0, 0, 0.5, 0.5]])


def test_confusion_leaves_out_classes_never_seen_nor_predicted():
    m = np.zeros((4, 5), dtype=int)
    m[0, 0], m[3, 4] = 2, 1
    fig = confusion_figure(m, list("abcd"), list("abcd") + ["none"], "c")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "d"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "d", "none"]
    assert "2 classes neither seen nor predicted left out" in ax.get_title()
    with pytest.raises(ValueError, match="does not match"):
        confusion_figure(m, list("abc"), list("abcd"), "c")


def test_forest_rows_zero_better_side_and_verdicts():
    claims = {
        "x.holds": {"better": "lower", "diff": -0.5, "ci95": [-0.9, -0.1], "holds": True,
                    "per_seed": {0: {"diff": -0.4, "ci95": [-1.0, 0.2]}, 1: {"diff": -0.6}}},
        "x.straddles": {"better": "higher", "diff": 0.1, "ci95": [-0.2, 0.4], "holds": False,
                        "holds_reason": "headline interval contains 0", "per_seed": {0: {"diff": 0.1}}},
        "x.gated": {"better": "higher", "diff": None, "ci95": None, "holds": False,
                    "all_seeds": {"diff": 0.3, "ci95": [0.1, 0.5], "per_seed": {}}},
    }
    fig = forest_figure(claims, {"x.holds": "first claim"}, title="x", unit="diff in %")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["first claim", "x.straddles", "x.gated"]
    assert ax.get_xlabel() == "diff in %; green side = better"
    texts = [t.get_text() for t in ax.texts]
    assert texts[0].startswith("holds\n-0.5 [-0.9, -0.1]")
    assert texts[1].startswith("does not hold: headline interval contains 0")
    assert "every seed shown" in texts[2]
    zero = [ln for ln in ax.get_lines() if list(ln.get_xdata()) == [0.0, 0.0]]
    assert len(zero) == 1 and zero[0].get_linestyle() == "--"
    shaded = ax.collections  # one better-side band per row: left of 0 for "lower", right for "higher"
    assert len(shaded) == 3
    lo, hi = ax.get_xlim()
    xs0 = shaded[0].get_paths()[0].vertices[:, 0]
    xs1 = shaded[1].get_paths()[0].vertices[:, 0]
    assert np.isclose(xs0.min(), lo) and np.isclose(xs0.max(), 0.0)
    assert np.isclose(xs1.min(), 0.0) and np.isclose(xs1.max(), hi)
    seed_marks = [ln for ln in ax.get_lines() if ln.get_marker() == "D"]
    assert sorted(float(ln.get_xdata()[0]) for ln in seed_marks) == [-0.6, -0.4, 0.1]


def test_bars_figure_values_and_labels():
    fig = bars_figure({"m": {"NC": 90.0, "PDMS": 80.0}, "b": {"NC": 70.0, "PDMS": None}}, "t", "score (%)")
    ax = fig.axes[0]
    assert ax.get_ylabel() == "score (%)" and [t.get_text() for t in ax.get_xticklabels()] == ["NC", "PDMS"]
    assert sorted(t.get_text() for t in ax.texts) == ["70", "80", "90"]


def test_viz_curves_cli(tmp_path):
    run = _write_run(tmp_path / "r", _grpo_rows(12))
    res = CliRunner().invoke(app, ["viz", "curves", str(run), "--pdf"])
    assert res.exit_code == 0, res.output
    assert (run / "curves.png").read_bytes()[:8] == PNG and (run / "curves.pdf").is_file()
    res = CliRunner().invoke(app, ["viz", "curves", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "no metrics.jsonl" in res.output
    res = CliRunner().invoke(app, ["viz", "curves", str(run), "--keys", "train/nothing"])
    assert res.exit_code == 0  # an unknown key draws an empty, labelled panel


#: The modules that draw *images* with OpenCV: synthetic camera frames, BEV rasters, overlays on
#: them. Anything else that draws with OpenCV or PIL would be a hand-made chart.
IMAGE_RENDERERS = {"data/synth/road/draw.py", "data/raster.py", "models/diffusion_inputs.py", "viz/roadwork.py",
                   "viz/scenes.py", "pipeline/planner.py"}


def test_no_chart_is_drawn_with_opencv_or_pil():
    """Charts live in laviplan.viz.plots (matplotlib); OpenCV draws only on images."""
    src = Path(__file__).resolve().parents[1] / "src" / "laviplan"
    drawing = re.compile(r"ImageDraw|cv2\.(line|rectangle|putText|polylines|circle|fillPoly)\(")
    found = {str(p.relative_to(src)) for p in src.rglob("*.py") if drawing.search(p.read_text())}
    assert found <= IMAGE_RENDERERS, sorted(found - IMAGE_RENDERERS)
    assert "ImageDraw" not in "".join((src / m).read_text() for m in IMAGE_RENDERERS)

"""scripts/sweep_rft_dev.py's selection rule and intervals on hand-made per-seed dev scores."""

import json
from pathlib import Path

import pytest

HARD = ["h0", "h1", "h2", "h3"]
EASY = ["e0", "e1"]


def _write(folder: Path, run: str, hard: list[float], easy: list[float], unparsed: tuple[str, ...] = ()) -> None:
    """dev_<run>.json: ADE % of the hard and easy scenes; an unparsed scene has no ade_pct and the given
    value as its penalised one (the straight path's, in a real run)."""
    scenes = []
    for i, x in zip(HARD + EASY, hard + easy):
        ok = i not in unparsed
        scenes.append({"id": i, "subset": "hard" if i in HARD else "easy", "parsed": ok,
                       "ade_pct": x if ok else None, "fde_pct": 2 * x if ok else None,
                       "ade_pct_penalised": x, "fde_pct_penalised": 2 * x})
    rec = {"run": run, "overrides": {}, "ids": HARD + EASY, "scenes": scenes, "pct_cap": 100.0,
           "parse_rate": round(sum(s["parsed"] for s in scenes) / len(scenes), 4), "cpu_seconds": 1.0,
           "budget": {"rft_steps": 40, "rft_prompts_per_step": 2, "num_generations": 4}}
    if run != "sft" and not run.endswith("_control"):
        rec.update(frac_reward_zero_std=0.25, reward_rise=0.1)
    if run.endswith("_control"):
        rec["arms"] = {"equal": True}
    (folder / f"dev_{run}.json").write_text(json.dumps(rec))


def test_a_variant_wins_only_if_its_seed_level_interval_against_current_lies_below_0(tmp_path, load_script):
    """3 seeds x 6 dev scenes (4 hard, 2 easy), ADE %, lower is better, each scene capped at 100.

    current: hard 30 / 40 / 50 / 60, easy 20 / 120 (capped to 100) in every seed: Hard 45, all
    300 / 6 = 50. SFT: hard 5 above current. `up`: hard 10 / 12 / 8 below current in seeds 0-2, easy
    20 / 110 (capped: 100, no difference). Its Hard table of differences is -10 / -12 / -8 in every
    scene of a seed: seed means -10, -12, -8, grand mean -10; MS_seed = 4 x (0 + 4 + 4) / 2 = 16, no
    scene or residual part, Var = 16 / 12, se = 1.1547; Satterthwaite's df = (12 x 4/3)^2 / (16^2 / 2)
    = 2 (= k - 1), t = 4.3027: [-10 - 4.9683, -10 + 4.9683] = [-14.9683, -5.0317], below 0: it wins.
    On all scenes its mean difference is 4 x -10 / 6 = -6.6667 (uncapped it would be -8.3333).
    `noisy`: hard -10 / +2 / -4 (better on average, mean -4): seed means' deviations -6 / 6 / 0, MS_seed
    = 4 x 72 / 2 = 144, Var = 12, se = 3.4641, df 2: [-4 - 14.9048, -4 + 14.9048] = [-18.9048, 10.9048]
    spans 0: it does not win. In seed 1 its h3 did not parse (penalised 62): the parse rate is 5 / 6
    and its common-ground table keeps the 3 hard scenes parsed in every seed. Each control sits 1
    above its arm on every hard scene: the difference is -1 everywhere (zero-width interval)."""
    cur_hard, easy = [30.0, 40.0, 50.0, 60.0], [20.0, 120.0]
    for s, (d_up, d_noisy) in enumerate(((10.0, -10.0), (12.0, 2.0), (8.0, -4.0))):
        folder = tmp_path / f"seed{s}"
        folder.mkdir()
        _write(folder, "sft", [x + 5 for x in cur_hard], easy)
        runs = {"current": ([*cur_hard], easy, ()),
                "up": ([x - d_up for x in cur_hard], [20.0, 110.0], ()),
                "noisy": ([x + d_noisy for x in cur_hard], easy, ("h3",) if s == 1 else ())}
        for run, (hard, e, unparsed) in runs.items():
            _write(folder, run, hard, e, unparsed)
            _write(folder, f"{run}_control", [x + 1 for x in hard], e)
    summary = load_script("sweep_rft_dev").summarise(tmp_path, [0, 1, 2], ["current", "up", "noisy"])
    cur, up, noisy = (summary["variants"][v] for v in ("current", "up", "noisy"))
    assert summary["dev_scenes"] == 6 and summary["dev_hard_scenes"] == 4 and summary["pct_cap"] == 100.0
    assert summary["sft"]["ade_hard"] == [50.0] * 3
    assert cur["ade_hard"]["per_seed"] == [45.0] * 3 and cur["ade_all"]["per_seed"] == [50.0] * 3
    assert cur["ade_hard"]["vs_current"] is None and not cur["wins"]
    assert cur["ade_hard"]["vs_sft"]["mean"] == pytest.approx(-5.0)
    ctl = cur["ade_hard"]["vs_control"]
    assert ctl["mean"] == pytest.approx(-1.0) and ctl["se"] == 0.0 and ctl["ci95"] == [-1.0, -1.0]
    assert cur["ade_hard"]["control_mean"] == pytest.approx(46.0)

    iv = up["ade_hard"]["vs_current"]
    assert up["ade_hard"]["per_seed"] == [35.0, 33.0, 37.0] and up["ade_hard"]["mean"] == pytest.approx(35.0)
    assert iv["mean"] == pytest.approx(-10.0) and iv["se"] == pytest.approx(1.154701, abs=1e-6)
    assert iv["df"] == 2 and iv["k"] == 3 and iv["n"] == 4
    assert iv["ci95"] == [pytest.approx(-14.9683, abs=1e-4), pytest.approx(-5.0317, abs=1e-4)]
    assert up["wins"]
    assert up["ade_all"]["vs_current"]["mean"] == pytest.approx(-6.6667, abs=1e-4)
    assert up["ade_all"]["per_seed"] == [pytest.approx(43.3333, abs=1e-4), 42.0, pytest.approx(44.6667, abs=1e-4)]
    assert up["ade_hard"]["vs_control"]["mean"] == pytest.approx(-1.0)

    iv = noisy["ade_hard"]["vs_current"]
    assert noisy["ade_hard"]["mean"] == pytest.approx(41.0) and iv["mean"] == pytest.approx(-4.0)
    assert iv["se"] == pytest.approx(3.464102, abs=1e-6) and iv["df"] == 2
    assert iv["ci95"] == [pytest.approx(-18.9048, abs=1e-4), pytest.approx(10.9048, abs=1e-4)]
    assert not noisy["wins"]
    assert noisy["parse_rate"] == [1.0, 0.8333, 1.0]
    common = noisy["ade_hard_common"]["vs_current"]
    assert common["n"] == 3 and common["k"] == 3 and common["mean"] == pytest.approx(-4.0)
    assert noisy["equal_budget"] == [True] * 3 and noisy["frac_reward_zero_std"] == [0.25] * 3

    assert summary["chosen"] == "up"
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["variants"]["up"]["wins"] is True and saved["variants"]["noisy"]["wins"] is False


def test_a_zero_width_interval_does_not_win_and_current_stays(tmp_path, load_script):
    """2 seeds: `flat` is exactly 1 below current on every hard scene of both seeds, so every difference
    is -1: no spread, se 0, the interval [-1, -1]; no test is possible, so it does not win (the rule
    asks for an interval of non-zero width) and current stays."""
    for s in range(2):
        folder = tmp_path / f"seed{s}"
        folder.mkdir()
        _write(folder, "sft", [40.0] * 4, [20.0, 20.0])
        for run, hard in (("current", [30.0, 40.0, 50.0, 60.0]), ("flat", [29.0, 39.0, 49.0, 59.0])):
            _write(folder, run, hard, [20.0, 20.0])
            _write(folder, f"{run}_control", [x + 1 for x in hard], [20.0, 20.0])
    summary = load_script("sweep_rft_dev").summarise(tmp_path, [0, 1], ["current", "flat"])
    iv = summary["variants"]["flat"]["ade_hard"]["vs_current"]
    assert iv["mean"] == -1.0 and iv["se"] == 0.0 and iv["ci95"] == [-1.0, -1.0]
    assert not summary["variants"]["flat"]["wins"] and summary["chosen"] == "current"

"""scripts/sweep_sip_dev.py: its selection rule on hand-made gate records, its work units, and
reading the shipped recipe's record from a finished reproduce job."""

import json
from pathlib import Path

import pytest


def _gate(passed: bool, recall: dict[str, float], accuracy: float) -> dict:
    return {"passed": passed, "failed": [] if passed else ["recall below 10%"], "dev_scenes": 300,
            "classes": {"recall": recall, "accuracy": accuracy, "accuracy_lower95": accuracy - 0.05},
            "image_use": {"completion": {"gap": 0.1}}}


def _write(out: Path, seed: int, name: str, gate: dict, curriculum: float, sip: float) -> None:
    folder = out / f"seed{seed}" / name
    folder.mkdir(parents=True)
    (folder / "gate.json").write_text(json.dumps({
        "variant": name, "seed": seed, "overrides": {} if name == "current" else {"sip": {"train.max_steps": 450}},
        "gate": gate, "cpu_seconds": {"curriculum": curriculum, "sip": sip, "gate": 40.0}, "curriculum_steps": 1200}))


def test_a_cheaper_variant_that_fails_one_seed_does_not_keep_the_gate(tmp_path, load_script):
    """current: gate passes in seed 0, fails in seed 1 (recall 0.05); CPU 1,000 + 800 and 1,100 + 900
    (mean 1,900). x passes in both (lowest recall 0.2 / 0.3), CPU 500 + 400 and 600 + 400 (mean 950,
    0.5 of current). y passes in seed 0 only: it is cheaper but does not keep the gate."""
    m = load_script("sweep_sip_dev")
    _write(tmp_path, 0, "current", _gate(True, {"a": 0.4, "b": 0.2}, 0.45), 1000, 800)
    _write(tmp_path, 1, "current", _gate(False, {"a": 0.05, "b": 0.5}, 0.41), 1100, 900)
    _write(tmp_path, 0, "x", _gate(True, {"a": 0.2, "b": 0.6}, 0.5), 500, 400)
    _write(tmp_path, 1, "x", _gate(True, {"a": 0.3, "b": 0.4}, 0.48), 600, 400)
    _write(tmp_path, 0, "y", _gate(True, {"a": 0.2, "b": 0.6}, 0.5), 300, 200)
    _write(tmp_path, 1, "y", _gate(False, {"a": 0.0, "b": 0.6}, 0.4), 300, 200)
    summary = m.summarise(tmp_path, [0, 1], ["current", "x", "y"])
    cur, x, y = (summary["variants"][v] for v in ("current", "x", "y"))
    assert cur["passed"] == [True, False] and not cur["keeps_gate"] and cur["cpu_mean"] == 1900.0
    assert cur["cpu_vs_current"] == 1.0 and not cur["cheaper"]
    assert x["lowest_recall"] == [0.2, 0.3] and x["accuracy"] == [0.5, 0.48]
    assert x["cpu_seconds"] == [900.0, 1000.0] and x["cpu_mean"] == 950.0 and x["cpu_vs_current"] == 0.5
    assert x["keeps_gate"] and x["cheaper"]
    assert y["cheaper"] and not y["keeps_gate"] and y["lowest_recall"] == [0.2, 0.0]
    assert json.loads((tmp_path / "summary.json").read_text())["variants"]["x"]["keeps_gate"] is True


def test_the_variants_file_is_checked_and_curricula_are_shared(tmp_path, load_script):
    m = load_script("sweep_sip_dev")
    with pytest.raises(SystemExit, match="current"):
        m._check({"x": {}})
    with pytest.raises(SystemExit, match="unknown section"):
        m._check({"current": {}, "x": {"dag": {"train.lr": 1e-4}}})
    with pytest.raises(SystemExit, match="tiny"):
        m._check({"current": {}, "tiny": {}})
    variants = {"current": {}, "a": {"curriculum": {"train.max_steps": 1200}},
                "b": {"curriculum": {"train.max_steps": 1200}, "sip": {"train.max_steps": 450}}}
    m._check(variants)
    merge1 = {"stage": {"model": {"spatial_merge_size": 1, "image_min_pixels": 12544, "image_max_pixels": 12544}}}
    assert m._tiny(tmp_path, m._stage_cfg(variants["b"])) == tmp_path / "tiny"
    assert m._tiny(tmp_path, m._stage_cfg(merge1)).name.startswith("tiny-")
    assert m._curriculum_key(merge1) != m._curriculum_key({})
    assert m._curriculum_key(variants["a"]) == m._curriculum_key(variants["b"]) != m._curriculum_key({})
    units = dict(m._units([0], variants, tmp_path, from_runs=False))
    assert sorted(u for u in units if u.startswith("curriculum")) == ["curriculum:0:a", "curriculum:0:current"]
    assert units["sip:0:b"] == ["curriculum:0:a"] and units["sip:0:current"] == ["curriculum:0:current"]
    # a finished reproduce job stands for `current`: neither its curriculum nor its SIP is trained
    job = tmp_path / "advisor" / "seed0" / "result.json"
    job.parent.mkdir(parents=True)
    gate = _gate(True, {"a": 0.4}, 0.45)
    job.write_text(json.dumps({"gate": gate, "cpu_seconds": {"curriculum": 900.0, "sip": 700.0, "gate": 50.0, "dag_bar": 60.0}}))
    (job.parent / "advice").mkdir()
    (job.parent / "advice" / "result.json").write_text(json.dumps({"curriculum": {"steps": 1900}}))
    units = dict(m._units([0], variants, tmp_path, from_runs=True))
    assert "sip:0:current" not in units and "curriculum:0:current" not in units
    cur = m._current_from_runs(tmp_path, 0)
    assert cur["gate"] == gate and cur["curriculum_steps"] == 1900
    assert cur["cpu_seconds"] == {"curriculum": 900.0, "sip": 700.0, "gate": 50.0} and cur["source"] == str(job)


def test_every_shipped_variant_builds_a_valid_stage_config(load_script):
    """A misspelt key in scripts/sip_dev_variants.yaml fails here, not after a curriculum has run;
    the variant the reproduce recipe ships is the recipe itself."""
    import yaml

    m = load_script("sweep_sip_dev")
    variants = yaml.safe_load((Path(__file__).resolve().parents[1] / "scripts" / "sip_dev_variants.yaml").read_text())
    m._check(variants)
    cfgs = {name: m._stage_cfg(over or {}) for name, over in variants.items()}
    assert cfgs["cap1200_decisions_600_bal025"].model_dump() == cfgs["current"].model_dump()
    assert cfgs["sip900_mixed"].sip["train.max_steps"] == 900 and cfgs["sip900_mixed"].sip["data.options.qa_rows"]

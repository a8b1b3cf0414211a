"""End to end on synthetic ROADWork data: the roadwork builder, eval from a saved folder, and the
2-process CPU ``accelerate launch`` run."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("trl")

from laviplan.config import ConfigError, load_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY_SFT = ROOT / "configs" / "laviplan" / "tiny_sft.yaml"


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    root = tmp_path_factory.mktemp("e2e")
    generate_road_dataset(root / "road", SynthRoadConfig(n=20, seed=1, width=160, height=96), progress=False)
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128), root / "model")
    return root


def overrides(synth, *more):
    return [
        f"model.name_or_path={synth / 'model'}",
        f"data.annotations={synth / 'road' / 'annotations' / 'trajectories_train_equidistant.json'}",
        f"data.val_annotations={synth / 'road' / 'annotations' / 'trajectories_val_equidistant.json'}",
        f"data.images_root={synth / 'road'}",
        "train.per_device_batch_size=2",
        "train.progress_bar=false",
        "train.logging_steps=1",
        *more,
    ]


def test_zero_rows_after_filter_names_the_filter(synth, tmp_path, monkeypatch):
    import laviplan.models.vlm as vlm
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    monkeypatch.setattr(vlm, "load_vlm", lambda *a, **k: pytest.fail("model loaded"))
    cfg = load_config(SFTRunConfig, TINY_SFT, overrides(synth, "data.subset=hard", "data.split=rft",
                                                        "data.prompt.num_points=20",
                                                        f"output_dir={tmp_path / 'r'}"))
    # 16 train scenes -> ~3 rft -> none or few hard; force zero with a tiny sft_fraction slice
    cfg.data.sft_fraction = 0.99
    with pytest.raises(ConfigError, match=r"0 rows after filtering: .*data.split=rft .*data.subset=hard"):
        run_sft(cfg)


def test_sft_then_eval_from_saved_folder(synth, tmp_path):
    from typer.testing import CliRunner

    from laviplan.cli import app

    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["sft", "--config", str(TINY_SFT), *overrides(synth, "train.max_steps=2",
                                                                            f"output_dir={run}")])
    assert res.exit_code == 0, res.output
    val = synth / "road" / "annotations" / "trajectories_val_equidistant.json"
    # the training-row record: the SFT pool of the train file (by the id hash), never a val id
    from laviplan.data.splits import split_unit
    from laviplan.train.provenance import ids_digest

    train = json.loads((synth / "road" / "annotations" / "trajectories_train_equidistant.json").read_text())
    record = json.loads((run / "final" / "train_ids.json").read_text())
    assert record["ids"] == sorted(r["id"] for r in train if split_unit(r["id"]) < 0.8)
    assert record["n"] == len(record["ids"]) and record["sha256"] == ids_digest(record["ids"])
    assert record["stage"] == "sft" and record["init"] is None and (run / "train_ids.json").is_file()
    assert not set(record["ids"]) & {r["id"] for r in json.loads(val.read_text())}
    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["eval", "roadwork", "--data", str(val), "--images-root", str(synth / "road"),
                                   "--model", str(run / "final"), "--output", str(out), "--max-new-tokens", "8",
                                   "--overlays", "2"])
    assert res.exit_code == 0, res.output
    lines = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    n_val = len(json.loads(val.read_text()))
    assert len(lines) == n_val and all(set(x) == {"id", "completion"} for x in lines)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["all"]["n"] == n_val and "baseline_straight" in metrics
    assert list((out / "overlays").glob("*.png"))
    assert "straight" in res.output.lower()
    res = CliRunner().invoke(app, ["eval", "roadwork", "--data", str(val)])
    assert res.exit_code == 2 and "exactly one of --predictions FILE or --model DIR" in res.output


@pytest.mark.slow
def test_two_process_cpu_accelerate(synth, tmp_path):
    """``accelerate launch --config_file configs/accelerate/cpu_2proc.yaml -m laviplan.cli sft``:
    two gloo processes on the CPU; both train, rank 0 writes. (``--cpu --num_processes 2`` starts a
    single process in accelerate 1.16 unless MPI is set up; see configs/accelerate/cpu_2proc.yaml.)"""
    root = tmp_path / "outputs"
    with socket.socket() as s:  # a free port: other runs on this machine may hold accelerate's default
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--config_file",
           str(ROOT / "configs" / "accelerate" / "cpu_2proc.yaml"), "--main_process_port", str(port),
           "-m", "laviplan.cli", "sft", "--config", str(TINY_SFT),
           *overrides(synth, "train.max_steps=2", "train.save_steps=1", f"output_root={root}", "name=ddp")]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-4000:]
    runs = list((root / "sft").iterdir())
    assert len(runs) == 1, runs  # one run dir: the rank-0 path was shared, not re-made per rank
    run = runs[0]
    logs = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    steps = [r["step"] for r in logs if "train/loss" in r]
    assert steps == [1, 2]  # written once per step, by rank 0 only
    n_rows = json.loads((run / "final" / "train_ids.json").read_text())["n"]  # the SFT pool
    epoch = [r["epoch"] for r in logs if r.get("step") == 2 and "train/loss" in r][0]
    assert epoch == pytest.approx(2 * 2 * 2 / n_rows, rel=0.2)  # 2 steps x 2 rows x 2 processes
    assert (run / "final" / "model.safetensors").is_file() and (run / "checkpoint-2").is_dir()
    assert (run / "config.yaml").is_file() and (run / "metrics.json").is_file()

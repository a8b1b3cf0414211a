"""Every trainer under ``accelerate launch --config_file configs/accelerate/cpu_2proc.yaml`` (two gloo
DDP processes on the CPU): one run directory, metrics written once per step by rank 0, a final
model that loads, equivalence with one process at twice the batch, and resume after a kill.

What "equivalent" means, per trainer (the docstrings of the trainers say the same):

* diffusion pretrain and diffusion rft: 2 processes x batch b and 1 process x batch 2b log the
  same losses and rewards and end with the same parameters up to float rounding (each rank trains
  on its slice of the step's global draw of scenes and noise);
* sft: the same rows per optimizer step, the same losses and the same parameters up to float
  rounding (DDP averages gradients, trl/transformers normalise the loss over all processes' tokens);
* rft (GRPO): the same prompts at every global step, each process holding whole groups; the
  sampled completions differ (trl seeds sampling per process), so rewards agree within sampling
  noise.

The default suite runs the diffusion pretrain test (about 30 s); the others are ``slow``.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from laviplan.config import ConfigError, MetricsLogger, load_config

sys.path.insert(0, str(Path(__file__).parent))
from prior_defaults import RFT as PRIOR_RFT  # noqa: E402
from prior_defaults import SFT as PRIOR_SFT  # noqa: E402
from prior_defaults import merged  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CPU_2PROC = ROOT / "configs" / "accelerate" / "cpu_2proc.yaml"
TINY_DIT = ["model.d_model=32", "model.n_layers=1", "model.n_heads=4", "model.raster_size=32",
            "model.encoder_channels=[8,16]", "model.num_train_timesteps=100"]


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """The in-process single-process runs use one thread, like each launched process."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_cmd(args: list[str], config: Path = CPU_2PROC) -> list[str]:
    return [sys.executable, "-m", "accelerate.commands.launch", "--config_file", str(config),
            "--main_process_port", str(free_port()), "-m", "laviplan.cli", *args]


def launch_env(**extra: str) -> dict[str, str]:
    path = os.pathsep.join([str(ROOT / "src"), str(ROOT / "tests")])
    return {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1", **extra}


def launch(args: list[str], cwd: Path, config: Path = CPU_2PROC, timeout: int = 600, **env: str):
    res = subprocess.run(launch_cmd(args, config), env=launch_env(**env), capture_output=True, text=True,
                         timeout=timeout, cwd=cwd)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-4000:])
    return res


def in_process(config_cls, args: list[str]):
    """The config a ``--config FILE overrides...`` command line gives (for the 1-process runs)."""
    assert args[0] == "--config"
    return load_config(config_cls, args[1], args[2:])


def only_run(root: Path) -> Path:
    """The single run folder under ``root`` (two would mean every rank made its own); the
    ``<name>/latest`` link folder is not a run."""
    runs = [p for p in root.iterdir() if p.is_dir() and not (p / "latest").is_symlink()]
    assert len(runs) == 1, runs
    return runs[0]


def logged(run: Path, key: str) -> list[dict]:
    """Records holding ``key``; the whole file is checked to hold one line per step (rank 0 alone
    writes, once)."""
    rows = MetricsLogger.read(run / "metrics.jsonl")
    steps = [r["step"] for r in rows]
    assert steps == sorted(set(steps)), steps
    return [r for r in rows if key in r]


def max_abs_diff(a: dict, b: dict) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a)


# ----------------------------------------------------------------------------- diffusion head


@pytest.fixture(scope="module")
def bev_scenes(tmp_path_factory):
    from laviplan.data.scenes import Scene, write_scenes
    from laviplan.data.synth.bev import generate_scenes

    folder = tmp_path_factory.mktemp("bev")
    dicts, _ = generate_scenes(40, seed=3)  # 32 train, 4 val, 4 test
    write_scenes(folder / "scenes.jsonl", [Scene.model_validate(d) for d in dicts])
    return folder / "scenes.jsonl"


def pretrain_args(scenes, *more):
    return ["--config", str(ROOT / "configs" / "advice" / "tiny_dpretrain.yaml"), f"data.scenes={scenes}",
            *TINY_DIT, "train.warmup_steps=2", "train.log_every=1", *more]


def test_two_process_diffusion_pretrain_equals_one_process_double_batch(bev_scenes, tmp_path):
    """2 processes x batch 8 == 1 process x batch 16: same logged losses, same parameters."""
    from laviplan.models.diffusion import DiffusionPlanner
    from laviplan.train.diffusion import run_diffusion_pretrain
    from laviplan.train.diffusion_config import DiffusionPretrainConfig

    common = ["train.steps=6", "train.save_every=3", "train.eval_every=3"]
    root = tmp_path / "outputs"
    launch(["diffusion", "pretrain", *pretrain_args(bev_scenes, *common, "train.batch_size=8", "output_dir=null",
                                                    f"output_root={root}", "name=ddp")], tmp_path)
    run = only_run(root / "diffusion-pretrain")
    one = tmp_path / "one"
    run_diffusion_pretrain(in_process(DiffusionPretrainConfig, pretrain_args(
        bev_scenes, *common, "train.batch_size=16", f"output_dir={one}")))

    two_rows, one_rows = logged(run, "train/loss"), logged(one, "train/loss")
    assert [r["step"] for r in two_rows] == [1, 2, 3, 4, 5, 6]
    for a, b in zip(two_rows, one_rows):
        assert a["train/loss"] == pytest.approx(b["train/loss"], rel=1e-5)
        assert a["train/grad_norm"] == pytest.approx(b["train/grad_norm"], rel=1e-4)
    assert [r["step"] for r in logged(run, "eval/loss")] == [3, 6]
    diff = max_abs_diff(DiffusionPlanner.from_pretrained(run / "model").state_dict(),
                        DiffusionPlanner.from_pretrained(one / "model").state_dict())
    assert diff < 1e-4, diff  # measured 4.7e-6 after 6 steps (lr 1e-3); the policy moves ~1e-2
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["checkpoint-3", "checkpoint-6"]
    assert (run / "config.yaml").is_file() and (run / "metrics.json").is_file()


@pytest.mark.slow
def test_two_process_diffusion_pretrain_resumes_after_a_kill(bev_scenes, tmp_path):
    """A 2-process run killed after a checkpoint, resumed in 2 processes, ends exactly like the
    uninterrupted 2-process run (weights bit for bit, every step logged once)."""
    from laviplan.models.diffusion import DiffusionPlanner
    from laviplan.train.diffusion import latest_checkpoint

    common = ["train.steps=80", "train.save_every=10", "train.eval_every=1000", "train.batch_size=8"]
    launch(["diffusion", "pretrain", *pretrain_args(bev_scenes, *common, f"output_dir={tmp_path / 'straight'}")],
           tmp_path)
    killed = tmp_path / "killed"
    args = ["diffusion", "pretrain", *pretrain_args(bev_scenes, *common, f"output_dir={killed}")]
    proc = subprocess.Popen(launch_cmd(args), env=launch_env(), cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while latest_checkpoint(killed) is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    step = int(latest_checkpoint(killed).name.split("-")[1])
    assert step < 80 and not (killed / "model").exists()
    launch([*args, "resume=true"], tmp_path)
    a = DiffusionPlanner.from_pretrained(tmp_path / "straight" / "model").state_dict()
    b = DiffusionPlanner.from_pretrained(killed / "model").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    straight, resumed = logged(tmp_path / "straight", "train/loss"), logged(killed, "train/loss")
    assert [r["step"] for r in resumed] == list(range(1, 81))
    assert [r["train/loss"] for r in resumed] == [r["train/loss"] for r in straight]


@pytest.fixture(scope="module")
def pretrained_head(bev_scenes, tmp_path_factory):
    from laviplan.train.diffusion import run_diffusion_pretrain
    from laviplan.train.diffusion_config import DiffusionPretrainConfig

    out = tmp_path_factory.mktemp("head") / "pre"
    run_diffusion_pretrain(in_process(DiffusionPretrainConfig, pretrain_args(
        bev_scenes, "train.steps=30", "train.batch_size=16", "train.eval_every=1000", f"output_dir={out}")))
    return out / "model"


def drft_args(scenes, head, *more):
    return ["--config", str(ROOT / "configs" / "advice" / "tiny_drft.yaml"), f"data.scenes={scenes}",
            f"init_from={head}", "sampler.num_steps=4", "train.group_size=4", "train.lr=1e-3",
            "train.warmup_steps=0", "train.log_every=1", "train.eval_scenes=4", *more]


@pytest.mark.slow
def test_two_process_diffusion_rft_equals_one_process_double_batch(bev_scenes, pretrained_head, tmp_path):
    """GRPO of the head: 2 processes x 4 scenes (x 4 chains, BC 8) == 1 process x 8 scenes (BC 16):
    the same rewards, KL and losses at every step, and the same head."""
    from laviplan.models.diffusion import DiffusionPlanner
    from laviplan.train.diffusion import run_diffusion_rft
    from laviplan.train.diffusion_config import DiffusionRFTConfig

    # A smooth reward (jerk only): the alignment, collision and PDMS rewards threshold a trajectory,
    # so a float-rounding difference can flip one of them and the two runs then part like any two
    # GRPO runs; the plumbing is exact, which a continuous reward shows.
    common = ["train.steps=3", "train.save_every=3", "train.eval_every=3", "reward.align=0", "reward.safe=0",
              "reward.smooth=1", "reward.pdms=0"]
    root = tmp_path / "outputs"
    launch(["diffusion", "rft", *drft_args(bev_scenes, pretrained_head, *common, "train.scenes_per_step=4",
                                           "train.bc_batch_size=8", "output_dir=null", f"output_root={root}")],
           tmp_path)
    run = only_run(root / "diffusion-rft")
    one = tmp_path / "one"
    run_diffusion_rft(in_process(DiffusionRFTConfig, drft_args(
        bev_scenes, pretrained_head, *common, "train.scenes_per_step=8", "train.bc_batch_size=16",
        f"output_dir={one}")))
    two_rows, one_rows = logged(run, "train/loss"), logged(one, "train/loss")
    assert [r["step"] for r in two_rows] == [1, 2, 3]
    for a, b in zip(two_rows, one_rows):
        for key in ("train/reward", "train/reward_std_in_group", "train/kl", "train/bc", "train/loss"):
            assert a[key] == pytest.approx(b[key], rel=1e-3, abs=1e-6), key
    assert [r["step"] for r in logged(run, "eval/reward")] == [0, 3]
    heads = [DiffusionPlanner.from_pretrained(p / "model") for p in (run, one)]
    # A conv bias right before a per-channel GroupNorm has no effect and a true gradient of 0, so
    # AdamW turns its rounding-noise gradient into lr-sized steps that differ between any two runs.
    layers = list(heads[0].bev.convs)
    inert = {f"bev.convs.{i}.bias" for i, (m, nxt) in enumerate(zip(layers, layers[1:]))
             if isinstance(m, torch.nn.Conv2d) and isinstance(nxt, torch.nn.GroupNorm)
             and nxt.num_groups == nxt.num_channels}
    assert inert
    a, b, init = (h.state_dict() for h in (*heads, DiffusionPlanner.from_pretrained(pretrained_head)))
    for sd in (a, b, init):
        for k in inert:
            del sd[k]
    diff, moved = max_abs_diff(a, b), max_abs_diff(a, init)
    assert diff < 2e-4 and moved > 10 * diff, (diff, moved)  # measured 2.4e-5 apart after 3 steps, moved 4e-3
    assert heads[0].config.sampler.eta == 0.0


# ----------------------------------------------------------------------------- VLM trainers (trl)


@pytest.fixture(scope="module")
def road(tmp_path_factory):
    pytest.importorskip("trl")
    from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    root = tmp_path_factory.mktemp("road")
    generate_road_dataset(root / "road", SynthRoadConfig(n=20, seed=1, width=160, height=96), progress=False)
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128), root / "model")
    return root


def sft_args(road, *more):
    return ["--config", str(ROOT / "configs" / "laviplan" / "tiny_sft.yaml"), f"model.name_or_path={road / 'model'}",
            f"data.annotations={road / 'road' / 'annotations' / 'trajectories_train_equidistant.json'}",
            f"data.val_annotations={road / 'road' / 'annotations' / 'trajectories_val_equidistant.json'}",
            f"data.images_root={road / 'road'}", "train.progress_bar=false", "train.logging_steps=1",
            "train.warmup_ratio=0", *more]


def _weights(folder: Path) -> dict:
    from safetensors.torch import load_file

    return load_file(str(folder / "model.safetensors"))


@pytest.mark.slow
def test_two_process_sft_equals_one_process_double_batch(road, tmp_path):
    """sft: 2 processes x 2 rows == 1 process x 4 rows: same rows (token counts), losses, weights.
    The 3 steps stay inside the fixture's first epoch: at an epoch's partial last batch accelerate
    evens the processes out with repeated rows (even_batches), which a single process does not."""
    from laviplan.models.vlm import load_vlm
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    common = ["train.max_steps=3", "train.save_steps=2"]
    root = tmp_path / "outputs"
    launch(["sft", *sft_args(road, *common, "train.per_device_batch_size=2", f"output_root={root}", "name=ddp")],
           tmp_path)
    run = only_run(root / "sft")
    one = run_sft(in_process(SFTRunConfig, sft_args(road, *common, "train.per_device_batch_size=4",
                                                    f"output_dir={tmp_path / 'one'}")))
    two_rows, one_rows = logged(run, "train/loss"), logged(one, "train/loss")
    assert [r["step"] for r in two_rows] == [1, 2, 3]
    for a, b in zip(two_rows, one_rows):
        assert a["train/num_tokens"] == b["train/num_tokens"]  # the same rows at every step
        assert a["train/loss"] == pytest.approx(b["train/loss"], rel=1e-5)
    diff = max_abs_diff(_weights(run / "final"), _weights(one / "final"))
    assert diff < 1e-4, diff  # rounding only (weights move ~5e-3 in these steps at lr 2e-3)
    load_vlm(str(run / "final"))


@pytest.mark.slow
def test_two_process_sft_resumes_after_a_kill(road, tmp_path):
    """A 2-process sft killed after a checkpoint and resumed in 2 processes ends like the
    uninterrupted 2-process run; each step is logged once."""
    from laviplan.train.run_dir import last_complete_checkpoint

    common = ["train.max_steps=40", "train.save_steps=2", "train.save_total_limit=2",
              "train.per_device_batch_size=2"]
    launch(["sft", *sft_args(road, *common, f"output_dir={tmp_path / 'straight'}")], tmp_path)
    killed = tmp_path / "killed"
    args = ["sft", *sft_args(road, *common, f"output_dir={killed}")]
    proc = subprocess.Popen(launch_cmd(args), env=launch_env(), cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while last_complete_checkpoint(killed) is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    step = int(last_complete_checkpoint(killed).name.split("-")[1])
    assert step < 40 and not (killed / "final").exists()
    launch([*args, "resume=true"], tmp_path)
    diff = max_abs_diff(_weights(tmp_path / "straight" / "final"), _weights(killed / "final"))
    assert diff < 1e-5, diff
    assert [r["step"] for r in logged(killed, "train/loss")] == list(range(1, 41))


@pytest.fixture(scope="module")
def sft_model(tmp_path_factory):
    """A tiny model after a short SFT on 4-point answers (rewards vary within groups)."""
    pytest.importorskip("trl")
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    tmp = tmp_path_factory.mktemp("mp_sft")
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128, initializer_range=0.02),
                   tmp / "tiny")
    cfg = load_config(SFTRunConfig, None, [
        *PRIOR_SFT, f"model.name_or_path={tmp / 'tiny'}", "data.builder=rft_helpers:rows", f"data.annotations={tmp / 'images'}",
        "data.max_samples=8", "data.prompt.num_points=4", "data.prompt.instruction=Plan {num_points} points.",
        "train.per_device_batch_size=8", "train.lr=3e-3", "train.lr_scheduler=constant", "train.max_steps=60",
        "train.save_steps=1000", "train.logging_steps=10", "train.progress_bar=false", "lora.enabled=false",
        f"output_dir={tmp / 'sft'}",
    ])
    return run_sft(cfg) / "final", tmp / "images"


def rft_args(model, images, *more):
    return [
        "--config", str(ROOT / "configs" / "laviplan" / "tiny_rft.yaml"), f"model.name_or_path={model}",
        "data.builder=rft_helpers:rows", f"data.annotations={images}", "data.val_annotations=null", "data.split=all",
        "data.max_samples=8",
        "data.prompt.num_points=4", "data.prompt.instruction=Plan {num_points} points.",
        "rewards=[{name: format, params: {num_points: 4}}, {name: planning}, "
        "{name: rft_helpers.prompt_recorder, weight: 0.0}]",
        "monitor.well_formed={name: format, params: {num_points: 4}}",
        "train.lr=1e-4", "train.logging_steps=1", "train.progress_bar=false", "grpo.num_generations=4",
        "grpo.max_completion_length=64", "grpo.temperature=1.0", "grpo.repetition_penalty=1.0",
        "grpo.steps_per_generation=null", "data.allow_overlap=true", *more,
    ]


def _prompts_per_step(record: Path) -> dict[int, dict[int, list[str]]]:
    out: dict[int, dict[int, list[str]]] = {}
    for line in record.read_text().splitlines():
        r = json.loads(line)
        out.setdefault(r["step"], {})[r["rank"]] = r["ids"]
    return out


@pytest.mark.slow
def test_two_process_rft_same_prompts_whole_groups_and_rewards(sft_model, tmp_path):
    """GRPO: 2 processes x 8 completions vs 1 process x 16 (groups of 4): the same prompts at every
    global step, dealt to the processes as whole groups, and reward means within sampling noise."""
    from laviplan.models.vlm import load_vlm
    from laviplan.train.rft import run_rft
    from laviplan.train.rft_config import RFTConfig

    model, images = sft_model
    steps = 6
    common = [f"train.max_steps={steps}", "train.save_steps=3"]
    root = tmp_path / "outputs"
    launch(["rft", *rft_args(model, images, *common, "train.per_device_batch_size=8", f"output_root={root}",
                             "name=ddp")], tmp_path, LAVIPLAN_TEST_RECORD=str(tmp_path / "two.jsonl"))
    run = only_run(root / "rft")
    os.environ["LAVIPLAN_TEST_RECORD"] = str(tmp_path / "one.jsonl")
    try:
        one = run_rft(in_process(RFTConfig, rft_args(model, images, *common, "train.per_device_batch_size=16",
                                                     f"output_dir={tmp_path / 'one'}")))["run_dir"]
    finally:
        del os.environ["LAVIPLAN_TEST_RECORD"]

    two_ids, one_ids = _prompts_per_step(tmp_path / "two.jsonl"), _prompts_per_step(tmp_path / "one.jsonl")
    assert sorted(two_ids) == sorted(one_ids) == list(range(steps))
    for step in range(steps):
        ranks = two_ids[step]
        assert sorted(ranks) == [0, 1]
        for ids in ranks.values():  # whole groups: 2 prompts x 4 consecutive completions per process
            assert len(ids) == 8 and all(len(set(ids[g:g + 4])) == 1 for g in (0, 4)) and ids[0] != ids[4]
        assert ranks[0] + ranks[1] == one_ids[step][0]  # rank order = the single process's order

    two_rows, one_rows = logged(run, "train/loss"), logged(one, "train/loss")
    assert [r["step"] for r in two_rows] == list(range(1, steps + 1))
    for key in ("train/kl", "train/reward_group_std", "train/completions/well_formed"):
        assert all(key in r for r in two_rows), key
    assert two_rows[0]["train/kl"] == 0.0  # policy == reference at step 1 on every process
    # Reward means: the two runs differ by sampling only. Each run averages 4 groups x 6 steps; the
    # tolerance is 3 standard errors of the difference of the two means (groups as the unit).
    mean = {name: np.mean([r["train/reward"] for r in rows]) for name, rows in (("two", two_rows), ("one", one_rows))}
    spread = np.mean([r["train/reward_std"] for r in two_rows + one_rows])
    se = spread * np.sqrt(2 / (4 * steps))
    assert abs(mean["two"] - mean["one"]) < 3 * se, (mean, se)
    load_vlm(str(run / "final"))


@pytest.mark.slow
def test_two_process_advisor_dag(tmp_path):
    """The advisor's DAG recipe (rft with the advice_dag rows and the binary alignment reward) in two
    processes, from a random tiny model: one run dir, one metrics line per step, a loadable model."""
    pytest.importorskip("trl")
    from laviplan.data.synth.bev import synth_bev
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.models.vlm import load_vlm

    synth_bev(tmp_path / "bev", n=40, seed=1, image_size=56, progress=False)
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128), tmp_path / "tiny")
    root = tmp_path / "outputs"
    launch(["rft", "--config", str(ROOT / "configs" / "advice" / "tiny_dag.yaml"),
            f"model.name_or_path={tmp_path / 'tiny'}", f"data.annotations={tmp_path / 'bev' / 'scenes.jsonl'}",
            "train.max_steps=2", "train.progress_bar=false", "grpo.steps_per_generation=null", f"output_root={root}"],
           tmp_path)
    run = only_run(root / "rft")
    rows = logged(run, "train/loss")
    assert [r["step"] for r in rows] == [1, 2]
    assert all("train/rewards/binary_alignment_reward/mean" in r and "train/completions/well_formed" in r
               for r in rows)
    load_vlm(str(run / "final"))


@pytest.mark.slow
def test_fsdp_launch_on_the_cpu_is_refused(road, tmp_path):
    """accelerate 1.16 turns an FSDP launch without a GPU into unsharded CPU DDP; laviplan refuses
    it (exit 2, one line) instead of silently training without sharding."""
    cmd = launch_cmd(["sft", *sft_args(road, "train.max_steps=1", f"output_root={tmp_path}")],
                     _two_process_fsdp(tmp_path))
    res = subprocess.run(cmd, env=launch_env(), capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode != 0
    assert "config error: FSDP launch without a GPU" in res.stderr, res.stderr[-3000:]
    assert not (tmp_path / "sft").exists()


def _two_process_fsdp(tmp_path: Path) -> Path:
    """The shipped fsdp.yaml with 2 processes and no mixed precision (CPU)."""
    import yaml

    cfg = yaml.safe_load((ROOT / "configs" / "accelerate" / "fsdp.yaml").read_text())
    cfg.update(num_processes=2, mixed_precision="no")
    path = tmp_path / "fsdp_2proc.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


# ----------------------------------------------------------------------------- launch checks (in process)


def test_shipped_accelerate_configs_validate():
    from laviplan.train.launch import validate_accelerate_config

    files = sorted((ROOT / "configs" / "accelerate").glob("*.yaml"))
    assert {p.name for p in files} >= {"cpu_2proc.yaml", "fsdp.yaml", "deepspeed_zero2.yaml", "deepspeed_zero3.yaml"}
    for path in files:
        validate_accelerate_config(path)


def test_misspelt_deepspeed_or_fsdp_key_is_a_config_error(tmp_path):
    from laviplan.train.launch import validate_accelerate_config, validate_deepspeed_json

    text = (ROOT / "configs" / "accelerate" / "deepspeed_zero3.yaml").read_text()
    bad = tmp_path / "zero3.yaml"
    bad.write_text(text.replace("zero3_init_flag", "zero3_init_flg"))
    with pytest.raises(ConfigError, match=r"deepspeed_config: unknown key 'zero3_init_flg' \(did you mean 'zero3_init_flag'\?\)"):
        validate_accelerate_config(bad)
    bad.write_text((ROOT / "configs" / "accelerate" / "fsdp.yaml").read_text().replace("fsdp_version", "fsdp_verison"))
    with pytest.raises(ConfigError, match="fsdp_config: unknown key 'fsdp_verison'"):
        validate_accelerate_config(bad)
    ds = tmp_path / "ds.json"
    ds.write_text(json.dumps({"train_micro_batch_size_per_gpu": 4,
                              "zero_optimization": {"stage": 3, "stage3_prefetch_bucket_sise": 5e7}}))
    with pytest.raises(ConfigError, match="zero_optimization: unknown key 'stage3_prefetch_bucket_sise'"):
        validate_deepspeed_json(ds)
    ds.write_text(json.dumps({"gradient_cliping": 1.0}))
    with pytest.raises(ConfigError, match="unknown key 'gradient_cliping' \\(did you mean 'gradient_clipping'"):
        validate_deepspeed_json(ds)
    bad.write_text(text.replace("zero_stage: 3", f"zero_stage: 3\n  deepspeed_config_file: {ds}"))
    with pytest.raises(ConfigError, match="gradient_cliping"):
        validate_accelerate_config(bad)


def test_known_deepspeed_and_fsdp_keys_are_accelerate_launch_options():
    """The known sets match accelerate's own launcher (each key is an ``accelerate launch`` option)."""
    from accelerate.commands.launch import launch_command_parser

    from laviplan.train.launch import ACCELERATE_DEEPSPEED_KEYS, ACCELERATE_FSDP_KEYS

    parser = launch_command_parser()
    missing = sorted(k for k in ACCELERATE_DEEPSPEED_KEYS | ACCELERATE_FSDP_KEYS
                     if f"--{k}" in parser.parse_known_args([f"--{k}", "1", "train.py"])[1])
    assert "--no_such_key" in parser.parse_known_args(["--no_such_key", "1", "train.py"])[1]
    assert not missing, missing


def test_deepspeed_launch_with_a_misspelt_key_exits_2_before_a_model_loads(tmp_path, monkeypatch):
    """Under a DeepSpeed launch accelerate passes the names of the YAML's deepspeed_config keys to
    each process (ACCELERATE_CONFIG_DS_FIELDS): a misspelt one stops `laviplan sft` with exit 2 and a
    one-line error, before the model path is even looked at. (deepspeed is not installed here, so
    the launcher's environment is set by hand.)"""
    from typer.testing import CliRunner

    from laviplan.cli import app

    monkeypatch.setenv("ACCELERATE_USE_DEEPSPEED", "true")
    monkeypatch.setenv("ACCELERATE_CONFIG_DS_FIELDS", "zero_stage,offload_optimizer_devise,gradient_clipping")
    cfg = tmp_path / "x_sft.yaml"
    cfg.write_text(yaml.safe_dump(merged(PRIOR_SFT, {"model": {"name_or_path": str(tmp_path / "missing")},
                                                     "data": {"annotations": "a.json"}})))
    res = CliRunner().invoke(app, ["sft", "--config", str(cfg)])
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [
        "config error: accelerate config deepspeed_config: unknown key 'offload_optimizer_devise' "
        "(did you mean 'offload_optimizer_device'?)"]
    ds = tmp_path / "ds.json"
    ds.write_text(json.dumps({"zero_optimization": {"stgae": 3}}))
    monkeypatch.setenv("ACCELERATE_CONFIG_DS_FIELDS", "deepspeed_config_file")
    monkeypatch.setenv("ACCELERATE_DEEPSPEED_CONFIG_FILE", str(ds))
    rft_cfg = tmp_path / "x_rft.yaml"
    rft_cfg.write_text(yaml.safe_dump(merged(PRIOR_RFT, {"model": {"name_or_path": str(tmp_path / "missing")},
                                                         "data": {"annotations": "a.json"}})))
    res = CliRunner().invoke(app, ["rft", "--config", str(rft_cfg)])
    assert res.exit_code == 2 and "zero_optimization: unknown key 'stgae'" in res.output, res.output
    res = CliRunner().invoke(app, ["diffusion", "pretrain", "--config", str(ROOT / "configs/advice/tiny_dpretrain.yaml")])
    assert res.exit_code == 2 and "trains with plain DDP" in res.output, res.output  # the diffusion head: DDP only
    monkeypatch.setenv("ACCELERATE_CONFIG_DS_FIELDS", "zero_stage,gradient_clipping,mixed_precision")
    monkeypatch.delenv("ACCELERATE_DEEPSPEED_CONFIG_FILE")
    res = CliRunner().invoke(app, ["sft", "--config", str(cfg)])
    assert res.exit_code == 2 and "does not exist" in res.output  # valid keys: on to the next check


def test_fsdp_without_an_accelerator_is_refused(monkeypatch):
    from laviplan.train import launch

    monkeypatch.setenv("ACCELERATE_USE_FSDP", "true")
    monkeypatch.setattr(launch, "has_accelerator", lambda: False)
    with pytest.raises(ConfigError, match="FSDP launch without a GPU"):
        launch.check_launch()
    monkeypatch.setattr(launch, "has_accelerator", lambda: True)
    launch.check_launch()


def test_reward_monitor_statistics_cover_every_process(monkeypatch):
    """A group split over two processes: the within-group std and the well-formed share are computed
    on the gathered completions (here the other rank's are injected), not on one rank's half."""
    from laviplan.train import monitoring

    other = {"totals": [3.0, 5.0], "flags": [0.0, 0.0]}
    calls = []

    def fake_gather(values):
        calls.append(list(values))
        return list(values) + (other["totals"] if len(calls) == 1 else other["flags"])

    monkeypatch.setattr(monitoring, "_gather_across_ranks", fake_gather)
    logged_metrics = {}
    monitor = monitoring.RewardMonitor([lambda completions, **k: [1.0, 1.0]], [1.0], num_generations=4,
                                       well_formed=lambda completions, **k: [1.0, 1.0])
    (reward,) = monitor.wrapped()
    reward(completions=["a", "b"], log_metric=logged_metrics.__setitem__)
    assert calls == [[1.0, 1.0], [1.0, 1.0]]
    assert logged_metrics["reward_group_std"] == pytest.approx(float(np.std([1, 1, 3, 5], ddof=1)))
    assert logged_metrics["reward_zero_spread_groups"] == 0.0  # one group of 4 over both ranks, and it varies
    assert logged_metrics["completions/well_formed"] == 0.5


def test_metrics_after_a_checkpoint_are_dropped_on_resume(tmp_path):
    log = MetricsLogger(tmp_path / "metrics.jsonl")
    for step in (1, 2, 3, 3, 4):
        log.log({"step": step, "train/loss": float(step)})
    with open(tmp_path / "metrics.jsonl", "a") as fh:
        fh.write('{"step": 5, "train/lo')  # a line cut by a kill
    MetricsLogger.drop_after(tmp_path / "metrics.jsonl", 3)
    assert [r["step"] for r in MetricsLogger.read(tmp_path / "metrics.jsonl")] == [1, 2, 3, 3]


def test_trainer_summary_is_merged_into_the_last_step_line(tmp_path):
    """metrics.jsonl of the trl stages holds one line per step: the Trainer's end-of-training log
    (same step as the last step's log) is merged into that line."""
    from types import SimpleNamespace

    from laviplan.train.run_dir import JsonlMetricsCallback

    cb = JsonlMetricsCallback(tmp_path / "metrics.jsonl")
    state = SimpleNamespace(is_world_process_zero=True, global_step=1)
    cb.on_log(None, state, None, logs={"loss": 2.0})
    state.global_step = 2
    cb.on_log(None, state, None, logs={"loss": 1.0})
    cb.on_log(None, state, None, logs={"train_runtime": 3.0, "train_loss": 1.5})
    rows = MetricsLogger.read(tmp_path / "metrics.jsonl")
    assert rows == [{"step": 1, "train/loss": 2.0},
                    {"step": 2, "train/loss": 1.0, "train/runtime": 3.0, "train/loss_mean": 1.5}]
    resumed = JsonlMetricsCallback(tmp_path / "metrics.jsonl")  # a resumed run's summary at step 2
    resumed.on_log(None, state, None, logs={"train_runtime": 0.1})
    assert MetricsLogger.read(tmp_path / "metrics.jsonl")[-1]["train/runtime"] == 0.1
    assert len(MetricsLogger.read(tmp_path / "metrics.jsonl")) == 2
    other = JsonlMetricsCallback(tmp_path / "m2.jsonl")
    other.on_log(None, state, None, logs={"train_runtime": 3.0})  # summary without a step log
    assert MetricsLogger.read(tmp_path / "m2.jsonl") == [{"step": 2, "train/runtime": 3.0}]
    state.is_world_process_zero = False
    other.on_log(None, state, None, logs={"loss": 9.0})  # other ranks write nothing
    assert len(MetricsLogger.read(tmp_path / "m2.jsonl")) == 1

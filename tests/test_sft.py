"""laviplan sft on the tiny model: learning, saving, resume equivalence, eval from the folder, errors."""

import json
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("trl")

from laviplan.config import ConfigError, load_config  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from prior_defaults import SFT as PRIOR  # noqa: E402
from prior_defaults import merged  # noqa: E402
from sft_helpers import make_samples  # noqa: E402


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    out = tmp_path_factory.mktemp("tiny") / "model"
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128), out)
    return out


def sft_cfg_overrides(model, tmp_path):
    """The dotted overrides every test here starts from (after the fields' prior defaults)."""
    return [
        *PRIOR,
        f"model.name_or_path={model}",
        "data.builder=sft_helpers:rows",
        f"data.annotations={tmp_path / 'images'}",
        "data.max_samples=8",
        "train.per_device_batch_size=4",
        "train.lr=2e-3",
        "train.lr_scheduler=constant",
        "train.logging_steps=1",
        "train.progress_bar=false",
        "lora.enabled=false",
        f"output_dir={tmp_path / 'run'}",
    ]


def sft_cfg(model, tmp_path, *overrides):
    from laviplan.train.sft_config import SFTRunConfig

    return load_config(SFTRunConfig, None, sft_cfg_overrides(model, tmp_path) + list(overrides))


def _params(folder):
    from safetensors.torch import load_file

    return load_file(str(Path(folder) / "model.safetensors"))


def test_sft_learns_and_saves(tiny_model, tmp_path):
    from laviplan.train.sft import run_sft

    run = run_sft(sft_cfg(tiny_model, tmp_path, "train.max_steps=12", "train.save_steps=6"))
    logs = [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if "train/loss" in r]
    losses = [r["train/loss"] for r in logs]
    assert len(losses) == 12 and sum(losses[-3:]) / 3 < 0.8 * sum(losses[:3]) / 3, losses
    before, after = _params(tiny_model), _params(run / "final")
    changed = [k for k in before if k in after and not (before[k] == after[k]).all()]
    assert len(changed) > len(before) // 2
    for name in ("config.yaml", "metrics.json", "checkpoint-6", "checkpoint-12", "curves.png"):
        assert (run / name).exists(), name
    assert yaml.safe_load((run / "config.yaml").read_text())["threads"] == 1  # LAVIPLAN_THREADS=1 in the tests
    for name in ("README.md", "processor_config.json", "tokenizer.json", "laviplan_data.json"):
        assert (run / "final" / name).is_file(), name
    assert "base_model:" in (run / "final" / "README.md").read_text()


def test_lora_adapter_then_generate_from_folder(tiny_model, tmp_path):
    from laviplan.data.prompts import PromptConfig, samples_to_dataset
    from laviplan.eval.generate import GenerationConfig, generate_completions, load_for_generation
    from laviplan.train.sft import run_sft
    from laviplan.train.trl_glue import read_data_section

    run = run_sft(sft_cfg(tiny_model, tmp_path, "train.max_steps=3", "lora.enabled=true", "lora.r=4",
                          "lora.alpha=8", "lora.merge_on_save=true"))
    final = run / "final"
    assert (final / "adapter_config.json").is_file() and not (final / "model.safetensors").exists()
    assert (run / "final_merged" / "model.safetensors").is_file()
    assert read_data_section(final).prompt == PromptConfig()
    ds = samples_to_dataset(make_samples(tmp_path / "eval", n=3), with_completion=False)
    for folder in (final, run / "final_merged"):
        model, proc = load_for_generation(str(folder))
        outs = generate_completions(model, proc, ds, GenerationConfig(batch_size=2, max_new_tokens=6),
                                    progress=False)
        assert len(outs) == 3 and all(isinstance(o, str) for o in outs)


def test_resume_equivalence(tiny_model, tmp_path):
    """2 steps, a (simulated) kill, 2 resumed steps == 4 straight steps."""
    import shutil

    from laviplan.train.sft import run_sft

    common = ["train.max_steps=4", "train.save_steps=2", "train.lr_scheduler=cosine", "seed=3",
              "data.max_samples=12"]
    straight = run_sft(sft_cfg(tiny_model, tmp_path / "a", *common))
    resumed_dir = tmp_path / "b"
    run = run_sft(sft_cfg(tiny_model, resumed_dir, *common))
    shutil.rmtree(run / "checkpoint-4")
    shutil.rmtree(run / "final")
    (run / "checkpoint-3").mkdir()  # an incomplete checkpoint (no trainer_state.json) is skipped
    run = run_sft(sft_cfg(tiny_model, resumed_dir, *common, "resume=true"))
    a, b = _params(straight / "final"), _params(run / "final")
    import torch

    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6, msg=k)
    assert not all((a[k] == _params(tiny_model)[k]).all() for k in a)


def test_resume_without_checkpoint_is_an_error(tiny_model, tmp_path):
    from laviplan.train.sft import run_sft

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.yaml").write_text("x: 1\n")
    with pytest.raises(ConfigError, match="resume requested but no checkpoint"):
        run_sft(sft_cfg(tiny_model, tmp_path, "resume=true", "train.max_steps=1"))


def test_config_errors_fail_before_model_loads(tiny_model, tmp_path, monkeypatch):
    import laviplan.models.vlm as vlm
    from laviplan.train.sft import run_sft

    def boom(*a, **k):
        raise AssertionError("model loaded before the config was checked")

    monkeypatch.setattr(vlm, "load_vlm", boom)
    monkeypatch.setattr(vlm, "load_processor", boom)
    with pytest.raises(ConfigError, match=r"model path '.*no_such_model' does not exist"):
        run_sft(sft_cfg(tmp_path / "no_such_model", tmp_path))
    with pytest.raises(ConfigError, match="data.builder: unknown builder 'nope'"):
        run_sft(sft_cfg(tiny_model, tmp_path, "data.builder=nope"))
    with pytest.raises(ConfigError, match="data.annotations: file not found"):
        run_sft(sft_cfg(tiny_model, tmp_path, "data.builder=roadwork"))
    assert not (tmp_path / "run").exists()  # nothing was written either


def test_max_length_never_cuts_image_tokens(tiny_model, tmp_path):
    from laviplan.train.sft import run_sft

    with pytest.raises(ConfigError, match=r"sft.max_length=16 is too short: a prompt takes \d+ tokens"):
        run_sft(sft_cfg(tiny_model, tmp_path, "sft.max_length=16", "train.max_steps=1"))


def test_cli_sft_config_error_exit_2(tmp_path):
    from typer.testing import CliRunner

    from laviplan.cli import app

    cfg = tmp_path / "tiny_sft.yaml"
    cfg.write_text(yaml.safe_dump(merged(PRIOR, {"model": {"name_or_path": str(tmp_path / "missing")},
                                                 "data": {"annotations": "x.json"}})))
    res = CliRunner().invoke(app, ["sft", "--config", str(cfg)])
    assert res.exit_code == 2 and "does not exist" in res.output
    res = CliRunner().invoke(app, ["sft", "--config", str(cfg), "train.lrr=1"])
    assert res.exit_code == 2 and "did you mean 'train.lr'" in res.output


def test_ctrl_c_leaves_a_loadable_checkpoint_then_resumes(tiny_model, tmp_path):
    """SIGINT mid-run (a real `laviplan sft` process): it exits naming the checkpoint to resume,
    that checkpoint loads, and resume=true finishes the run from it."""
    import os
    import signal
    import subprocess
    import time

    from laviplan.models.vlm import load_vlm
    from laviplan.train.run_dir import last_complete_checkpoint
    from laviplan.train.sft import run_sft

    recipe = tmp_path / "recipe.yaml"
    recipe.write_text("name: interrupted\n")
    args = [o for o in sft_cfg_overrides(tiny_model, tmp_path) if not o.startswith("name=")]  # the recipe's name
    args += ["train.max_steps=500", "train.save_steps=2"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    # A shell's background job (``make test &``) starts with SIGINT ignored, and a child inherits
    # that; give it the default back, so Python turns SIGINT into KeyboardInterrupt as in a terminal.
    proc = subprocess.Popen([sys.executable, "-m", "laviplan.cli", "sft", "--config", str(recipe), *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    run = tmp_path / "run"
    deadline = time.time() + 240
    while last_complete_checkpoint(run) is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[0][-2000:]
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode != 0 and "resume=true" in out, out[-2000:]
    assert not (run / "final").exists()
    ckpt = last_complete_checkpoint(run)
    step = int(ckpt.name.split("-")[1])
    assert step < 500
    load_vlm(str(ckpt))  # loadable as it is
    resumed = run_sft(sft_cfg(tiny_model, tmp_path, f"train.max_steps={step + 2}", "train.save_steps=2",
                              "resume=true"))
    state = json.loads((resumed / f"checkpoint-{step + 2}" / "trainer_state.json").read_text())
    assert state["global_step"] == step + 2 and (resumed / "final" / "model.safetensors").is_file()


def test_mllama_sft_rebuilds_the_cross_attention_mask(tmp_path):
    """Llama-3.2-Vision (mllama) through trl's collator: the cross-attention mask is rebuilt for the
    concatenated prompt + completion (it equals the processor's mask on the joined text), and a
    short SFT run trains."""
    import torch
    from trl.data_utils import apply_chat_template, prepare_multimodal_messages
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from laviplan.data.prompts import samples_to_dataset
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.models.vlm import CrossAttentionMaskCollator
    from laviplan.train.sft import run_sft

    folder = tmp_path / "mllama"
    _, proc = build_tiny_vlm(TinyVLMConfig(family="mllama", hidden_size=64, num_layers=2,
                                           intermediate_size=128, cross_attention_gate=0.5), folder)
    ds = samples_to_dataset(make_samples(tmp_path / "images", n=3))
    examples = [dict(ds[i]) for i in range(3)]
    examples[1]["completion"][0]["content"] += " and a longer tail to pad the batch"
    collate = CrossAttentionMaskCollator(DataCollatorForVisionLanguageModeling(proc), proc.image_token_id)
    batch = collate([{k: (list(v) if isinstance(v, list) else v) for k, v in ex.items()} for ex in examples])
    assert batch["cross_attention_mask"].shape[:2] == batch["input_ids"].shape
    for b, ex in enumerate(examples):
        msgs = {"prompt": prepare_multimodal_messages(ex["prompt"], images=ex["images"])}
        ref = proc(images=[ex["images"]], text=[apply_chat_template(msgs, proc)["prompt"]], add_special_tokens=False,
                   return_tensors="pt")["cross_attention_mask"][0]  # the processor's mask on the prompt alone
        ids, mask = batch["input_ids"][b], batch["cross_attention_mask"][b]
        at = int((ids == proc.image_token_id).nonzero()[0, 0])
        assert not mask[:at].any() and torch.equal(mask[at:], ref[-1:].expand(len(ids) - at, *ref.shape[1:]))
    run = run_sft(sft_cfg(folder, tmp_path, "train.max_steps=4"))
    before, after = _params(folder), _params(run / "final")
    gates = [k for k in before if k.endswith("cross_attn_attn_gate")]
    assert gates and all(float(before[k]) == 0.5 for k in gates)
    assert any(not torch.equal(before[k], after[k]) for k in before if "vision_model" in k)


def test_freeze_keeps_matching_parameters_fixed(tiny_model, tmp_path):
    import torch

    from laviplan.train.sft import run_sft

    with pytest.raises(ConfigError, match=r"model.freeze: 'visaul' matches no parameter"):
        run_sft(sft_cfg(tiny_model, tmp_path / "typo", "train.max_steps=1", "model.freeze=[visaul]"))
    with pytest.raises(ConfigError, match="model.freeze applies to full fine-tuning"):
        run_sft(sft_cfg(tiny_model, tmp_path / "lora", "train.max_steps=1", "model.freeze=[visual]",
                        "lora.enabled=true"))
    run = run_sft(sft_cfg(tiny_model, tmp_path, "train.max_steps=3", r"model.freeze=['visual\.blocks']"))
    before, after = _params(tiny_model), _params(run / "final")
    frozen = [k for k in before if "visual.blocks" in k]
    assert frozen and all(torch.equal(before[k], after[k]) for k in frozen)
    assert any(not torch.equal(before[k], after[k]) for k in before if "visual" not in k)


def test_lr_multipliers_scale_their_parameters_steps(tiny_model, tmp_path):
    """sft.lr_multipliers: Adam's first steps move each weight by about its group's lr, so the vision
    tower at 1e-6 x lr moves by < 1e-7 while the language model moves by ~lr (2e-3)."""
    from laviplan.train.sft import run_sft
    from laviplan.train.trl_glue import grouped_optimizer

    with pytest.raises(ConfigError, match="sft.lr_multipliers applies to full fine-tuning"):
        sft_cfg(tiny_model, tmp_path, "sft.lr_multipliers={visual: 2}", "lora.enabled=true")
    with pytest.raises(ConfigError, match=r"sft.lr_multipliers: \['visaul'\] match no trainable parameter"):
        run_sft(sft_cfg(tiny_model, tmp_path / "typo", "train.max_steps=1", "sft.lr_multipliers={visaul: 2}"))
    cfg = sft_cfg(tiny_model, tmp_path, "train.max_steps=2", "sft.lr_multipliers={visual: 1.0e-6}")
    from laviplan.models.vlm import load_vlm

    groups = grouped_optimizer(load_vlm(str(tiny_model)), cfg.sft.lr_multipliers, cfg.train).param_groups
    assert sorted({g["lr"] for g in groups}) == [pytest.approx(2e-9), 2e-3]
    run = run_sft(cfg)
    before, after = _params(tiny_model), _params(run / "final")
    moved = {k: float((after[k] - before[k]).abs().max()) for k in before if before[k].is_floating_point()}
    assert max(v for k, v in moved.items() if "visual" in k) < 1e-7
    assert max(v for k, v in moved.items() if "visual" not in k) > 1e-3


def test_heldout_loss_falls_while_sft_learns_and_a_threshold_stops_the_run(tiny_model, tmp_path):
    """Rows of other images than the training rows (same task): their loss at step 10 is below that
    at step 2; with a threshold between the two, the same run stops at the first check under it."""
    from laviplan.data.prompts import PromptConfig, sample_to_row
    from laviplan.eval.heldout import HeldOutLoss
    from laviplan.models.vlm import load_processor
    from laviplan.train.sft import run_sft
    from sft_helpers import make_samples

    held = [sample_to_row(s, PromptConfig(), True) for s in make_samples(tmp_path / "held", n=4, seed=7)]
    processor = load_processor(str(tiny_model))
    watch = HeldOutLoss(held, processor, every=2)
    run = run_sft(sft_cfg(tiny_model, tmp_path, "train.max_steps=10"), extra_callbacks=[watch])
    losses = [h["heldout/loss"] for h in watch.history]
    assert [h["step"] for h in watch.history] == [2, 4, 6, 8, 10] and watch.stopped_at is None
    assert losses[-1] < 0.8 * losses[0], losses
    assert [json.loads(x) for x in (run / "heldout.jsonl").read_text().splitlines()] == watch.history
    stop = (losses[0] + losses[-1]) / 2
    first = next(h["step"] for h in watch.history if h["heldout/loss"] < stop)
    again = HeldOutLoss(held, processor, every=2, stop_below=stop)
    run2 = run_sft(sft_cfg(tiny_model, tmp_path / "b", "train.max_steps=10"), extra_callbacks=[again])
    assert again.stopped_at == first < 10
    assert json.loads((run2 / "metrics.json").read_text())["train/steps"] == first and (run2 / "final").is_dir()
    with pytest.raises(ValueError, match="every"):
        HeldOutLoss(held, processor, every=0)


def test_weights_load_after_the_trainer_arguments(tiny_model, tmp_path, monkeypatch):
    """Under DeepSpeed ZeRO-3 the trainer arguments must exist before from_pretrained (they register the
    ZeRO config, so each rank loads its shard): the order is checks, arguments, processor, weights."""
    import laviplan.models.vlm as vlm
    import laviplan.train.preflight as preflight
    import laviplan.train.sft as sft

    order = []

    def record(name, fn):
        def wrapper(*a, **k):
            order.append(name)
            return fn(*a, **k)
        return wrapper

    monkeypatch.setattr(preflight, "preflight", record("check", preflight.preflight))
    monkeypatch.setattr(sft, "trainer_args", record("trainer_args", sft.trainer_args))
    monkeypatch.setattr(vlm, "load_vlm", record("load_vlm", vlm.load_vlm))
    sft.run_sft(sft_cfg(tiny_model, tmp_path, "train.max_steps=1"))
    assert order == ["check", "trainer_args", "load_vlm"], order


def test_second_run_of_a_recipe_gets_its_own_folder_and_moves_latest(tiny_model, tmp_path):
    from laviplan.train.sft import run_sft

    base = [o for o in sft_cfg_overrides(tiny_model, tmp_path) if not o.startswith("output_dir=")]
    from laviplan.train.sft_config import SFTRunConfig

    cfg = load_config(SFTRunConfig, None, base + ["train.max_steps=1", f"output_root={tmp_path / 'out'}", "name=r"])
    first, second = run_sft(cfg), run_sft(cfg)
    link = tmp_path / "out" / "sft" / "r" / "latest"
    assert first != second and link.is_symlink() and link.resolve() == second.resolve()
    assert (link / "final" / "config.json").is_file()

"""Tiny VLM families: build, save, reload in a fresh offline process, generate; LoRA targets."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from laviplan.config import ConfigError

pytest.importorskip("transformers")

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _small(family):
    from laviplan.models.tiny_vlm import TinyVLMConfig

    return TinyVLMConfig(family=family, hidden_size=64, num_layers=2, intermediate_size=128)


FAMILIES = ["qwen2_vl", "qwen2_5_vl", "mllama"]


def test_tiny_families_roundtrip_offline(tmp_path):
    """Each family builds, saves, and reloads + generates in a fresh process with HF_HUB_OFFLINE=1."""
    import time

    from laviplan.models.tiny_vlm import build_tiny_vlm

    for family in FAMILIES:
        t0 = time.perf_counter()
        model, proc = build_tiny_vlm(_small(family), tmp_path / family)
        assert time.perf_counter() - t0 < 30  # generous: the build is ~0.2 s, this only catches hangs
        assert (tmp_path / family / "model.safetensors").is_file()
        assert json.loads((tmp_path / family / "config.json").read_text())["model_type"] == family
        for tag in ("<think>", "</think>", "<answer>", "</answer>"):
            assert len(proc.tokenizer.encode(tag, add_special_tokens=False)) == 1, tag
    script = textwrap.dedent(
        f"""
        import numpy as np, torch
        from PIL import Image
        from laviplan.models.vlm import load_processor, load_vlm
        img = Image.fromarray(np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8))
        for family in {FAMILIES!r}:
            folder = {str(tmp_path)!r} + "/" + family
            model = load_vlm(folder); proc = load_processor(folder)
            msgs = [[{{"role": "user", "content": [{{"type": "image"}}, {{"type": "text", "text": "drive"}}]}}]]
            text = proc.apply_chat_template(msgs, add_generation_prompt=True, tokenize=False)
            inputs = proc(images=[[img]], text=text, return_tensors="pt", padding=True)
            out = model.generate(**inputs, max_new_tokens=5, do_sample=False)
            assert out.shape[1] > inputs["input_ids"].shape[1]
            print(family, type(model).__name__, type(proc).__name__, type(proc.image_processor).__name__)
        """
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": SRC}
    res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 3 and all("Pil" in line for line in lines), lines  # torchvision-free processors
    assert "ImageOnlyProcessor" in lines[0] and "MllamaForConditionalGeneration" in lines[2]


def test_lora_targets_language_model_only():
    from peft import get_peft_model

    from laviplan.models.tiny_vlm import build_tiny_vlm
    from laviplan.models.vlm import lora_config

    model, _ = build_tiny_vlm(_small("qwen2_vl"))
    peft_model = get_peft_model(model, lora_config(r=4, alpha=8))
    trainable = [n for n, p in peft_model.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n for n in trainable)
    assert all("language_model" in n for n in trainable)
    assert not any("visual" in n for n in trainable)


def test_missing_model_path_is_a_config_error(tmp_path):
    from laviplan.models.vlm import resolve_model_path

    with pytest.raises(ConfigError, match="does not exist"):
        resolve_model_path(str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no config.json"):
        resolve_model_path(str(tmp_path / "empty"))
    assert resolve_model_path("Qwen/Qwen2-VL-2B-Instruct") == "Qwen/Qwen2-VL-2B-Instruct"


def test_cli_model_tiny(tmp_path):
    from typer.testing import CliRunner

    from laviplan.cli import app

    out = tmp_path / "tiny"
    res = CliRunner().invoke(app, ["model", "tiny", "--out", str(out), "--family", "qwen2_5_vl", "hidden_size=32",
                                   "num_layers=1"])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "config.json").read_text())["text_config"]["hidden_size"] == 32
    res = CliRunner().invoke(app, ["model", "tiny", "--out", str(out)])
    assert res.exit_code == 2 and "not empty" in res.output
    res = CliRunner().invoke(app, ["model", "tiny", "--out", str(tmp_path / "x"), "hidden_sise=3"])
    assert res.exit_code == 2 and "hidden_size" in res.output


@pytest.mark.parametrize("family", ["qwen2_vl", "qwen2_5_vl"])
def test_image_min_pixels_upscales_small_images(family):
    """A 112 x 112 picture is 16 merged image tokens by default and 64 with image_min_pixels = 224 x 224
    (upscaled, never past image_max_pixels); a minimum above the maximum is a config error naming both."""
    import numpy as np
    from PIL import Image

    from laviplan.config import ConfigError
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    image = Image.fromarray(np.zeros((112, 112, 3), np.uint8))
    small = dict(family=family, hidden_size=32, num_layers=1, intermediate_size=64)
    tokens = {}
    for name, more in {"default": {}, "upscaled": {"image_min_pixels": 224 * 224, "image_max_pixels": 224 * 224}}.items():
        _, proc = build_tiny_vlm(TinyVLMConfig(**small, **more))
        grid = proc.image_processor(images=[image], return_tensors="pt")["image_grid_thw"][0]
        tokens[name] = int(grid.prod()) // 4  # merge 2 x 2
    assert tokens == {"default": 16, "upscaled": 64}
    with pytest.raises(ConfigError, match="image_min_pixels=50176 is above image_max_pixels=31360"):
        build_tiny_vlm(TinyVLMConfig(**small, image_min_pixels=224 * 224))


@pytest.mark.parametrize("family", ["qwen2_vl", "qwen2_5_vl"])
def test_spatial_merge_size_1_gives_64_tokens_from_64_patches_of_a_112_px_picture(family):
    """At merge 1 a 112 px picture is 8 x 8 patches of 14 px, each one LM token: 64 tokens, as at
    merge 2 upscaled to 224 px (16 x 16 patches, 2 x 2 per token), with a quarter of the patches.
    The model reads it: one forward pass of the chat row gives a logit per token, and another
    picture changes them."""
    import numpy as np
    import torch
    from PIL import Image

    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    small = dict(family=family, hidden_size=32, num_layers=1, intermediate_size=64)
    model, proc = build_tiny_vlm(TinyVLMConfig(**small, spatial_merge_size=1))
    up, proc_up = build_tiny_vlm(TinyVLMConfig(**small, image_min_pixels=224 * 224, image_max_pixels=224 * 224))
    rng = np.random.default_rng(0)
    images = [Image.fromarray(rng.integers(0, 255, (112, 112, 3), dtype=np.uint8)) for _ in range(2)]
    grid = proc.image_processor(images=images[:1], return_tensors="pt")["image_grid_thw"][0].tolist()
    grid_up = proc_up.image_processor(images=images[:1], return_tensors="pt")["image_grid_thw"][0].tolist()
    assert grid == [1, 8, 8] and grid_up == [1, 16, 16]
    msgs = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "Is the light red?"}]}]
    text = proc.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
    logits = []
    for im in images:
        enc = proc(text=[text], images=[im], return_tensors="pt")
        assert int((enc["input_ids"] == model.config.image_token_id).sum()) == 64
        with torch.no_grad():
            logits.append(model(**enc).logits)
    assert logits[0].shape[1] == enc["input_ids"].shape[1] and not torch.allclose(logits[0], logits[1])


def _square_examples():
    from laviplan.data.squares import square_rows
    from laviplan.train.sections import DataSection

    rows = square_rows(DataSection(builder="squares", annotations="squares", options={"n": 2}, images_root=None,
                                   val_annotations=None, split="sft"), 0)
    rows[1]["completion"][0]["content"] = "<think>keep</think><answer>[[1, 2]]</answer>"
    return rows


def _collate(collator, rows):
    return collator([{"prompt": r["prompt"], "completion": [dict(r["completion"][0])], "images": list(r["images"])}
                     for r in rows])


@pytest.mark.parametrize("family", FAMILIES)
def test_sft_target_is_exactly_the_answer_and_the_end_token(family):
    """Decoded, the trained tokens of each row are the completion text plus EOS: no BOS before it
    (mllama's processor adds one to every text), nothing after it (Qwen's template adds a newline)."""
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from laviplan.models.tiny_vlm import build_tiny_vlm
    from laviplan.models.vlm import sft_collator

    _, proc = build_tiny_vlm(_small(family))
    tok, rows = proc.tokenizer, _square_examples()
    inner = DataCollatorForVisionLanguageModeling(proc, completion_only_loss=True)
    expected = [r["completion"][0]["content"] + tok.eos_token for r in rows]
    raw = _collate(inner, rows)
    assert [tok.decode(lab[lab != -100]) for lab in raw["labels"]] != expected  # trl alone trains extra tokens
    batch = _collate(sft_collator(inner, proc, family), rows)
    assert [tok.decode(lab[lab != -100]) for lab in batch["labels"]] == expected
    for b in range(2):  # the kept tokens are the real ones, flushed left, and the row ends at its EOS
        n = int(batch["attention_mask"][b].sum())
        assert batch["attention_mask"][b, :n].all() and int(batch["input_ids"][b, n - 1]) == tok.eos_token_id
        assert (batch["labels"][b, :n] != -100).sum() == len(tok.encode(expected[b], add_special_tokens=False))
    if family == "mllama":
        assert batch["cross_attention_mask"].shape[1] == batch["input_ids"].shape[1]


@pytest.mark.parametrize("family", FAMILIES)
def test_image_probe_scores_the_trained_tokens(family):
    """completion_nll's answer NLL is the mean NLL of exactly the trained tokens (the collator's labels),
    computed here by hand from one forward of the SFT batch."""
    import torch
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from laviplan.eval.image_use import completion_nll
    from laviplan.models.tiny_vlm import build_tiny_vlm
    from laviplan.models.vlm import sft_collator

    model, proc = build_tiny_vlm(_small(family))
    model.eval()
    rows = _square_examples()
    think, answer, whole = completion_nll(model, proc, rows, [r["images"] for r in rows])
    batch = _collate(sft_collator(DataCollatorForVisionLanguageModeling(proc, completion_only_loss=True), proc,
                                  family), rows)
    labels = batch.pop("labels")
    with torch.no_grad():
        logits = model(**batch).logits
    for b in range(2):
        at = (labels[b] != -100).nonzero()[:, 0]
        nll = -logits[b, at - 1].log_softmax(-1).gather(-1, labels[b, at, None])[:, 0]
        n_think = 0 if b == 0 else len(proc.tokenizer.encode("<think>keep</think>", add_special_tokens=False))
        assert answer[b] == pytest.approx(nll[n_think:].mean().item(), abs=1e-5)
        assert whole[b] == pytest.approx(nll.mean().item(), abs=1e-5)
    assert np.isnan(think[0]) and not np.isnan(think[1])


@pytest.mark.parametrize("family", FAMILIES)
def test_image_feature_spread(family):
    """0 when every image is the same picture, clearly above 0 for different pictures; None where a
    family has no merged image tokens to compare (mllama)."""
    from PIL import Image

    from laviplan.eval.image_use import image_feature_spread
    from laviplan.models.tiny_vlm import build_tiny_vlm

    model, proc = build_tiny_vlm(_small(family))
    model.eval()
    rng = np.random.default_rng(0)
    different = [Image.fromarray(rng.integers(0, 255, (56, 56, 3), dtype=np.uint8)) for _ in range(4)]
    spread = image_feature_spread(model, proc, different)
    if family == "mllama":
        assert spread is None
        return
    assert spread > 0.05
    assert image_feature_spread(model, proc, [different[0]] * 4) == pytest.approx(0.0, abs=1e-6)


def test_old_tiny_folders_still_load(tmp_path):
    """A folder built as before (HF's chunked M-RoPE, mllama tile gates closed) loads with its own
    config and trains through the SFT collator. A new Qwen folder gives text the same rotary
    frequencies (theta 10,000) but the width axis the fast ones: at least 0.3 rad per token column
    against 0.0032 (hand-computed: 10000 ** (-1 / 8) and 10000 ** (-5 / 8), head size 16)."""
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.models.vlm import load_processor, load_vlm, sft_collator

    old = {"family": "qwen2_vl", "hidden_size": 64, "num_layers": 2, "intermediate_size": 128,
           "mrope_frequencies": "chunked"}
    build_tiny_vlm(TinyVLMConfig.model_validate(old), tmp_path / "old")
    build_tiny_vlm(TinyVLMConfig.model_validate({**old, "family": "mllama", "tile_gate": 0.0}), tmp_path / "old_mllama")
    build_tiny_vlm(_small("qwen2_vl"), tmp_path / "new")
    for name in ("old", "old_mllama"):
        model, proc = load_vlm(str(tmp_path / name)), load_processor(str(tmp_path / name))
        assert model.config.get_text_config().rope_parameters["rope_type"] == "default"
        batch = _collate(sft_collator(DataCollatorForVisionLanguageModeling(proc, completion_only_loss=True), proc,
                                      model.config.model_type), _square_examples())
        model(**batch).loss.backward()
    gates = [p for n, p in load_vlm(str(tmp_path / "old_mllama")).named_parameters() if n.endswith("embedding.gate")]
    assert len(gates) == 3 and all(float(g.detach()) == 0.0 for g in gates)

    def width_and_all(folder):
        rope = load_vlm(str(folder)).model.language_model.rotary_emb
        t, h, w = rope.mrope_section
        return float(rope.inv_freq[t + h :].max()), sorted(rope.inv_freq.tolist())

    (old_w, old_all), (new_w, new_all) = width_and_all(tmp_path / "old"), width_and_all(tmp_path / "new")
    assert old_w == pytest.approx(10000 ** (-5 / 8)) and new_w == pytest.approx(10000 ** (-1 / 8))
    assert new_all == pytest.approx(old_all)

"""Tiny VLM families: build, save, reload in a fresh offline process, generate; LoRA targets."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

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

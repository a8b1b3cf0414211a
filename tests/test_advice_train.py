"""SIP -> DAG on a tiny advisor: the shared sft/rft trainers with the advice builders and rewards."""

import json

import pytest

from laviplan.config import load_config

pytestmark = pytest.mark.slow  # ~45 s on 2 idle cores: SIP must learn the answer layout first


def test_sip_then_dag_reward_varies_and_params_change(tmp_path):
    import torch
    from safetensors.torch import load_file

    from laviplan.data.advice import ego_status_text, template_qa
    from laviplan.data.scenes import read_scenes
    from laviplan.data.synth.bev import synth_bev
    from laviplan.data.teacher import TeacherConfig, label_scenes
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.train.rft import run_rft
    from laviplan.train.rft_config import RFTConfig
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    bev = tmp_path / "bev"
    synth_bev(bev, n=40, seed=1, image_size=56, progress=False)
    scenes = bev / "scenes.jsonl"
    qa = tmp_path / "qa.jsonl"
    label_scenes([s for s in read_scenes(scenes) if s.split == "train"], TeacherConfig(), qa,
                 lambda s: None, ego_status_text, template_qa=template_qa)
    tiny = tmp_path / "tiny"
    build_tiny_vlm(TinyVLMConfig(seed=0), tiny)
    sip = load_config(SFTRunConfig, "configs/advice/tiny_sip.yaml", [
        f"output_dir={tmp_path / 'sip'}", f"model.name_or_path={tiny}", f"data.annotations={scenes}",
        f"data.options.qa={qa}", "data.options.qa_rows=false", "train.epochs=40", "train.per_device_batch_size=8",
        "train.progress_bar=false",
    ])
    sip_final = run_sft(sip) / "final"
    before = load_file(str(sip_final / "model.safetensors"))

    dag = load_config(RFTConfig, "configs/advice/tiny_dag.yaml", [
        f"output_dir={tmp_path / 'dag'}", f"model.name_or_path={sip_final}", f"data.annotations={scenes}",
        "train.max_steps=4", "train.per_device_batch_size=8", "grpo.num_generations=4", "train.progress_bar=false",
    ])
    run_rft(dag)
    rows = [json.loads(x) for x in (tmp_path / "dag" / "metrics.jsonl").read_text().splitlines()]
    steps = [r for r in rows if "train/loss" in r]
    assert len(steps) == 4
    assert max(r["train/reward_group_std"] for r in steps) > 0  # the BAR/format rewards vary within groups
    assert any("train/rewards/binary_alignment_reward/mean" in r for r in steps)
    after = load_file(str(tmp_path / "dag" / "final" / "model.safetensors"))
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert changed, "DAG did not change any parameter"

"""Log-prob agreement through trl itself: at the first GRPO step the policy's log-probs equal the
ones trl computed at sampling time, with images of unequal sizes in the batch.

With ``steps_per_generation=2`` and one micro-step per optimiser step, trl computes the sampling-time
log-probs (``old_per_token_logps``) in its generation pass, then shuffles the generation batch and
trains on half of it per step, so the training forward sees other batch-mates, other padding and
other image token counts. ``epsilon = epsilon_high = 1e-4`` makes trl's logged clip ratios count
every token whose ratio ``exp(logp - logp_old)`` leaves [1 - 1e-4, 1 + 1e-4] (low: advantage < 0,
high: advantage > 0); the run is repeated with the reward negated, so each token is checked on both
sides. Step 1 (no update yet) must count none; step 2 (after an update at a large learning rate)
must count some, which shows the metric sees a changed policy.
"""

import sys
from pathlib import Path

import pytest

pytest.importorskip("trl")

from laviplan.config import ConfigError  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from prior_defaults import RFT, merged  # noqa: E402


def _tiny(tmp_path, family):
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    folder = tmp_path / family
    build_tiny_vlm(TinyVLMConfig(family=family, hidden_size=64, num_layers=2, intermediate_size=128), folder)
    return folder


def _rft_config(model, out, weight):
    from laviplan.train.rft_config import RFTConfig

    return RFTConfig.model_validate(merged(RFT, {
        "output_dir": str(out),
        "model": {"name_or_path": str(model), "dtype": "float32"},
        "lora": {"enabled": False},
        "data": {"builder": "rft_helpers:mixed_size_rows", "annotations": "squares", "options": {"n": 8}},
        "rewards": [{"name": "rft_helpers:length_reward", "weight": weight}],
        "monitor": {"well_formed": None},
        "train": {"max_steps": 2, "per_device_batch_size": 8, "lr": 0.05, "logging_steps": 1, "save_steps": 100},
        "grpo": {"num_generations": 4, "beta": 0.0, "steps_per_generation": 2, "epsilon": 1e-4,
                 "epsilon_high": 1e-4, "max_completion_length": 8, "temperature": 1.0, "repetition_penalty": 1.0},
    }))


@pytest.mark.parametrize("family", ["qwen2_vl", "qwen2_5_vl"])
def test_first_grpo_step_logprobs_equal_the_sampling_logprobs(tmp_path, family):
    from laviplan.train.rft import run_rft

    model = _tiny(tmp_path, family)
    for weight in (1.0, -1.0):
        res = run_rft(_rft_config(model, tmp_path / f"run{weight}", weight))
        step1, step2 = [h for h in res["trainer"].state.log_history if "clip_ratio/region_mean" in h]
        assert step1["reward_std"] > 0  # the advantages are not all 0, so the clip counts see tokens
        assert step1["clip_ratio/low_mean"] == 0 and step1["clip_ratio/high_mean"] == 0, step1
        assert step2["clip_ratio/region_mean"] > 0, step2


def test_laviplan_rft_refuses_mllama_before_loading(tmp_path):
    from laviplan.train.rft import run_rft

    with pytest.raises(ConfigError, match=r"model.name_or_path: .* is mllama, which trl .* cannot train with GRPO"):
        run_rft(_rft_config(_tiny(tmp_path, "mllama"), tmp_path / "run", 1.0))
    assert not (tmp_path / "run").exists()


def test_trl_grpo_itself_cannot_run_mllama(tmp_path):
    """Why laviplan rft refuses mllama: trl's own GRPOTrainer fails at the first step. When a trl
    upgrade makes this pass, drop GRPO_UNSUPPORTED['mllama'] and add mllama to the test above."""
    from trl import GRPOConfig, GRPOTrainer

    from laviplan.models.vlm import load_processor, load_vlm
    from laviplan.train.rows import rows_to_dataset
    from rft_helpers import length_reward, mixed_size_rows

    model = _tiny(tmp_path, "mllama")
    cfg = _rft_config(model, tmp_path / "run", 1.0)
    args = GRPOConfig(output_dir=str(tmp_path / "trl"), max_steps=1, per_device_train_batch_size=8, num_generations=4,
                      steps_per_generation=2, max_completion_length=4, beta=0.0, report_to="none", use_cpu=True,
                      remove_unused_columns=False, save_strategy="no", disable_tqdm=True,
                      bf16=False)  # trl's default bf16 would set the process-wide accelerate state to bf16
    trainer = GRPOTrainer(model=load_vlm(str(model)), reward_funcs=[length_reward], args=args,
                          train_dataset=rows_to_dataset(mixed_size_rows(cfg.data, 0, with_completion=False)),
                          processing_class=load_processor(str(model)))
    with pytest.raises(TypeError, match="cross_attention_mask"):
        trainer.train()

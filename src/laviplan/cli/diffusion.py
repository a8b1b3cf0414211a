"""``laviplan diffusion pretrain`` and ``laviplan diffusion rft``: the advice-following DiT head."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging

CONFIG_HELP = "YAML config (configs/advice/*_dpretrain.yaml for pretrain, *_drft.yaml for rft)"
OVERRIDES_HELP = "dotted overrides such as train.steps=100 model.d_model=128"


@exits_on_config_error
def pretrain(
    config: Path = typer.Option(..., "--config", "-c", help=CONFIG_HELP),
    overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP),
) -> None:
    """Pretrain the diffusion trajectory head (epsilon-MSE) on expert trajectories of BEV scenes.

    The expert primitive of each scene is the advice it is conditioned on. Writes outputs/diffusion-pretrain/<stamp>_<name>/ (or output_dir) with config.yaml, metrics.jsonl, checkpoints/ and the final head in model/ (config.json + model.safetensors, normaliser included). A killed run continues with resume=true.
    """
    from laviplan.config import load_config
    from laviplan.train.diffusion import run_diffusion_pretrain
    from laviplan.train.diffusion_config import DiffusionPretrainConfig

    setup_logging()
    cfg = load_config(DiffusionPretrainConfig, config, overrides)
    res = run_diffusion_pretrain(cfg)
    typer.echo(json.dumps(res, indent=2))


@exits_on_config_error
def rft(
    config: Path = typer.Option(..., "--config", "-c", help=CONFIG_HELP),
    overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP),
) -> None:
    """Refine a pretrained head by GRPO over stochastic DDIM chains (eta > 0).

    G chains per scene; reward w1 r_align + w2 r_safe + w3 r_smooth (+ w4 pdms); advantages normalised within each group; PPO-clip per denoising step (or REINFORCE); KL and behaviour cloning against the frozen pretrained head (init_from). Writes outputs/diffusion-rft/<stamp>_<name>/ (or output_dir) with the refined head in model/, which samples with eta=0 and the T it was refined with.
    """
    from laviplan.config import load_config
    from laviplan.train.diffusion import run_diffusion_rft
    from laviplan.train.diffusion_config import DiffusionRFTConfig

    setup_logging()
    cfg = load_config(DiffusionRFTConfig, config, overrides)
    res = run_diffusion_rft(cfg)
    typer.echo(json.dumps(res, indent=2))


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["diffusion"].command("pretrain")(pretrain)
    groups["diffusion"].command("rft")(rft)

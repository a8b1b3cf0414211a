"""Training commands over trl: ``laviplan sft`` (and, from the GRPO issue, ``laviplan rft``)."""

from __future__ import annotations

from pathlib import Path

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging


@exits_on_config_error
def sft(
    config: Path = typer.Option(..., "--config", help="YAML recipe, e.g. configs/laviplan/tiny_sft.yaml"),
    overrides: list[str] = typer.Argument(None, help="dotted overrides like train.lr=1e-4 data.max_samples=64"),
) -> None:
    """Supervised fine-tuning of a VLM (trl SFTTrainer) on prompt/completion rows with images.

    Writes outputs/sft/<timestamp>_<name>/ with config.yaml, metrics.jsonl, checkpoint-N/ and
    final/ (adapter or model + processor + README.md). resume=true continues from the last
    checkpoint. Multi-GPU: `accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml
    -m laviplan.cli sft --config ...`; two CPU processes: the same with cpu_2proc.yaml.
    """
    from laviplan.config import load_config
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    setup_logging()
    cfg = load_config(SFTRunConfig, config, overrides or [])
    run_dir = run_sft(cfg)
    typer.echo(f"run dir: {run_dir}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("sft")(sft)

"""``laviplan model tiny``: build a tiny, randomly initialised VLM offline."""

from __future__ import annotations

from pathlib import Path

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging


@exits_on_config_error
def tiny(
    out: Path = typer.Option(Path("models/tiny"), "--out", help="folder to save the model + processor in"),
    family: str = typer.Option(
        "qwen2_vl", "--family", help="model family: qwen2_vl, qwen2_5_vl or mllama (Llama-3.2-Vision)"
    ),
    overrides: list[str] = typer.Argument(
        None, help="size overrides like hidden_size=256 num_layers=4 (see TinyVLMConfig)"
    ),
    force: bool = typer.Option(False, "--force", help="overwrite a non-empty --out folder"),
) -> None:
    """Build a tiny random VLM of a real family with an offline BPE tokenizer and chat template.

    No network, no torchvision. The folder is a normal `save_pretrained` folder that `laviplan sft`,
    `laviplan rft` and `laviplan eval roadwork --model` accept as `model.name_or_path`.
    """
    from laviplan.config import ConfigError, load_config
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm

    setup_logging()
    cfg = load_config(TinyVLMConfig, None, [f"family={family}", *(overrides or [])])
    if out.exists() and any(out.iterdir()) and not force:
        raise ConfigError(f"--out '{out}' is not empty; pass --force to overwrite it")
    model, _ = build_tiny_vlm(cfg, out)
    n = sum(p.numel() for p in model.parameters())
    typer.echo(f"saved tiny {cfg.family} ({n / 1e6:.2f} M parameters) to {out}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["model"].command("tiny")(tiny)

"""Top-level commands: ``env`` and ``demo``."""

from __future__ import annotations

from pathlib import Path

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging


def env() -> None:
    """Print the versions of laviplan, torch, transformers, trl, peft, accelerate and the device."""
    import importlib.metadata as md
    import platform

    import laviplan

    rows = [("laviplan", laviplan.__version__), ("python", platform.python_version())]
    for pkg in ("torch", "transformers", "trl", "peft", "accelerate", "datasets", "numpy"):
        try:
            rows.append((pkg, md.version(pkg)))
        except md.PackageNotFoundError:
            rows.append((pkg, "not installed"))
    try:
        import torch

        if torch.cuda.is_available():
            device = f"cuda ({torch.cuda.device_count()} x {torch.cuda.get_device_name(0)})"
        elif getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            device = "mps"
        else:
            device = f"cpu ({torch.get_num_threads()} threads)"
    except ImportError:
        device = "unknown (torch not installed)"
    rows.append(("device", device))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        typer.echo(f"{k:<{width}}  {v}")


@exits_on_config_error
def demo(
    out: Path = typer.Option(Path("outputs/demo"), "--out", help="folder for the demo's outputs"),
    seed: int = typer.Option(0, help="one seed for data, model init, sampling and order"),
    stage: list[str] = typer.Option(
        None, "--stage", help="run only these stages (repeatable), e.g. --stage rewards; default: all"
    ),
    parallel: bool = typer.Option(
        None, "--parallel/--sequential",
        help="run the laviplan stage in a second process beside the others (default: with 2+ CPU cores)",
    ),
) -> None:
    """Run the whole pipeline on embedded synthetic data, on the CPU, and print the tables.

    Stages: laviplan (synth-road -> tiny VLM -> SFT -> RFT -> eval, the paper's table in miniature),
    rewards, advice (SIP -> DAG of the motion advisor) and planner (the diffusion head). Writes ``<out>/summary.json`` with the machine-readable
    numbers, and PNGs next to it.
    """
    from laviplan.demo import run_demo

    setup_logging()
    run_demo(out, seed=seed, stages=stage or None, parallel=parallel)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("env")(env)
    app.command("demo")(demo)

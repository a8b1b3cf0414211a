"""``laviplan reproduce``: the papers' claims about the training procedure, over seeds, with intervals."""

from __future__ import annotations

from pathlib import Path

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging

DEFAULT_CONFIG = Path("configs/reproduce.yaml")


def _seeds(text: str | None) -> list[int] | None:
    from laviplan.config import ConfigError

    if text is None:
        return None
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(f"--seeds: expected comma-separated integers such as 0,1,2, got {text!r}") from None


@exits_on_config_error
def reproduce(
    config: Path = typer.Option(
        DEFAULT_CONFIG, "--config",
        help="ReproduceConfig YAML; a key it does not give takes the shipped configs/reproduce.yaml's value",
    ),
    seeds: str = typer.Option(None, "--seeds", help="comma-separated run seeds (default: the config's, 5,6,7,8,9: the confirmatory run)"),
    out: Path = typer.Option(Path("outputs/reproduce"), "--out", help="folder for jobs and the report"),
    jobs: int = typer.Option(None, "--jobs", help="jobs in parallel (default: the config's)"),
    report_only: bool = typer.Option(False, "--report-only", help="run no job: rebuild the report from <out>'s results"),
    overrides: list[str] = typer.Argument(None, help="dotted overrides, e.g. planner.rft_steps=50"),
) -> None:
    """Train every system for every seed and report each claim with a 95 % interval.

    Claims: LaViPlan RFT vs SFT + same samples (ADE% / FDE%, Easy / Hard, on common ground and
    penalised); the advisor's DAG-BAR vs DAG-regex, vs SIP + the same DAG-pool rows for the same
    steps and vs SIP (all-match); the planner's RFT vs reference + same steps (PDMS, with the
    advisor's advice). Headline interval: crossed seed x scene t interval (the training
    procedure); each seed's scene bootstrap beside it; guards and the reason in holds_reason; Holm
    over the family. A VLM claim counts only the seeds whose SFT model passes the gate on
    development scenes. Writes ``<out>/reproduce.json``, ``reproduce.md`` and
    ``reproduce_<system>.png``; a re-run reuses finished jobs of the same sizes and code.
    """
    from laviplan.config import load_config
    from laviplan.reproduce import ReproduceConfig, run_reproduce

    setup_logging()
    extra = list(overrides or [])
    parsed = _seeds(seeds)
    if parsed is not None:
        extra.append(f"seeds=[{','.join(map(str, parsed))}]")
    if jobs is not None:
        extra.append(f"jobs={jobs}")
    default_absent = config == DEFAULT_CONFIG and not config.is_file()  # the defaults are the shipped file
    cfg = load_config(ReproduceConfig, None if default_absent else config, extra)
    run_reproduce(cfg, out, report_only=report_only)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("reproduce")(reproduce)

"""Chart commands: ``viz curves`` (any run's ``metrics.jsonl``, several runs overlaid)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from laviplan.cli.common import exits_on_config_error
from laviplan.config import ConfigError


@exits_on_config_error
def viz_curves(
    run_dirs: List[Path] = typer.Argument(..., help="run folders (or metrics.jsonl files); several are overlaid"),
    out: Optional[Path] = typer.Option(None, "--out", help="PNG to write (default: <first run>/curves.png)"),
    pdf: bool = typer.Option(False, "--pdf", help="also write the same figure as PDF beside the PNG"),
    keys: Optional[str] = typer.Option(None, "--keys", help="comma-separated metrics keys, one panel each "
                                       "(default: every reward, KL, loss, accuracy, length, grad-norm, lr, time key)"),
    window: Optional[int] = typer.Option(None, "--window", min=1, help="rolling-mean window in steps "
                                         "(default: a tenth of the run, at most 50)"),
    title: Optional[str] = typer.Option(None, "--title", help="figure title (default: the runs' names)"),
) -> None:
    """Draw training curves: one panel per quantity with its own y-axis and unit, optimiser steps on
    x, the raw series faint with a rolling mean on top, eval points with their 95 % interval where
    logged, KL on its own panel. Several runs overlay in one colour each."""
    from laviplan.viz.plots import plot_runs

    for d in run_dirs:
        p = d / "metrics.jsonl" if d.is_dir() else d
        if not p.is_file():
            raise ConfigError(f"RUN_DIR: no metrics.jsonl at {p}")
    target = out or ((run_dirs[0] if run_dirs[0].is_dir() else run_dirs[0].parent) / "curves.png")
    key_list = [k.strip() for k in keys.split(",") if k.strip()] if keys else None
    try:
        paths = plot_runs(run_dirs, target, pdf=pdf, keys=key_list, window=window, title=title)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    for p in paths:
        typer.echo(f"wrote {p}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["viz"].command("curves")(viz_curves)

"""BEV-scene commands: ``data synth-bev``, ``eval navsim`` and ``viz scenes``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging


@exits_on_config_error
def synth_bev(
    out: Path = typer.Option(..., "--out", help="output folder: scenes.jsonl, images/, summary.json"),
    n: int = typer.Option(2000, "--n", min=1, help="number of scenes"),
    seed: int = typer.Option(0, help="seed; the same seed gives the same scenes"),
    image_size: int = typer.Option(224, "--image-size", min=32, help="BEV raster side in pixels"),
    meters: float = typer.Option(64.0, help="BEV raster side in metres (48 m ahead, 16 m behind)"),
) -> None:
    """Generate procedural BEV scenes (straight roads, curves, 4-way intersections) with agents,
    a rule-based expert trajectory, its motion primitive, BEV raster PNGs and templated QA pairs.

    Writes OUT/scenes.jsonl (the scene schema of DESIGN.md 3.3), OUT/images/<token>.png and
    OUT/summary.json (counts per split, layout and primitive).
    """
    import json

    from laviplan.data.synth.bev import synth_bev as run

    setup_logging()
    summary = run(out, n=n, seed=seed, image_size=image_size, meters=meters)
    typer.echo(json.dumps({k: summary[k] for k in ("n", "splits", "directions", "speeds", "rejected")}))
    typer.echo(f"scenes: {Path(out) / 'scenes.jsonl'}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["data"].command("synth-bev")(synth_bev)

"""ROADWork commands: ``data synth-road``, ``eval roadwork``, ``viz roadwork``."""

from __future__ import annotations

from pathlib import Path

import typer

from laviplan.cli.common import exits_on_config_error, setup_logging


@exits_on_config_error
def synth_road(
    out: Path = typer.Option(..., "--out", help="empty folder to write images/ and annotations/ to"),
    n: int = typer.Option(2000, "--n", help="number of pathway scenes (train + val)"),
    seed: int = typer.Option(0, "--seed", help="dataset seed (scene i draws from rng([seed, i]))"),
    width: int = typer.Option(320, "--width", help="image width in pixels"),
    height: int = typer.Option(192, "--height", help="image height in pixels"),
    val_fraction: float = typer.Option(0.2, "--val-fraction", help="share of scenes in the val file"),
    weather_fraction: float = typer.Option(
        0.15, "--weather-fraction", help="share of scenes drawn with rain, fog, dusk or night"
    ),
    coda_n: int = typer.Option(
        0, "--coda-n", help="also write this many CODA-LM-style OOD scenes under OUT/coda_lm"
    ),
) -> None:
    """Write a synthetic work-zone dataset in the official ROADWork pathways format.

    OUT/images/*.jpg, OUT/annotations/trajectories_{train,val}_equidistant.json, scene tags in
    OUT/scene/annotations/instances_{train,val}_gps_split.json, and OUT/summary.json with the
    Easy/Hard counts. Deterministic per seed; 2,000 scenes take about 15 s on one core.
    """
    from pydantic import ValidationError

    from laviplan.config import ConfigError
    from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset

    setup_logging()
    try:
        cfg = SynthRoadConfig(
            n=n, seed=seed, width=width, height=height, val_fraction=val_fraction,
            weather_fraction=weather_fraction, coda_n=coda_n,
        )
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(f"--{str(err['loc'][0]).replace('_', '-')}: {err['msg']}") from None
    summary = generate_road_dataset(out, cfg)
    typer.echo(
        f"wrote {summary['n']} scenes to {out} (train {summary['train']}, val {summary['val']}; "
        f"easy {summary['easy']}, hard {summary['hard']} at std(x/W) > {summary['hard_threshold']})"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["data"].command("synth-road")(synth_road)

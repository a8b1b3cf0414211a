"""The ``laviplan`` command line (Typer). Parsing and dispatch only: heavy imports (torch,
transformers, trl) happen inside command bodies, so ``laviplan --help`` stays fast."""

from __future__ import annotations

import typer

from laviplan.cli import core

app = typer.Typer(
    name="laviplan",
    help=(
        "Post-training language-guided driving planners.\n\n"
        "LaViPlan: sft -> rft -> eval roadwork.  Driving with Advice: data synth-bev -> advisor "
        "(sft/rft) -> diffusion -> eval navsim.  Start with `laviplan demo`."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

core.register(app)


def main() -> None:
    app()


__all__ = ["app", "main"]

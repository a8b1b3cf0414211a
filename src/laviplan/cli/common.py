"""Shared CLI helpers: config-error handling (exit code 2) and logging set-up."""

from __future__ import annotations

import functools
import logging
import sys
from typing import Callable, TypeVar

import typer

from laviplan.config import ConfigError

F = TypeVar("F", bound=Callable)


def exits_on_config_error(fn: F) -> F:
    """Turn a :class:`ConfigError` into one line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except ConfigError as exc:
            typer.echo(f"config error: {exc}", err=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def setup_logging(level: int = logging.INFO) -> None:
    logging.basicConfig(
        level=level,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )

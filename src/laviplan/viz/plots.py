"""Every chart the library draws, in one place: training curves, confusion matrices, forest plots of
claims and eval summaries (matplotlib, the Agg canvas; no screen, no pyplot global state).

Each ``*_figure`` function returns a :class:`matplotlib.figure.Figure`, so a test or a notebook can
read its axes before anything is written, and :func:`save_figure` writes it (PNG, and a PDF beside it
when asked) atomically. Images stay with OpenCV (:mod:`laviplan.viz.roadwork`,
:mod:`laviplan.viz.scenes`): these are charts, with axes, units and legends.

- :func:`curves_figure`: one panel per quantity of one or more runs' ``metrics.jsonl``, each with its
  own y-axis and unit, a shared x-axis in optimiser steps, the raw series faint with a rolling mean on
  top, KL on its own panel, evaluation points (``eval/...`` keys) as markers with their interval when
  the run logs one (``<key>/ci95`` = ``[lo, hi]``).
- :func:`confusion_figure`: counts and row-normalised shares, rows the expert, columns the prediction.
- :func:`forest_figure`: one row per claim: the headline interval, each seed's difference, zero
  marked, the better side shaded and "holds" written beside the row.
- :func:`bars_figure`: grouped bars of a few summary numbers per model (eval summaries).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

__all__ = [
    "Panel",
    "default_panels",
    "read_run",
    "rolling_mean",
    "curves_figure",
    "plot_runs",
    "write_run_curves",
    "confusion_figure",
    "forest_figure",
    "bars_figure",
    "save_figure",
]

#: A run's series colours, in order (matplotlib's tab10, readable in grey print too).
COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]


class Panel:
    """One panel of a curves figure: the metrics keys it draws, its title and its y-axis unit."""

    __slots__ = ("keys", "title", "unit")

    def __init__(self, keys: Sequence[str], title: str, unit: str):
        self.keys, self.title, self.unit = list(keys), title, unit

    def __repr__(self) -> str:
        return f"Panel({self.keys!r}, {self.title!r}, {self.unit!r})"


# (regex on the key after its "train/" or "eval/" namespace, panel title, unit), in panel order.
# The first pattern a key matches names its panel; keys of one panel share its y-axis.
_QUANTITIES: list[tuple[str, str, str]] = [
    (r"reward", "reward (total)", "reward"),
    (r"rewards/(?P<name>[^/]+)/mean", "reward: {name}", "reward"),
    (r"(align|safe|smooth|pdms|collision_share)", "reward term: {0}", "{unit0}"),
    (r"(reward_group_std|reward_std_in_group)", "reward std within groups", "reward"),
    (r"completions/well_formed", "well-formed completions", "share"),
    (r"kl", "KL to the reference", "nats"),
    (r"loss", "loss", "{loss_unit}"),
    (r"pg_loss", "policy-gradient loss", "loss"),
    (r"bc", "behaviour-cloning loss", "eps MSE"),
    (r"mean_token_accuracy", "token accuracy", "share"),
    (r"entropy", "entropy", "nats / token"),
    (r"completions/mean_length", "completion length", "tokens"),
    (r"clip_frac", "clipped ratio share", "share"),
    (r"grad_norm", "gradient norm (before clipping)", "L2 norm"),
    (r"(learning_rate|lr)", "learning rate", "lr"),
    (r"time/step", "step time", "s"),
]
_UNITS = {"align": "share", "safe": "reward", "smooth": "reward", "pdms": "PDMS (0-1)",
          "collision_share": "share"}
_SKIP = re.compile(r"(^|/)(reward_check|runtime|samples_per_second|steps_per_second|total_flos|loss_mean|"
                   r"num_tokens)(/|$)")


def _quantity(key: str) -> tuple[str, str] | None:
    """``(title, unit)`` of a metrics key, or None for keys no panel shows by default."""
    if "/" not in key or _SKIP.search(key) or key.endswith("/ci95"):
        return None
    ns, rest = key.split("/", 1)
    if ns not in ("train", "eval", "eval_initial"):
        return None
    for pattern, title, unit in _QUANTITIES:
        m = re.fullmatch(pattern, rest)
        if m is None:
            continue
        groups = m.groupdict()
        first = m.group(1) if m.groups() else rest
        title = title.format(first, **groups)
        unit = unit.format(unit0=_UNITS.get(first, ""), loss_unit="eps MSE" if ns != "train" else "loss")
        if ns != "train" and rest == "loss":
            return "validation loss", "eps MSE"
        return title, unit
    return None


def default_panels(rows: Iterable[Mapping[str, Any]], max_panels: int = 12) -> list[Panel]:
    """The panels worth drawing for these metrics rows: one per quantity present, in a fixed order
    (rewards first, then KL, losses, accuracy, lengths, gradient norm, learning rate, time). An
    ``eval/X`` key shares the panel of ``train/X`` (as points over the training curve)."""
    found: dict[str, tuple[int, str, list[str]]] = {}
    order = {title_pat: i for i, (_, title_pat, _) in enumerate(_QUANTITIES)}
    for row in rows:
        for key in row:
            q = _quantity(key)
            if q is None:
                continue
            title, unit = q
            if title not in found:
                rank = next((order[t] for p, t, _ in _QUANTITIES if re.fullmatch(p, key.split("/", 1)[1])), 99)
                found[title] = (rank, unit, [])
            if key not in found[title][2]:
                found[title][2].append(key)
    ranked = sorted(found.items(), key=lambda kv: (kv[1][0], kv[0]))
    return [Panel(sorted(keys, key=lambda k: (not k.startswith("train/"), k)), title, unit)
            for title, (_, unit, keys) in ranked[:max_panels]]


def read_run(run_dir: str | os.PathLike) -> tuple[str, list[dict[str, Any]]]:
    """``(label, rows)`` of a run folder (or a ``metrics.jsonl`` path): the label names the folder
    and, when its ``config.yaml`` has one, the run's ``name``. Lines cut short by a kill are skipped;
    a missing file is a FileNotFoundError that names it."""
    import json

    p = Path(run_dir)
    path = p / "metrics.jsonl" if p.is_dir() else p
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.jsonl in {p}")
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    folder = path.parent
    label = folder.name
    cfg = folder / "config.yaml"
    if cfg.is_file():
        import yaml

        try:
            name = (yaml.safe_load(cfg.read_text(encoding="utf-8")) or {}).get("name")
        except yaml.YAMLError:
            name = None
        if name and name != label:
            label = f"{label} ({name})"
    return label, rows


def rolling_mean(y: Sequence[float], window: int) -> np.ndarray:
    """Centred rolling mean with shrinking windows at the ends (NaNs ignored).

    >>> rolling_mean([0.0, 3.0, 6.0, 9.0], 3).tolist()
    [1.5, 3.0, 6.0, 7.5]
    """
    y = np.asarray(y, dtype=np.float64)
    window = max(1, int(window))
    half = window // 2
    ok = np.isfinite(y)
    vals = np.where(ok, y, 0.0)
    c = np.concatenate([[0.0], np.cumsum(vals)])
    n = np.concatenate([[0], np.cumsum(ok)])
    idx = np.arange(len(y))
    lo, hi = np.clip(idx - half, 0, len(y)), np.clip(idx + (window - half), 0, len(y))
    cnt = n[hi] - n[lo]
    return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)


def _series(rows: Sequence[Mapping[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Steps, values and, where logged, ``(2, n)`` interval bounds of one key (last value per step)."""
    by_step: dict[int, tuple[float, Any]] = {}
    for r in rows:
        v = r.get(key)
        if isinstance(v, (int, float)) and "step" in r:
            by_step[int(r["step"])] = (float(v), r.get(f"{key}/ci95"))
    steps = np.array(sorted(by_step), dtype=np.int64)
    vals = np.array([by_step[s][0] for s in steps], dtype=np.float64)
    cis = [by_step[s][1] for s in steps]
    if any(isinstance(c, (list, tuple)) and len(c) == 2 for c in cis):
        lo = np.array([c[0] if c else np.nan for c in cis], dtype=np.float64)
        hi = np.array([c[1] if c else np.nan for c in cis], dtype=np.float64)
        return steps, vals, np.vstack([vals - lo, hi - vals])
    return steps, vals, None


def curves_figure(runs: Sequence[tuple[str, Sequence[Mapping[str, Any]]]], panels: Sequence[Panel] | None = None,
                  title: str | None = None, window: int | None = None, cols: int = 3):
    """Training curves of one or more runs, one panel per quantity.

    ``runs`` is a list of ``(label, metrics rows)``; ``panels`` defaults to :func:`default_panels`
    over all runs' rows. Training keys are drawn as a faint raw line with a rolling mean on top
    (``window`` steps; default a tenth of the run, between 1 and 50); ``eval/...`` keys as points,
    with error bars where a ``<key>/ci95`` is logged. Several runs overlay in one colour each.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    if not runs:
        raise ValueError("curves_figure needs at least one run")
    panels = list(panels) if panels is not None else default_panels([r for _, rows in runs for r in rows])
    if not panels:
        raise ValueError("no plottable metrics (train/... or eval/... numbers with a step) in: "
                         + ", ".join(label for label, _ in runs))
    multi = len(runs) > 1  # several runs: one colour each, named once in the figure's legend
    ncols = min(cols, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig = Figure(figsize=(4.4 * ncols, 3.0 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    styles = ["-", "--", ":", "-."]
    for ax, panel in zip(axes.flat, panels):
        for r, (label, rows) in enumerate(runs):
            colour = COLOURS[r % len(COLOURS)]
            for k, key in enumerate(panel.keys):
                steps, vals, err = _series(rows, key)
                if not len(steps):
                    continue
                name = key if not multi else f"{label}: {key}"
                if key.startswith("train/"):
                    w = window or min(50, max(1, len(steps) // 10))
                    style = styles[k % len(styles)]
                    if w > 1 and len(steps) > 2:
                        ax.plot(steps, vals, style, color=colour, alpha=0.25, linewidth=0.8)
                        ax.plot(steps, rolling_mean(vals, w), style, color=colour, linewidth=1.6,
                                label=f"{name} (mean of {w})")
                    else:
                        ax.plot(steps, vals, style, color=colour, linewidth=1.4, marker="." if len(steps) < 30 else None,
                                label=name)
                else:
                    if multi and len(steps) > 1:  # dodge the runs' points so their intervals stay apart
                        steps = np.asarray(steps, float) + (r - (len(runs) - 1) / 2) * 0.012 * (max(steps) - min(steps))
                    ax.errorbar(steps, vals, yerr=err, fmt="o", color=colour, markersize=4, capsize=3,
                                markerfacecolor="white" if key.startswith("eval_initial/") else colour,
                                label=name + (" (95 % CI)" if err is not None else ""))
        ax.set_title(panel.title, fontsize=10)
        ax.set_ylabel(panel.unit)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            if not multi:
                ax.legend(fontsize=7, loc="best", framealpha=0.7)
            elif len(panel.keys) > 1:  # the runs are in the figure's legend; here only which key is which style
                proxies = [Line2D([], [], color="0.3", linestyle=styles[k % len(styles)]) for k in range(len(panel.keys))]
                ax.legend(proxies, panel.keys, fontsize=7, loc="best", framealpha=0.7)
    if multi:  # a run is one colour in every panel
        handles = [Line2D([], [], color=COLOURS[r % len(COLOURS)], marker="o", linewidth=1.6) for r in range(len(runs))]
        fig.legend(handles, [label for label, _ in runs], loc="outside lower center", ncols=min(len(runs), 4),
                   fontsize=8, frameon=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("optimiser step")
    for c in range(ncols):  # the bottom visible panel of each column carries the x label
        visible = [axes[r, c] for r in range(nrows) if axes[r, c].get_visible()]
        if visible:
            visible[-1].set_xlabel("optimiser step")
            visible[-1].xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(title or " vs ".join(label for label, _ in runs), fontsize=11)
    return fig


def plot_runs(run_dirs: Sequence[str | os.PathLike], out: str | os.PathLike, pdf: bool = False,
              keys: Sequence[str] | None = None, window: int | None = None, title: str | None = None) -> list[Path]:
    """Draw the curves of one or more run folders into ``out`` (PNG; and PDF beside it with ``pdf``).
    ``keys`` picks metrics keys (one panel each) instead of the default panels."""
    runs = [read_run(d) for d in run_dirs]
    labels = [label for label, _ in runs]
    if len(set(labels)) < len(labels):  # same folder names: say which parent each comes from
        runs = [(f"{Path(d).resolve().parent.name}/{label}", rows) for d, (label, rows) in zip(run_dirs, runs)]
    panels = None
    if keys:
        panels = [Panel([k], *(_quantity(k) or (k, ""))) for k in keys]
    fig = curves_figure(runs, panels, title=title, window=window)
    return save_figure(fig, out, pdf=pdf)


def write_run_curves(run_dir: str | os.PathLike, name: str = "curves.png") -> Path | None:
    """``<run_dir>/curves.png`` from its ``metrics.jsonl``, at the end of a training run. A figure
    that cannot be drawn (no metrics yet, nothing plottable) is logged and skipped: a chart never
    fails a finished run."""
    import logging

    try:
        return plot_runs([run_dir], Path(run_dir) / name)[0]
    except (OSError, ValueError) as exc:
        logging.getLogger(__name__).warning("no training curves for %s: %s", run_dir, exc)
        return None


def confusion_figure(matrix, row_labels: Sequence[str], col_labels: Sequence[str], title: str,
                     row_axis: str = "expert primitive", col_axis: str = "predicted primitive",
                     drop_empty: bool = True):
    """A confusion matrix: each cell's count and its share of the row (colour = share).

    With ``drop_empty`` the rows and columns whose counts are all 0 are left out (the figure says
    how many), so a 20-class matrix with 6 classes in play stays readable.
    """
    from matplotlib.figure import Figure

    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (len(row_labels), len(col_labels)):
        raise ValueError(f"matrix shape {m.shape} does not match {len(row_labels)} row and {len(col_labels)} column labels")
    rows_kept, cols_kept = np.arange(m.shape[0]), np.arange(m.shape[1])
    dropped = ""
    if drop_empty and m.sum() > 0:
        # A class stays as a row and as a column when it is seen or predicted, so the diagonal
        # stays the diagonal; extra columns (e.g. "unparsed") stay when they hold a count.
        k = m.shape[0]
        if m.shape[1] < k:
            raise ValueError(f"a confusion matrix needs at least as many columns as rows, got {m.shape}")
        used = np.flatnonzero((m[:, :k].sum(0) + m.sum(1)) > 0)
        rows_kept = used
        cols_kept = np.concatenate([used, k + np.flatnonzero(m[:, k:].sum(0) > 0)])
        nr = m.shape[0] - len(rows_kept)
        if nr:
            dropped = f"\n({nr} classes neither seen nor predicted left out)"
    sub = m[np.ix_(rows_kept, cols_kept)]
    share = np.divide(sub, sub.sum(1, keepdims=True), out=np.zeros_like(sub), where=sub.sum(1, keepdims=True) > 0)
    fig = Figure(figsize=(1.2 + 0.75 * max(3, len(cols_kept)), 1.6 + 0.55 * max(3, len(rows_kept))), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(sub.shape[0]):
        for j in range(sub.shape[1]):
            if sub[i, j]:
                ax.text(j, i, f"{int(sub[i, j])}\n{100 * share[i, j]:.0f}%", ha="center", va="center", fontsize=7,
                        color="white" if share[i, j] > 0.6 else "black")
    ax.set_xticks(range(len(cols_kept)), [col_labels[j] for j in cols_kept], rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows_kept)), [row_labels[i] for i in rows_kept], fontsize=8)
    ax.set_xlabel(col_axis)
    ax.set_ylabel(row_axis)
    ax.set_title(title + dropped, fontsize=10)
    fig.colorbar(im, ax=ax, label="share of the row", shrink=0.8)
    return fig


def _fmt(v: float) -> str:
    return f"{v:+.3g}"


def forest_figure(claims: Mapping[str, Mapping[str, Any]], labels: Mapping[str, str] | None = None,
                  title: str = "", unit: str = "difference (method - baseline)"):
    """Forest plot: one row per claim.

    Each claim is a mapping with ``better`` ("lower" | "higher"), ``diff``, ``ci95`` ([lo, hi]),
    ``holds``, optionally ``per_seed`` ({seed: {"diff", optional "ci95"}}), ``holds_reason`` and
    ``all_seeds`` (the same claim over every seed, drawn instead when ``diff`` is None, e.g. when a
    gate left no seed). The headline interval is the thick bar, the point its difference, per-seed
    differences the small diamonds (with their own interval as a thin line where given); 0 is the
    dashed line and the better side of it is shaded green.
    """
    from matplotlib.figure import Figure
    from matplotlib.transforms import blended_transform_factory

    labels = labels or {}
    names = list(claims)
    if not names:
        raise ValueError("forest_figure needs at least one claim")
    fig = Figure(figsize=(10.5, 1.0 + 0.75 * len(names)), layout="constrained")
    ax = fig.subplots()
    vals = [0.0]
    drawn = []
    for name in names:
        c = claims[name]
        src, note = c, ""
        if c.get("diff") is None and c.get("all_seeds"):
            src, note = c["all_seeds"], " (no seed passed the gate: every seed shown)"
        drawn.append((src, note))
        for v in (src.get("diff"), *(src.get("ci95") or ())):
            if v is not None and math.isfinite(v):
                vals.append(v)
        for p in (src.get("per_seed") or {}).values():
            for v in (p.get("diff"), *(p.get("ci95") or ())):
                if v is not None and math.isfinite(v):
                    vals.append(v)
    lo, hi = min(vals), max(vals)
    span = (hi - lo) or 1.0
    lo, hi = lo - 0.1 * span, hi + 0.1 * span
    ax.set_xlim(lo, hi)
    ax.set_ylim(len(names) - 0.5, -0.5)
    text_at = blended_transform_factory(ax.transAxes, ax.transData)
    for i, name in enumerate(names):
        c = claims[name]
        src, note = drawn[i]
        better = c.get("better", "lower")
        side = (lo, 0.0) if better == "lower" else (0.0, hi)
        ax.fill_betweenx([i - 0.45, i + 0.45], *side, color="#2ca02c", alpha=0.08, linewidth=0)
        holds = bool(c.get("holds"))
        colour = "#2ca02c" if holds else "#d62728"
        interval = src.get("ci95") if src.get("ci95") and None not in src["ci95"] else None
        if src.get("diff") is not None:
            if interval:
                ax.plot(interval, [i, i], color=colour, linewidth=4, solid_capstyle="butt", alpha=0.8)
            ax.plot([src["diff"]], [i], "o", color=colour, markersize=8, markeredgecolor="black")
        for s, (_, p) in enumerate(sorted((src.get("per_seed") or {}).items(), key=lambda kv: str(kv[0]))):
            y = i + 0.18 + 0.05 * (s % 4)
            if p.get("ci95") and None not in p["ci95"]:
                ax.plot(p["ci95"], [y, y], color="black", linewidth=0.8, alpha=0.6)
            if p.get("diff") is not None:
                ax.plot([p["diff"]], [y], "D", color="black", markersize=4, alpha=0.8,
                        label="each seed's difference" if i == 0 and s == 0 else None)
        verdict = "holds" if holds else "does not hold"
        reason = c.get("holds_reason")
        extra = f": {reason}" if reason and not holds else ""
        summary = "" if src.get("diff") is None else _fmt(src["diff"]) + (
            f" [{_fmt(interval[0])}, {_fmt(interval[1])}]" if interval else " (no interval)")
        ax.text(1.01, i, f"{verdict}{extra}"[:60] + f"\n{summary}{note}"[:70], transform=text_at, va="center",
                fontsize=8, color=colour)
    ax.axvline(0.0, color="black", linestyle="--", linewidth=1)
    ax.set_yticks(range(len(names)), [labels.get(n, n) for n in names], fontsize=8)
    ax.set_xlabel(unit + "; green side = better")
    ax.grid(True, axis="x", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title, fontsize=10)
    return fig


def bars_figure(values: Mapping[str, Mapping[str, float | None]], title: str, ylabel: str,
                metrics: Sequence[str] | None = None):
    """Grouped bars: ``values[model][metric]``; one group per metric, one bar per model, the value
    written on each bar. Missing values are left blank."""
    from matplotlib.figure import Figure

    models = list(values)
    if not models:
        raise ValueError("bars_figure needs at least one model")
    metrics = list(metrics or dict.fromkeys(k for m in models for k in values[m]))
    fig = Figure(figsize=(max(5.0, 1.2 + 0.5 * len(metrics) * len(models)), 3.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(models)
    x = np.arange(len(metrics))
    for j, model in enumerate(models):
        ys = [values[model].get(k) for k in metrics]
        pos = x - 0.4 + width * (j + 0.5)
        hs = [np.nan if y is None else float(y) for y in ys]
        bars = ax.bar(pos, hs, width * 0.95, color=COLOURS[j % len(COLOURS)], label=model)
        for b, y in zip(bars, ys):
            if y is not None and math.isfinite(y):
                ax.annotate(f"{y:.3g}", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center",
                            va="bottom", fontsize=7, xytext=(0, 1), textcoords="offset points")
    ax.set_xticks(x, metrics, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return fig


def save_figure(fig, path: str | os.PathLike, pdf: bool = False, dpi: int = 100) -> list[Path]:
    """Write ``fig`` to ``path`` (PNG) atomically, and to the same name with ``.pdf`` when ``pdf``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for p, fmt in [(path, "png")] + ([(path.with_suffix(".pdf"), "pdf")] if pdf else []):
        tmp = p.with_name(f".{p.name}.tmp")
        fig.savefig(tmp, format=fmt, dpi=dpi)
        os.replace(tmp, p)
        out.append(p)
    return out

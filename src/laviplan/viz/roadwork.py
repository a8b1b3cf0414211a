"""ROADWork trajectories drawn on their images, as PNG grids.

Ground truth is green, predictions magenta; the near end carries a ring. Each tile's caption
gives the id, Easy/Hard, ADE/FDE in % of resolution (or "unparsed") and the description.
"""

from __future__ import annotations

import math
import os
import textwrap
from pathlib import Path
from typing import Sequence

import numpy as np

from laviplan.data.roadwork import RoadworkSample
from laviplan.metrics import HARD_THRESHOLD

__all__ = ["draw_trajectory", "render_tile", "render_grids", "GT_COLOR", "PRED_COLOR"]

GT_COLOR = (80, 220, 60)  # BGR green
PRED_COLOR = (230, 60, 230)  # BGR magenta
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX
_BG = (32, 32, 32)
_TEXT = (235, 235, 235)


def draw_trajectory(
    img: np.ndarray, points: np.ndarray, color, scale: float = 1.0, thickness: int = 2
) -> None:
    """Draw a near-to-far path in place: a dark-outlined polyline, dots, a ring at the near end."""
    import cv2

    pts = np.round(np.asarray(points, dtype=np.float64) * scale * 16).astype(np.int32)
    poly = pts.reshape(-1, 1, 2)
    cv2.polylines(img, [poly], False, (20, 20, 20), thickness + 2, cv2.LINE_AA, 4)
    cv2.polylines(img, [poly], False, color, thickness, cv2.LINE_AA, 4)
    for p in pts:
        cv2.circle(img, (int(p[0]), int(p[1])), 16 * (thickness + 1), color, -1, cv2.LINE_AA, 4)
    cv2.circle(
        img,
        (int(pts[0][0]), int(pts[0][1])),
        16 * (thickness + 4),
        color,
        thickness,
        cv2.LINE_AA,
        4,
    )


def _text(img, text, org, size=0.42, color=_TEXT, weight=1):
    import cv2

    cv2.putText(img, text, org, _FONT, size, color, weight, cv2.LINE_AA)


def render_tile(
    sample: RoadworkSample,
    prediction: np.ndarray | None = None,
    has_prediction: bool = False,
    tile_width: int = 480,
    hard_threshold: float = HARD_THRESHOLD,
    caption_lines: int = 3,
) -> np.ndarray:
    """One BGR tile: the image (resized to ``tile_width``) with the paths and a caption below."""
    import cv2

    from laviplan.metrics import ade_pct, fde_pct

    img = cv2.imread(str(sample.image_path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{sample.id}: cannot read image {sample.image_path}")
    scale = tile_width / img.shape[1]
    img = cv2.resize(
        img,
        (tile_width, int(round(img.shape[0] * scale))),
        interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC,
    )
    # Paths are in pixels of the original image; the file's size is authoritative.
    sx = tile_width / sample.width
    thick = max(1, int(round(tile_width / 240)))
    draw_trajectory(img, sample.trajectory, GT_COLOR, sx, thick)
    ok = prediction is not None and np.shape(prediction) == np.shape(sample.trajectory)
    if ok:
        draw_trajectory(img, prediction, PRED_COLOR, sx, thick)
    line_h = 18
    cap = np.full((line_h * (1 + caption_lines) + 8, tile_width, 3), _BG, np.uint8)
    subset = "Hard" if sample.is_hard(hard_threshold) else "Easy"
    head = f"{sample.id}  {subset}"
    _text(cap, head, (6, 16), 0.45, _TEXT, 1)
    if has_prediction:
        if ok:
            a = float(ade_pct(prediction, sample.trajectory, sample.width, sample.height))
            f = float(fde_pct(prediction, sample.trajectory, sample.width, sample.height))
            score, color = f"ADE {a:.1f}%  FDE {f:.1f}%", _TEXT
        else:
            score, color = "unparsed", (60, 60, 240)
        (w, _), _ = cv2.getTextSize(score, _FONT, 0.45, 1)
        _text(cap, score, (tile_width - w - 6, 16), 0.45, color, 1)
    desc = sample.description or "(no description)"
    chars = max(20, int(tile_width / 6.2))
    wrapped = textwrap.wrap(desc, chars)
    if len(wrapped) > caption_lines:
        wrapped = wrapped[:caption_lines]
        wrapped[-1] = wrapped[-1][: chars - 3].rstrip() + "..."
    for k, line in enumerate(wrapped):
        _text(cap, line, (6, 16 + line_h * (k + 1)), 0.38, (190, 190, 190))
    return np.vstack([img, cap])


def _legend(width: int, with_pred: bool) -> np.ndarray:
    import cv2

    bar = np.full((28, width, 3), (18, 18, 18), np.uint8)
    x = 10
    items = [("ground truth", GT_COLOR)] + ([("prediction", PRED_COLOR)] if with_pred else [])
    for label, color in items:
        cv2.line(bar, (x, 14), (x + 26, 14), color, 3, cv2.LINE_AA)
        _text(bar, label, (x + 34, 19), 0.48)
        x += 34 + cv2.getTextSize(label, _FONT, 0.48, 1)[0][0] + 24
    _text(bar, "ring = near end", (x, 19), 0.42, (170, 170, 170))
    return bar


def _write_png(path: Path, img: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def render_grids(
    samples: Sequence[RoadworkSample],
    out: str | os.PathLike,
    predictions: dict[str, np.ndarray | None] | None = None,
    cols: int = 4,
    rows: int = 3,
    max_images: int = 48,
    tile_width: int = 480,
    order: str = "dataset",
    hard_threshold: float = HARD_THRESHOLD,
) -> list[Path]:
    """Write ``out/roadwork_<k>.png`` grids of ``cols x rows`` tiles; returns the paths.

    ``order``: ``dataset`` (file order), ``worst`` / ``best`` (by ADE %, unparsed first for
    worst), ``hard`` (Hard samples first). With predictions, only predicted samples are drawn.
    """
    from laviplan.metrics import ade_pct

    if order not in ("dataset", "worst", "best", "hard"):
        raise ValueError(f"order must be dataset, worst, best or hard, got {order!r}")
    items = list(samples)
    if predictions is not None:
        items = [s for s in items if s.id in predictions]
    if order in ("worst", "best") and predictions is not None:

        def err(s):
            p = predictions.get(s.id)
            if p is None or np.shape(p) != np.shape(s.trajectory):
                return math.inf
            return float(ade_pct(p, s.trajectory, s.width, s.height))

        items.sort(key=err, reverse=(order == "worst"))
        if order == "best":
            items = [s for s in items if err(s) < math.inf] + [
                s for s in items if err(s) == math.inf
            ]
    elif order == "hard":
        items.sort(key=lambda s: not s.is_hard(hard_threshold))
    items = items[:max_images]
    if not items:
        raise ValueError("nothing to draw: no samples (or none with a prediction)")
    per = cols * rows
    paths = []
    for page in range(math.ceil(len(items) / per)):
        chunk = items[page * per : (page + 1) * per]
        tiles = [
            render_tile(
                s,
                None if predictions is None else predictions.get(s.id),
                predictions is not None,
                tile_width,
                hard_threshold,
            )
            for s in chunk
        ]
        th = max(t.shape[0] for t in tiles)
        gap = 6
        n_rows = math.ceil(len(tiles) / cols)
        ncols = min(cols, len(tiles))
        grid = np.full(
            (n_rows * (th + gap) + gap, ncols * (tile_width + gap) + gap, 3), (18, 18, 18), np.uint8
        )
        for k, t in enumerate(tiles):
            r, c = divmod(k, cols)
            y, x = gap + r * (th + gap), gap + c * (tile_width + gap)
            grid[y : y + t.shape[0], x : x + tile_width] = t
        grid = np.vstack([_legend(grid.shape[1], predictions is not None), grid])
        path = Path(out) / f"roadwork_{page:03d}.png"
        _write_png(path, grid)
        paths.append(path)
    return paths

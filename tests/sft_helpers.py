"""Hand-made ROADWork-like samples and a row builder for the SFT tests (no data package needed)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from PIL import Image


def make_samples(folder, n=8, width=160, height=90, seed=0):
    """``n`` samples: a grey image with a bright curve, and the 20-point curve as the trajectory."""
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    samples = []
    for i in range(n):
        bend = rng.uniform(-40, 40)
        t = np.linspace(0, 1, 20)
        traj = np.stack([width / 2 + bend * t**2, height - 1 - t * height * 0.6], axis=1)
        img = np.full((height, width, 3), 90, np.uint8)
        for x, y in traj.astype(int):
            img[max(0, y - 1): y + 2, max(0, x - 2): x + 3] = 230
        path = folder / f"img_{i}.jpg"
        Image.fromarray(img).save(path)
        samples.append(SimpleNamespace(id=f"s{i}", image_path=str(path), width=width, height=height,
                                       trajectory=traj, description="Cones on the right." if i % 2 else None,
                                       objects=[{"category_id": "Cone"}], scene={}))
    return samples


def rows(data, seed, with_completion=True):
    """A ``data.builder`` for tests: ``data.annotations`` is a folder of generated images."""
    from laviplan.data.prompts import sample_to_row

    n = data.max_samples or 8
    return [sample_to_row(s, data.prompt, with_completion) for s in make_samples(data.annotations, n=n)]

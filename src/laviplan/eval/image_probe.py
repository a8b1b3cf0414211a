"""Does the advisor's picture hold the decision? A small image probe, the image-aware baseline.

:func:`image_probe` trains a small CNN on the advisor's inputs, its image (the scene's ``image``
PNG) and the numbers its prompt states (:func:`prompt_numbers`: speed, acceleration, speed limit,
driving command), to predict the expert primitive of synth-bev (or any scene set with images).
It trains on the train split, keeps the epoch that scores best on the val split and reports the
all-match on the test split, so the three sets are disjoint.

With ``shuffle=True`` every scene is given the image of another scene of its split (val and test:
one fixed permutation; train: a new one every epoch, so no image can be memorised with a label):
the picture then says nothing about its own scene, and the probe can only use the numbers. It should fall back to about what the text-only lookup
(:func:`laviplan.reproduce.baselines.text_only_advice`) scores; the gap between the two runs is
what the picture adds. An advisor that reads its image should get near the probe with true images.

The probe runs on one CPU thread (deterministic for a seed).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from pydantic import Field

from laviplan.config import StrictModel

__all__ = ["prompt_numbers", "image_probe", "ProbeConfig"]

_COMMANDS = ("left", "straight", "right", "unknown")


def prompt_numbers(scene: Any) -> list[float]:
    """The numbers of the advisor prompt (:func:`laviplan.data.advice.ego_status_text`), as it
    prints them: speed and acceleration (0.1), the speed limit (0.1; 0 and a flag when the scene
    has none) and the command one-hot."""
    limit = scene.speed_limit
    cmd = scene.command if scene.command in _COMMANDS else "unknown"
    return [round(scene.ego.speed, 1), round(float(scene.ego.acceleration[0]), 1),
            0.0 if limit is None else round(limit, 1), float(limit is None),
            *[float(cmd == c) for c in _COMMANDS]]


class ProbeConfig(StrictModel):
    """Sizes of the probe."""

    epochs: int = Field(30, gt=0, description="passes over the train split; the val split picks the best")
    batch_size: int = Field(64, gt=0, description="scenes per step")
    lr: float = Field(1e-3, gt=0, description="AdamW learning rate")
    weight_decay: float = Field(1e-4, ge=0, description="AdamW weight decay")
    width: int = Field(16, gt=0, description="channels of the first convolution (then 2x, 4x, 4x)")
    seed: int = Field(0, description="init, data order and the shuffling permutation")


def _network(n_numbers: int, n_classes: int, width: int):
    import torch
    from torch import nn

    class ProbeNet(nn.Module):
        def __init__(self):
            super().__init__()
            w = width
            self.image = nn.Sequential(
                nn.Conv2d(3, w, 5, stride=2, padding=2), nn.ReLU(),
                nn.Conv2d(w, 2 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(2 * w, 4 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(4 * w, 4 * w, 3, stride=2, padding=1), nn.ReLU(),
                nn.AdaptiveAvgPool2d((7, 7)), nn.Flatten(), nn.Linear(4 * w * 49, 128), nn.ReLU(),
            )
            self.numbers = nn.Sequential(nn.Linear(n_numbers, 32), nn.ReLU())
            self.head = nn.Sequential(nn.Linear(160, 128), nn.ReLU(), nn.Linear(128, n_classes))

        def forward(self, image, numbers):
            return self.head(torch.cat([self.image(image), self.numbers(numbers)], dim=1))

    return ProbeNet()


def _split_arrays(scenes: Sequence[Any], root: Path, permutation: np.ndarray | None):
    import cv2

    from laviplan.data.scenes import expert_action

    images = []
    for sc in scenes:
        path = root / sc.image
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(f"scene {sc.token}: image not found or unreadable: {path}")
        images.append(img[..., ::-1].transpose(2, 0, 1))
    images = np.stack(images)
    if permutation is not None:
        images = images[permutation]
    numbers = np.asarray([prompt_numbers(sc) for sc in scenes], dtype=np.float32)
    labels = np.asarray([expert_action(sc).index for sc in scenes], dtype=np.int64)
    return images, numbers, labels


def image_probe(scenes_path: str | Path, shuffle: bool = False, config: ProbeConfig | None = None,
                images_root: str | Path | None = None) -> dict[str, Any]:
    """Train the probe on the train split (``split`` not val/test), select on val, score on test.

    Returns ``{"all_match", "n", "val_all_match", "best_epoch", "shuffled", "config", "seconds"}``;
    ``all_match`` is None (and ``n`` 0) when a split is empty.
    """
    import torch
    import torch.nn.functional as F

    from laviplan.actions import ALL_ACTIONS
    from laviplan.data.scenes import read_scenes

    cfg = config or ProbeConfig()
    t0 = time.perf_counter()
    path = Path(scenes_path)
    root = Path(images_root) if images_root is not None else path.parent
    scenes = read_scenes(path)
    parts = {"train": [s for s in scenes if s.split not in ("val", "test")],
             "val": [s for s in scenes if s.split == "val"],
             "test": [s for s in scenes if s.split == "test"]}
    out = {"all_match": None, "n": len(parts["test"]), "val_all_match": None, "best_epoch": None,
           "shuffled": shuffle, "config": cfg.model_dump()}
    if not all(parts.values()):
        out["n"] = 0
        return out
    rng = np.random.default_rng(cfg.seed)
    data = {k: _split_arrays(v, root, rng.permutation(len(v)) if shuffle else None) for k, v in parts.items()}
    mean = data["train"][1].mean(0)
    std = data["train"][1].std(0) + 1e-6

    def tensors(k):
        img, num, lab = data[k]
        return torch.from_numpy(img), torch.from_numpy((num - mean) / std), torch.from_numpy(lab)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(cfg.seed)
        net = _network(len(mean), len(ALL_ACTIONS), cfg.width)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        train, val, test = tensors("train"), tensors("val"), tensors("test")

        def accuracy(split) -> float:
            net.eval()
            with torch.no_grad():
                hits = 0
                for i in range(0, len(split[2]), 256):
                    logits = net(split[0][i : i + 256].float() / 255.0, split[1][i : i + 256])
                    hits += int((logits.argmax(1) == split[2][i : i + 256]).sum())
            return hits / len(split[2])

        best, best_state = -1.0, None
        gen = torch.Generator().manual_seed(cfg.seed)
        for epoch in range(cfg.epochs):
            net.train()
            order = torch.randperm(len(train[2]), generator=gen)
            images = train[0][torch.randperm(len(train[2]), generator=gen)] if shuffle else train[0]
            for i in range(0, len(order), cfg.batch_size):
                idx = order[i : i + cfg.batch_size]
                loss = F.cross_entropy(net(images[idx].float() / 255.0, train[1][idx]), train[2][idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
            score = accuracy(val)
            if score > best:
                best, best_state, out["best_epoch"] = score, copy.deepcopy(net.state_dict()), epoch + 1
        net.load_state_dict(best_state)
        out.update(all_match=round(accuracy(test), 4), val_all_match=round(best, 4))
    finally:
        torch.set_num_threads(threads)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out

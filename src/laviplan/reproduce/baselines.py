"""The advisor's baselines: what its prompt text alone tells, and what the picture adds.

The advisor's prompt states the ego status (:func:`laviplan.data.advice.ego_status_text`: speed,
acceleration, speed limit, driving command). :func:`text_only_advice` fits the most common expert
primitive of the train scenes per :func:`status_key` (driving command, speed in 2 m/s bins,
acceleration sign with a +-0.3 m/s^2 dead band, speed limit), backing off to (command, speed bin,
speed limit), then to the command, then to the overall majority where a key has fewer than
``MIN_SUPPORT`` train scenes, and scores it on the test scenes by all-match. An advisor that does
not beat it has not shown that it reads its image.

:func:`advisor_baselines` adds the image-aware baseline, :func:`laviplan.eval.image_probe.image_probe`
(a small CNN on the image plus the prompt's numbers) with true and with shuffled images.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

__all__ = ["text_only_advice", "status_key", "advisor_baselines", "MIN_SUPPORT"]

#: Train scenes a key needs before the lookup trusts it (else it backs off to a coarser key).
MIN_SUPPORT = 3


def status_key(scene: Any) -> tuple:
    """(command, round(speed / 2 m/s), acc / dec / keep at +-0.3 m/s^2, speed limit to 0.1 m/s or
    None) of a scene's ego status, as the prompt states it."""
    a = float(scene.ego.acceleration[0])
    limit = getattr(scene, "speed_limit", None)
    return (str(scene.command), int(round(scene.ego.speed / 2.0)), "acc" if a > 0.3 else "dec" if a < -0.3 else "keep",
            None if limit is None else round(float(limit), 1))


def _backoff_keys(scene: Any) -> list[tuple]:
    full = status_key(scene)
    return [full, (full[0], full[1], full[3]), (full[0],)]


def text_only_advice(scenes_path: str | Path) -> dict[str, Any]:
    """``{"all_match", "n", "keys", "majority_share"}`` of the text-only lookup on the test scenes
    (``keys``: the full keys seen in train)."""
    from laviplan.data.scenes import read_scenes

    scenes = read_scenes(scenes_path)
    train = [s for s in scenes if s.split not in ("val", "test")]
    test = [s for s in scenes if s.split == "test"]
    if not train or not test:
        return {"all_match": None, "n": len(test), "keys": 0, "majority_share": None}
    table: dict[tuple, Counter] = defaultdict(Counter)
    for s in train:
        for key in _backoff_keys(s):
            table[key][s.primitive] += 1
    overall = Counter(s.primitive for s in train).most_common(1)[0][0]

    def predict(s: Any) -> str:
        for key in _backoff_keys(s):
            if sum(table[key].values()) >= MIN_SUPPORT:
                return table[key].most_common(1)[0][0]
        return overall

    hits = sum(predict(s) == s.primitive for s in test)
    top = Counter(s.primitive for s in test).most_common(1)[0][1]
    keys = len({status_key(s) for s in train})
    return {"all_match": round(hits / len(test), 4), "n": len(test), "keys": keys,
            "majority_share": round(top / len(test), 4)}


def advisor_baselines(scenes_path: str | Path, probe: bool = True) -> dict[str, Any]:
    """The advisor's baselines on a scene file with images: ``advisor.text_only_lookup`` and, with
    ``probe``, ``advisor.image_probe`` and ``advisor.image_probe_shuffled_images``."""
    out = {"advisor.text_only_lookup": text_only_advice(scenes_path)}
    if probe:
        from laviplan.eval.image_probe import image_probe

        out["advisor.image_probe"] = image_probe(scenes_path)
        out["advisor.image_probe_shuffled_images"] = image_probe(scenes_path, shuffle=True)
    return out

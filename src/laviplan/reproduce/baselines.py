"""Baselines that see no image: what the advisor's prompt text alone already tells.

The advisor's prompt states the ego status (:func:`laviplan.data.advice.ego_status_text`: speed,
acceleration, driving command). :func:`text_only_advice` fits the most common expert primitive of
the train scenes per (driving command, speed in 2 m/s bins, acceleration sign with a +-0.3 m/s^2
dead band) and scores it on the test scenes by all-match. An advisor that does not beat it has not
shown that it reads its image.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

__all__ = ["text_only_advice", "status_key"]


def status_key(scene: Any) -> tuple[str, int, str]:
    """(command, round(speed / 2 m/s), acc / dec / keep at +-0.3 m/s^2) of a scene's ego status."""
    a = float(scene.ego.acceleration[0])
    return (str(scene.command), int(round(scene.ego.speed / 2.0)), "acc" if a > 0.3 else "dec" if a < -0.3 else "keep")


def text_only_advice(scenes_path: str | Path) -> dict[str, Any]:
    """``{"all_match", "n", "keys", "majority_share"}`` of the text-only lookup on the test scenes."""
    from laviplan.data.scenes import read_scenes

    scenes = read_scenes(scenes_path)
    train = [s for s in scenes if s.split not in ("val", "test")]
    test = [s for s in scenes if s.split == "test"]
    if not train or not test:
        return {"all_match": None, "n": len(test), "keys": 0, "majority_share": None}
    table: dict[tuple, Counter] = defaultdict(Counter)
    for s in train:
        table[status_key(s)][s.primitive] += 1
    overall = Counter(s.primitive for s in train).most_common(1)[0][0]
    hits = sum((table[status_key(s)].most_common(1)[0][0] if status_key(s) in table else overall) == s.primitive
               for s in test)
    top = Counter(s.primitive for s in test).most_common(1)[0][1]
    return {"all_match": round(hits / len(test), 4), "n": len(test), "keys": len(table),
            "majority_share": round(top / len(test), 4)}

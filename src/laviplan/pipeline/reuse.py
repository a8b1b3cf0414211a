"""What a demo stage may reuse from an earlier run, and the scene set two stages share.

A stage reuses a folder only when its ``stamp.json`` matches: the seed, the stage's sizes, and the
code version (a hash of laviplan's own source files, so any code change invalidates every earlier
result). It says so when it reuses; otherwise it clears the folder and recomputes. This keeps a
re-run of ``make demo`` honest: no table can mix results of another seed, size or code.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

__all__ = ["code_version", "reusable", "stamp_for", "write_stamp", "shared_scenes"]

@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """A hash of every ``.py`` file of the installed laviplan package (12 hex digits)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def stamp_for(seed: int, sizes: dict[str, Any]) -> dict[str, Any]:
    return {"seed": seed, "sizes": sizes, "code": code_version()}


def reusable(folder: Path, seed: int, sizes: dict[str, Any], what: str) -> bool:
    """True (and a printed notice) if ``folder`` holds a finished result of the same seed, sizes and
    code; otherwise the folder is removed so the caller recomputes from scratch."""
    stamp_file = Path(folder) / "stamp.json"
    if stamp_file.is_file():
        try:
            old = json.loads(stamp_file.read_text())
        except json.JSONDecodeError:
            old = None
        if old == json.loads(json.dumps(stamp_for(seed, sizes))):
            print(f"reusing {what} from an earlier run in {folder} (same seed {seed}, sizes and code {old['code']})")
            return True
    if Path(folder).exists():
        shutil.rmtree(folder)
    return False


def write_stamp(folder: Path, seed: int, sizes: dict[str, Any]) -> None:
    """Mark ``folder`` as a finished result of this seed, these sizes and this code."""
    from laviplan.config import write_json_atomic

    write_json_atomic(Path(folder) / "stamp.json", stamp_for(seed, sizes))


def shared_scenes(out: Path, seed: int, n: int, image_size: int) -> Path:
    """``<out>/scenes/scenes.jsonl``: one synth-bev set of ``n`` scenes (generated unless reusable)."""
    from laviplan.data.synth.bev import synth_bev

    sizes = {"n": n, "image_size": image_size}
    folder = Path(out) / "scenes"
    if not reusable(folder, seed, sizes, "the synth-bev scenes"):
        synth_bev(folder, n=n, seed=seed, image_size=image_size, progress=False)
        write_stamp(folder, seed, sizes)
    return folder / "scenes.jsonl"

"""The measured numbers of ``data_cards/synth_bev.md``, in one run (one torch thread).

    python scripts/synth_bev_card.py --out outputs/synth_bev_card

1. ``--n-card`` scenes (seed 0, 224 px, the card's command): the generator's summary (primitives,
   lane changes, labels the pose-only reading would give otherwise, rejected draws) and the PDM
   score of the built-in planners (expert, constant velocity, stop);
2. ``--n-probe`` scenes (seed 0, 112 px, the set of ``laviplan reproduce``): the advisor's
   baselines on its test split, the text-only lookup and the image probe with true and shuffled
   images;
3. ``--n-epdms`` drives with one follow-up frame each (seed 0, 64 px: the scores read no image):
   ``eval navsim --metric epdms`` (and v1.1 PDMS) of the built-in planners, the EC pair count, and
   the rules the expert breaks before the human filter forgives them (``epdms_expert_raw``: the
   frames where a sub-score of the expert, scored alone, is below 1). ``--only-epdms`` runs this
   part alone.

Writes ``<out>/card.json`` (``<out>/card_epdms.json`` with ``--only-epdms``) and prints it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("outputs/synth_bev_card"))
    ap.add_argument("--n-card", type=int, default=2000)
    ap.add_argument("--n-probe", type=int, default=3000)
    ap.add_argument("--n-epdms", type=int, default=300)
    ap.add_argument("--only-epdms", action="store_true")
    args = ap.parse_args()
    if args.only_epdms:
        out = {"epdms": epdms_baselines(args.out / "epdms", args.n_epdms)}
        (args.out / "card_epdms.json").write_text(json.dumps(out, indent=1))
        print(json.dumps(out, indent=1))
        return

    import torch

    torch.set_num_threads(1)
    from laviplan.data.synth.bev import synth_bev
    from laviplan.eval.planner import evaluate_planners
    from laviplan.reproduce.baselines import advisor_baselines

    out: dict = {}
    t0 = time.perf_counter()
    card = synth_bev(args.out / "card", n=args.n_card, seed=0, image_size=224, progress=False)
    out["card"] = {"summary": card, "generate_s": round(time.perf_counter() - t0, 1)}
    planners = evaluate_planners(args.out / "card" / "scenes.jsonl", ["expert", "constant_velocity", "stop"])
    out["card"]["pdms"] = {name: {k: round(100 * m[k], 1) for k in ("nc", "dac", "ttc", "c", "ep", "pdms")}
                           for name, m in planners.items()}
    t0 = time.perf_counter()
    probe = synth_bev(args.out / "probe", n=args.n_probe, seed=0, image_size=112, progress=False)
    out["probe"] = {"summary": probe, "generate_s": round(time.perf_counter() - t0, 1),
                    "baselines": advisor_baselines(args.out / "probe" / "scenes.jsonl")}
    out["epdms"] = epdms_baselines(args.out / "epdms", args.n_epdms)
    (args.out / "card.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


def epdms_baselines(folder: Path, n: int) -> dict:
    """EPDMS and PDMS of the built-in planners on ``n`` drives of two frames (seed 0)."""
    from collections import Counter

    from laviplan.data.scenes import read_scenes
    from laviplan.data.synth.bev import synth_bev
    from laviplan.eval.navsim import EPDMS_KEYS, PLANNERS, evaluate_navsim
    from laviplan.metrics.pdm import score_scenes

    t0 = time.perf_counter()
    summary = synth_bev(folder, n=n, seed=0, image_size=64, progress=False, follow_up_frames=1)
    out: dict = {"summary": {k: summary[k] for k in ("n", "frames", "rejected", "drives_ended_early")},
                 "generate_s": round(time.perf_counter() - t0, 1), "planners": {}}
    for planner in PLANNERS:
        v2 = evaluate_navsim(folder / "scenes.jsonl", planner=planner, metric="epdms")
        v1 = evaluate_navsim(folder / "scenes.jsonl", planner=planner, metric="pdms")
        out["planners"][planner] = {k: round(100 * v2[k], 1) for k in EPDMS_KEYS} | {"pdms_v1.1": round(100 * v1["pdms"], 1)}
        out["ec_count"] = v2["ec_count"]
    scenes = read_scenes(folder / "scenes.jsonl")
    raw = score_scenes(scenes, [s.expert_array[None] for s in scenes], version="v2", human_filter=False)
    broken: Counter = Counter()
    for s, r in zip(scenes, raw):
        for key in ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc"):
            broken[f"{key} ({'follow-up' if s.prev_token else 'first'} frames)"] += bool(r[key][0] < 1.0)
    out["epdms_expert_raw"] = {k: v for k, v in broken.items() if v}
    return out


if __name__ == "__main__":
    main()

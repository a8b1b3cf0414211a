"""The measured numbers of ``data_cards/synth_bev.md``, in one run (one torch thread).

    python scripts/synth_bev_card.py --out outputs/synth_bev_card

1. ``--n-card`` scenes (seed 0, 224 px, the card's command): the generator's summary (primitives,
   lane changes, labels the pose-only reading would give otherwise, rejected draws) and the PDM
   score of the built-in planners (expert, constant velocity, stop);
2. ``--n-probe`` scenes (seed 0, 112 px, the set of ``laviplan reproduce``): the advisor's
   baselines on its test split, the text-only lookup and the image probe with true and shuffled
   images.

Writes ``<out>/card.json`` and prints it.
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
    args = ap.parse_args()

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
    (args.out / "card.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

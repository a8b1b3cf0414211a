"""Does a trained VLM use its image? Teacher-forced completion NLL with the true images vs the
images of other samples (rolled by --roll), split into the <think> and <answer> parts
(:mod:`laviplan.eval.image_use`).

    python scripts/probe_image_use.py --model outputs/sft/<run>/final \
        --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road

This script scores the dataset's true completions: their reasoning already names the manoeuvre,
so the answer part can hide image use that the reasoning carries. `laviplan reproduce` runs the
same probe on the model's own greedy completions, whole, as its gate's first criterion.
"""

from __future__ import annotations

import argparse
import json

from laviplan.data.prompts import sample_to_row
from laviplan.data.roadwork import load_roadwork
from laviplan.eval.generate import prompt_config_for
from laviplan.eval.image_use import image_use


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a saved model folder (an sft final/)")
    ap.add_argument("--data", required=True, help="ROADWork-format annotations JSON")
    ap.add_argument("--images-root", default=None)
    ap.add_argument("--n", type=int, default=48, help="samples to score")
    ap.add_argument("--roll", type=int, default=7, help="pair sample i with the image of sample i+roll")
    args = ap.parse_args()
    cfg = prompt_config_for(args.model)
    samples = load_roadwork(args.data, images_root=args.images_root)[: args.n]
    rows = [sample_to_row(s, cfg) for s in samples]
    print(json.dumps(image_use(args.model, rows, roll=args.roll), indent=2))


if __name__ == "__main__":
    main()

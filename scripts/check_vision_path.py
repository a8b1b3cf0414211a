"""The vision-path check of every tiny family: steps until 90 % held-out accuracy on the square task.

For each family, `laviplan model tiny --family F` (its defaults) is trained through `laviplan sft`
with `configs/laviplan/tiny_squares_sft.yaml` (tiny_sft's optimiser): quadrant for 400 steps,
colour for 100, the held-out accuracy measured every 25 steps, and at the end with the held-out
images shuffled (chance: 25 %). About a minute of one core per family and task.

    python scripts/check_vision_path.py [--families qwen2_vl,mllama] [--tasks quadrant] [--out DIR] \
        [rope_theta=10000 ...]   # TinyVLMConfig overrides, e.g. to measure an older default
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[1] / "configs" / "laviplan" / "tiny_squares_sft.yaml"
STEPS = {"quadrant": 400, "colour": 100}


def main() -> None:
    from laviplan.config import load_config
    from laviplan.eval.squares import run_square_check
    from laviplan.models.tiny_vlm import TINY_FAMILIES, TinyVLMConfig, build_tiny_vlm
    from laviplan.train.sft_config import SFTRunConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default=",".join(TINY_FAMILIES))
    ap.add_argument("--tasks", default="quadrant,colour")
    ap.add_argument("--out", default=None, help="folder for the models and runs (default: a temporary one)")
    ap.add_argument("--every", type=int, default=25, help="measure the held-out accuracy every N steps")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("overrides", nargs="*", help="TinyVLMConfig overrides, key=value")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="vision-path-"))
    results = []
    for family in args.families.split(","):
        model = out / family / "model"
        build_tiny_vlm(load_config(TinyVLMConfig, None, [f"family={family}", *args.overrides]), model)
        for task in args.tasks.split(","):
            cfg = load_config(SFTRunConfig, RECIPE, [
                f"model.name_or_path={model}", f"output_dir={out / family / task}", f"data.options.task={task}",
                f"train.max_steps={STEPS[task]}", f"threads={args.threads}"])
            r = run_square_check(cfg, every=args.every)
            results.append({"family": family, **{k: v for k, v in r.items() if k != "run_dir"}})
            print(json.dumps(results[-1]), flush=True)
    (out / "vision_path.json").write_text(json.dumps(results, indent=2))
    print("\n| family | task | steps to 90 % held-out | final | shuffled images | wall s | CPU s |\n|---|---|---|---|---|---|---|")
    for r in results:
        steps = r["steps_to_threshold"] if r["steps_to_threshold"] is not None else f"> {STEPS[r['task']]}"
        print(f"| {r['family']} | {r['task']} | {steps} | {r['accuracy']:.2f} | {r['accuracy_shuffled']:.2f} | "
              f"{r['seconds']:.0f} | {r['cpu_seconds']:.0f} |")
    print(f"\n{out / 'vision_path.json'}")


if __name__ == "__main__":
    main()

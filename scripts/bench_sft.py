"""Benchmark the tiny SFT recipe on this machine.

Prints samples/s and peak RSS of ``laviplan sft`` (trl SFTTrainer) on the tiny recipe, and splits
one step into data collation (processor: image resize + patches, chat template, tokenisation)
versus forward/backward/optimizer, measured by a hand-written loop over the same batches. The
same-run baseline ratio is trainer time per step / hand-loop time per step (trl + Trainer
overhead; 1.0 = none).

    python scripts/bench_sft.py                       # needs data/synth_road + models/tiny, or
    python scripts/bench_sft.py --synth               # builds both in a temp folder first
    python scripts/bench_sft.py --steps 30 --threads 1
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs/laviplan/tiny_sft.yaml"))
    ap.add_argument("--steps", type=int, default=20, help="optimizer steps per measurement")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--synth", action="store_true", help="build synthetic data + tiny model in a temp dir")
    args = ap.parse_args()

    import torch
    from trl.trainer.sft_trainer import DataCollatorForVisionLanguageModeling

    from laviplan.config import load_config
    from laviplan.models.tiny_vlm import build_tiny_vlm
    from laviplan.models.vlm import load_processor, load_vlm
    from laviplan.train.rows import build_dataset
    from laviplan.train.sft import run_sft
    from laviplan.train.sft_config import SFTRunConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    overrides_threads = [f"threads={args.threads}"] if args.threads else []  # else the trainer picks its own
    tmp = Path(tempfile.mkdtemp(prefix="bench_sft_"))
    overrides = [f"output_dir={tmp / 'run'}", "train.progress_bar=false", "train.save_steps=100000",
                 "train.logging_steps=1000", *overrides_threads]
    if args.synth:
        from laviplan.data.synth.road import SynthRoadConfig, generate_road_dataset

        generate_road_dataset(tmp / "road", SynthRoadConfig(n=300, seed=0), progress=False)
        build_tiny_vlm(None, tmp / "model")
        overrides += [f"model.name_or_path={tmp / 'model'}",
                      f"data.annotations={tmp / 'road/annotations/trajectories_train_equidistant.json'}",
                      f"data.val_annotations={tmp / 'road/annotations/trajectories_val_equidistant.json'}",
                      f"data.images_root={tmp / 'road'}"]
    cfg = load_config(SFTRunConfig, args.config, overrides)
    bs = cfg.train.per_device_batch_size
    n_rows = bs * args.steps
    cfg.data.max_samples = n_rows

    # 1. hand loop: collation vs forward/backward/step on the same batches
    ds = build_dataset(cfg.data, cfg.seed)
    proc = load_processor(cfg.model.name_or_path)
    model = load_vlm(cfg.model.name_or_path, dtype=cfg.model.dtype)
    model.train()
    collator = DataCollatorForVisionLanguageModeling(proc, completion_only_loss=True)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.lr)
    t_fetch = t_collate = t_model = 0.0
    tokens = 0
    for step in range(args.steps + 1):  # step 0 is warm-up, not timed
        t0 = time.perf_counter()
        rows = [ds[i % len(ds)] for i in range(step * bs, step * bs + bs)]
        t1 = time.perf_counter()
        batch = collator(rows)
        t2 = time.perf_counter()
        loss = model(**batch).loss
        loss.backward()
        opt.step()
        opt.zero_grad()
        t3 = time.perf_counter()
        if step:
            t_fetch += t1 - t0
            t_collate += t2 - t1
            t_model += t3 - t2
            tokens += int(batch["attention_mask"].sum())
    loop_step = (t_fetch + t_collate + t_model) / args.steps

    # 2. the real recipe: laviplan sft (trl SFTTrainer), same rows and batch size
    cfg.train.max_steps = args.steps
    t0 = time.perf_counter()
    run_sft(cfg)
    trainer_total = time.perf_counter() - t0
    metrics = __import__("json").loads((tmp / "run" / "metrics.json").read_text())
    train_s = metrics.get("train/runtime", metrics["train/seconds"])
    trainer_step = train_s / args.steps

    print(f"tiny SFT bench: {args.steps} steps x batch {bs}, torch threads {torch.get_num_threads()}")
    print(f"  hand loop      : {bs / loop_step:7.2f} samples/s  ({loop_step * 1000:.0f} ms/step, "
          f"{tokens / args.steps / bs:.0f} tokens/sample)")
    share = lambda t: 100 * t / (t_fetch + t_collate + t_model)  # noqa: E731
    print(f"    data fetch (decode jpg): {share(t_fetch):5.1f} %")
    print(f"    collation (processor)  : {share(t_collate):5.1f} %")
    print(f"    forward/backward/step  : {share(t_model):5.1f} %")
    print(f"  laviplan sft   : {bs / trainer_step:7.2f} samples/s  ({trainer_step * 1000:.0f} ms/step; "
          f"whole command incl. load + save {trainer_total:.1f} s)")
    print(f"  ratio trainer/hand-loop step time: {trainer_step / loop_step:.2f}")
    print(f"  peak RSS: {peak_rss_mb():.0f} MB")
    est = 2000 / (bs / trainer_step)
    print(f"  => one 2,000-sample epoch: about {est / 60:.1f} min")


if __name__ == "__main__":
    main()

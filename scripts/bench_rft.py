"""Benchmark: seconds per GRPO step of ``laviplan rft`` vs bare ``trl.GRPOTrainer``, same run.

Both trainers get the same tiny model folder, the same prompt rows, the same rewards (format +
planning), the same GRPOConfig and the same seed, so they generate the same completions. Ours adds
the reward monitor (timing, group std, well-formed share), the step timer (a wrapped ``generate``),
the JSONL metrics callback and the tag check. Runs alternate (ours, bare, ours, bare, ...) so that a
shared machine's load hits both alike; the figure is the median of trl's own ``step_time`` over the
steps after the first of each run. The target is a ratio within 1.05.

    python scripts/bench_rft.py [--steps 6] [--repeats 2] [--max-completion-length 128]
    python scripts/bench_rft.py --settings 1,4    # steps per generation: the old setting vs the new

``--settings A,B`` instead compares ``laviplan rft`` with ``grpo.steps_per_generation`` A against B
(same prompts per step, same completions per prompt, same seed): one generation batch then
serves B optimiser steps, so ``generate`` sees B times the rows per call. Printed: CPU seconds per
optimiser step of each and their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6, help="GRPO steps per run")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each trainer (alternating)")
    ap.add_argument("--max-completion-length", type=int, default=128, help="tokens per completion")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--settings", default=None, help="A,B: compare grpo.steps_per_generation A against B")
    ap.add_argument("--b-overrides", default="", help="with --settings: more dotted overrides for arm B only, "
                    "space-separated (e.g. 'model.attn_implementation=eager train.precision=bf16')")
    args = ap.parse_args()

    import torch
    from trl import GRPOConfig, GRPOTrainer

    from laviplan.config import load_config
    from laviplan.models.tiny_vlm import TinyVLMConfig, build_tiny_vlm
    from laviplan.models.vlm import load_processor, load_vlm
    from laviplan.rewards import format_reward, planning_reward
    from laviplan.train.rft import run_rft
    from laviplan.train.rft_config import RFTConfig
    from laviplan.train.trl_glue import trainer_args

    torch.set_num_threads(args.threads)

    from transformers import TrainerCallback

    class CpuClock(TrainerCallback):
        """Process CPU seconds per optimiser step (less sensitive than wall time to a shared CPU),
        over the steps after the first ``skip`` (warm-up)."""

        def __init__(self, skip: int = 1):
            self.skip = skip

        def on_train_begin(self, *a, **k):
            self.t0, self.s0 = time.process_time(), None

        def on_step_begin(self, a, state, *rest, **k):
            if state.global_step == self.skip and self.s0 is None:
                self.s0 = time.process_time()

        def on_train_end(self, a, state, *rest, **k):
            self.per_step = (time.process_time() - self.s0) / max(1, state.global_step - self.skip)

    tmp = Path(tempfile.mkdtemp(prefix="bench_rft_"))
    model_dir = tmp / "tiny"
    build_tiny_vlm(TinyVLMConfig(hidden_size=64, num_layers=2, intermediate_size=128), model_dir)

    def cfg_for(run: str, *more: str, steps: int | None = None) -> RFTConfig:
        return load_config(RFTConfig, None, [
            f"model.name_or_path={model_dir}", "data.builder=sft_helpers:rows", f"data.annotations={tmp / 'img'}",
            "data.split=all", "data.max_samples=16", "train.per_device_batch_size=8", "train.lr=1e-4",
            f"train.max_steps={steps or args.steps}", "train.save_steps=100000", "train.progress_bar=false",
            "grpo.num_generations=4", f"grpo.max_completion_length={args.max_completion_length}",
            "grpo.temperature=1.0", "grpo.repetition_penalty=1.0", f"output_dir={tmp / run}",
            f"threads={args.threads}",  # the run would otherwise pick its own count
            # the fields without a default, and the defaults this benchmark was measured with
            "name=rft", "data.images_root=null", "data.val_annotations=null", "data.options={}",
            "rewards=[{name: format}, {name: planning}]", "monitor.well_formed={name: format}", "grpo.top_p=0.95",
            "model.dtype=auto", "train.precision=auto", "train.save_total_limit=2", "grpo.steps_per_generation=null",
            *more,
        ])

    def step_times(trainer) -> list[float]:
        return [h["step_time"] for h in trainer.state.log_history if "step_time" in h][1:]

    def lengths(trainer) -> list[float]:
        return [h["completions/mean_length"] for h in trainer.state.log_history if "completions/mean_length" in h][1:]

    cpu = {"ours": [], "bare": []}

    def ours(i: int):
        clock = CpuClock()
        res = run_rft(cfg_for(f"ours{i}"), extra_callbacks=[clock])
        cpu["ours"].append(clock.per_step)
        trainer = res["trainer"]
        timer = next(c for c in trainer.callback_handler.callbacks if type(c).__name__ == "StepTimer")
        return step_times(trainer), timer.history[1:], lengths(trainer)

    def bare(i: int):
        cfg = cfg_for(f"bare{i}")
        from laviplan.train.rows import build_dataset

        ds = build_dataset(cfg.data, cfg.seed, with_completion=False)
        targs = trainer_args(GRPOConfig, tmp / f"bare{i}", cfg.train, cfg.model, cfg.seed, **cfg.grpo.trl_kwargs())
        clock = CpuClock()
        trainer = GRPOTrainer(model=load_vlm(str(model_dir), dtype="float32"), reward_funcs=[format_reward, planning_reward],
                              args=targs, train_dataset=ds, processing_class=load_processor(str(model_dir)),
                              callbacks=[clock])
        trainer.train()
        cpu["bare"].append(clock.per_step)
        return step_times(trainer), None, lengths(trainer)

    if args.settings:
        compare_settings(args, cfg_for, CpuClock, run_rft)
        return

    results = {"ours": [], "bare": []}
    tokens = {"ours": [], "bare": []}
    splits = []
    t0 = time.perf_counter()
    for i in range(args.repeats):
        o, split, lo = ours(i)
        results["ours"] += o
        tokens["ours"] += lo
        splits += split
        b, _, lb = bare(i)
        results["bare"] += b
        tokens["bare"] += lb
    med = {k: statistics.median(v) for k, v in results.items()}
    split_med = {k: statistics.median(h[k] for h in splits) for k in splits[0]}
    ratio = med["ours"] / med["bare"]
    print(f"GRPO step, tiny model, 2 prompts x G=4, {args.max_completion_length} completion tokens, "
          f"{args.steps} steps x {args.repeats} runs each, {args.threads} torch thread(s)")
    print(f"  laviplan rft (ours)  : {med['ours']:.3f} s/step (median of {len(results['ours'])})")
    print(f"  bare trl.GRPOTrainer : {med['bare']:.3f} s/step (median of {len(results['bare'])})")
    print(f"  ratio ours / bare    : {ratio:.3f}  (target <= 1.05)")
    cpu_ratio = statistics.median(cpu["ours"]) / statistics.median(cpu["bare"])
    print(f"  CPU s/step ours {statistics.median(cpu['ours']):.3f} / bare {statistics.median(cpu['bare']):.3f}"
          f" = {cpu_ratio:.3f}  (process CPU time: robust to other processes' load)")
    print(f"  mean completion length: ours {statistics.mean(tokens['ours']):.1f}, "
          f"bare {statistics.mean(tokens['bare']):.1f} tokens (same seed: the work should match)")
    print("  our step split (median s): " + ", ".join(f"{k.split('/')[1]} {v:.3f}" for k, v in split_med.items()))
    print(json.dumps({"ours_s_per_step": med["ours"], "bare_s_per_step": med["bare"], "ratio": round(ratio, 4), "cpu_ratio": round(cpu_ratio, 4),
                      "split": split_med, "mean_length": {k: statistics.mean(v) for k, v in tokens.items()}, "wall_s": round(time.perf_counter() - t0, 1)}))


def compare_settings(args, cfg_for, clock_cls, run_rft) -> None:
    """CPU seconds per optimiser step of ``laviplan rft`` under two ``steps_per_generation`` values,
    alternating runs so that the machine's load hits both alike. Each arm is timed over whole
    generation cycles: ``L = lcm(A, B)`` warm-up steps (one cycle of the larger setting: the first
    ``generate`` call and its steps), then ``max(--steps, L)`` rounded up to a multiple of ``L``, so
    that both arms pay for the same number of generated completions per timed step."""
    import math

    a, b = (int(x) for x in args.settings.split(","))
    cycle = math.lcm(a, b)
    timed = cycle * math.ceil(max(args.steps, cycle) / cycle)
    cpu: dict[int, list[float]] = {a: [], b: []}
    lengths: dict[int, list[float]] = {a: [], b: []}
    more = {a: [], b: args.b_overrides.split()}
    for i in range(args.repeats):
        for spg in (a, b):
            clock = clock_cls(skip=cycle)
            res = run_rft(cfg_for(f"spg{spg}_{i}", f"grpo.steps_per_generation={spg}", *more[spg],
                                  steps=cycle + timed), extra_callbacks=[clock])
            cpu[spg].append(clock.per_step)
            lengths[spg] += [h["completions/mean_length"] for h in res["trainer"].state.log_history
                             if "completions/mean_length" in h]
    med = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"GRPO step, tiny model, 2 prompts x G=4 per optimiser step, {args.max_completion_length} completion "
          f"tokens, {timed} timed steps after {cycle} warm-up steps x {args.repeats} runs each, "
          f"{args.threads} torch thread(s)")
    for spg in (a, b):
        print(f"  steps_per_generation {spg}{' ' + ' '.join(more[spg]) if more[spg] else ''}: {med[spg]:.3f} CPU "
              f"s/step ({8 * spg} completions per generate call; mean completion length "
              f"{statistics.mean(lengths[spg]):.1f})")
    print(f"  speed-up {a} -> {b}: {med[a] / med[b]:.2f}x per optimiser step")


if __name__ == "__main__":
    main()

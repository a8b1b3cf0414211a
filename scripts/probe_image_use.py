"""Does a trained VLM use its image? Teacher-forced completion NLL with the true images vs the
images of other samples (rolled by --roll), split into the <think> and <answer> parts.

    python scripts/probe_image_use.py --model outputs/sft/<run>/final \
        --data data/synth_road/annotations/trajectories_val_equidistant.json --images-root data/synth_road

A model that reads the image has a clearly lower NLL with the true images. The tiny random VLMs
trained for minutes on the CPU show a gap of only 0.02-0.06 nats per <think> token and none on the
answer: they learn the format and the text prior, not the image.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from PIL import Image

from laviplan.data.prompts import sample_to_row
from laviplan.data.roadwork import load_roadwork
from laviplan.eval.generate import _prompt_texts, load_for_generation, prompt_config_for


def completion_nll(model, proc, rows, images, batch_size=8):
    """Mean per-token NLL of each row's completion, split at ``<answer>``: (think, answer) lists."""
    tok = proc.tokenizer
    think, answer = [], []
    for i in range(0, len(rows), batch_size):
        batch, ims = rows[i : i + batch_size], images[i : i + batch_size]
        prompts, _ = _prompt_texts(batch, proc)
        completions = [r["completion"][0]["content"] + tok.eos_token for r in batch]
        kw = dict(images=ims, return_tensors="pt", padding=True, padding_side="right", add_special_tokens=False)
        prompt_len = proc(text=prompts, **kw)["attention_mask"].sum(1)
        full = proc(text=[p + c for p, c in zip(prompts, completions)], **kw)
        with torch.no_grad():
            logp = model(**full).logits[:, :-1].float().log_softmax(-1)
        nll = -logp.gather(-1, full["input_ids"][:, 1:, None])[..., 0]
        for j, c in enumerate(completions):
            start, end = int(prompt_len[j]), int(full["attention_mask"][j].sum())
            n_think = len(tok.encode(c.split("<answer>")[0], add_special_tokens=False))
            seq = nll[j, start - 1 : end - 1]
            think.append(seq[:n_think].mean().item() if n_think else float("nan"))
            answer.append(seq[n_think:].mean().item())
    return think, answer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a saved model folder (an sft final/)")
    ap.add_argument("--data", required=True, help="ROADWork-format annotations JSON")
    ap.add_argument("--images-root", default=None)
    ap.add_argument("--n", type=int, default=48, help="samples to score")
    ap.add_argument("--roll", type=int, default=7, help="pair sample i with the image of sample i+roll")
    args = ap.parse_args()
    model, proc = load_for_generation(args.model, device="cpu")
    cfg = prompt_config_for(args.model)
    samples = load_roadwork(args.data, images_root=args.images_root)[: args.n]
    rows = [sample_to_row(s, cfg) for s in samples]
    images = [[Image.open(p).convert("RGB") for p in r["images"]] for r in rows]
    rolled = images[args.roll :] + images[: args.roll]
    for name, ims in (("true images", images), ("rolled images", rolled)):
        think, answer = completion_nll(model, proc, rows, ims)
        print(f"{name:>14}: think NLL {np.nanmean(think):.4f}  answer NLL {np.mean(answer):.4f}  (n={len(rows)})")


if __name__ == "__main__":
    main()

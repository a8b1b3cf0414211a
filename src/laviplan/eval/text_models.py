"""Optional model-based reasoning metrics: BERTScore and NLI entailment against the ground truth.

The LaViPlan paper reports both for the ``<think>`` text against the ground-truth description
(BERTScore 0.748 -> 0.712, NLI entailment 44.8 % -> 37.7 % from SFT to RFT). They need models, which
this library never downloads: give local Hugging Face folders (``--bertscore-model``,
``--nli-model`` of ``laviplan eval roadwork``). Without them the metrics are skipped with a message
(:data:`SKIPPED`).

* BERTScore F1 (Zhang et al.): contextual token embeddings of candidate and reference (last hidden
  layer by default, no IDF weighting, no baseline rescaling); precision / recall are the mean of
  each token's best cosine match in the other text; F1 is their harmonic mean.
* NLI: a sequence-classification model with an ``entailment`` label in ``config.id2label``;
  premise = ground-truth description, hypothesis = the reasoning. ``entailment_rate`` is the share
  of pairs whose most likely label is entailment; ``entailment_prob`` its mean probability.
"""

from __future__ import annotations

from typing import Any, Sequence

__all__ = ["SKIPPED", "bertscore_f1", "nli_entailment", "reasoning_model_metrics"]

SKIPPED = (
    "BERTScore / NLI skipped: give local model folders with --bertscore-model DIR and/or "
    "--nli-model DIR (nothing is downloaded)"
)


def _load(path: str, kind: str):
    from transformers import AutoModel, AutoModelForSequenceClassification, AutoTokenizer

    from laviplan.config import ConfigError

    try:
        tok = AutoTokenizer.from_pretrained(path)
        cls = AutoModel if kind == "embed" else AutoModelForSequenceClassification
        model = cls.from_pretrained(path).eval()
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot load the {'BERTScore' if kind == 'embed' else 'NLI'} model '{path}': {exc}") from None
    return tok, model


def bertscore_f1(candidates: Sequence[str], references: Sequence[str], model_path: str, batch_size: int = 16,
                 layer: int = -1) -> list[float]:
    """BERTScore F1 of each candidate against its reference (see the module docstring)."""
    import torch

    tok, model = _load(model_path, "embed")

    def embed(texts: list[str]) -> list[torch.Tensor]:
        out = []
        for i in range(0, len(texts), batch_size):
            enc = tok(texts[i : i + batch_size], return_tensors="pt", padding=True, truncation=True)
            with torch.no_grad():
                hidden = model(**enc, output_hidden_states=True).hidden_states[layer]
            for h, m in zip(hidden, enc["attention_mask"]):
                v = h[m.bool()]
                out.append(torch.nn.functional.normalize(v, dim=-1))
        return out

    cands, refs = embed(list(candidates)), embed(list(references))
    scores = []
    for c, r in zip(cands, refs):
        sim = c @ r.T
        p, rc = sim.max(dim=1).values.mean().item(), sim.max(dim=0).values.mean().item()
        scores.append(2 * p * rc / (p + rc) if p + rc > 0 else 0.0)
    return scores


def nli_entailment(premises: Sequence[str], hypotheses: Sequence[str], model_path: str,
                   batch_size: int = 16) -> list[tuple[bool, float]]:
    """``(entailed, p_entailment)`` per pair, from a model with an ``entailment`` label."""
    import torch

    from laviplan.config import ConfigError

    tok, model = _load(model_path, "nli")
    labels = {str(v).lower(): int(k) for k, v in model.config.id2label.items()}
    if "entailment" not in labels:
        raise ConfigError(f"NLI model '{model_path}': config.id2label has no 'entailment' label ({sorted(labels)})")
    ent = labels["entailment"]
    out = []
    for i in range(0, len(premises), batch_size):
        enc = tok(list(premises[i : i + batch_size]), list(hypotheses[i : i + batch_size]), return_tensors="pt",
                  padding=True, truncation=True)
        with torch.no_grad():
            probs = model(**enc).logits.softmax(-1)
        out += [(bool(p.argmax().item() == ent), float(p[ent])) for p in probs]
    return out


def reasoning_model_metrics(samples: Sequence[Any], completions: dict[str, str], bertscore_model: str | None = None,
                            nli_model: str | None = None) -> dict[str, Any]:
    """BERTScore / NLI of each completion's reasoning against its sample's description.

    Samples without a description are left out (``n``). Returns ``{"skipped": SKIPPED}`` when no
    model is given.
    """
    from laviplan.answers import think_text

    if not bertscore_model and not nli_model:
        return {"skipped": SKIPPED}
    pairs = [(completions[s.id], s.description) for s in samples
             if s.id in completions and s.description and s.description.strip().lower() != "no description"]
    hyps = [think_text(c) for c, _ in pairs]
    refs = [d for _, d in pairs]
    out: dict[str, Any] = {"n": len(pairs)}
    if not pairs:
        return out
    if bertscore_model:
        f1 = bertscore_f1(hyps, refs, bertscore_model)
        out["bertscore_f1"] = sum(f1) / len(f1)
    if nli_model:
        res = nli_entailment(refs, hyps, nli_model)
        out["entailment_rate"] = sum(e for e, _ in res) / len(res)
        out["entailment_prob"] = sum(p for _, p in res) / len(res)
    return out

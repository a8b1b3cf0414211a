"""Claims from the per-seed results: ``reproduce.json``, ``reproduce.md`` and one PNG per system.

A claim pairs a baseline arm ``a`` with the method ``b`` on the same test scenes of each seed and
is summarised by :func:`laviplan.metrics.bootstrap.paired_bootstrap`. Which scenes pair:

- LaViPlan (ADE% / FDE%, Easy / Hard; lower is better): the test scenes of the subset on which
  both arms' answers parsed (each arm's parse rate is in the diagnostics);
- the advisor (all-match, higher is better): every test scene; an unparsed answer counts as wrong;
- the planner (PDMS, higher is better): every test scene, with the advisor's advice.

A VLM claim uses only the seeds whose SFT model passed the gate (:mod:`laviplan.reproduce.gate`);
the same claim over every seed is kept under ``all_seeds``, so a failed gate never hides a number.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from laviplan.metrics.bootstrap import paired_bootstrap

__all__ = ["CLAIMS", "CONTEXT", "build_claims", "build_context", "format_markdown", "draw_system"]

#: claim -> (system, baseline arm, method arm, per-scene value, subset, better)
CLAIMS: dict[str, tuple[str, str, str, str, str | None, str]] = {
    "laviplan.ade_easy": ("laviplan", "sft_same_samples", "rft", "ade_pct", "easy", "lower"),
    "laviplan.ade_hard": ("laviplan", "sft_same_samples", "rft", "ade_pct", "hard", "lower"),
    "laviplan.fde_easy": ("laviplan", "sft_same_samples", "rft", "fde_pct", "easy", "lower"),
    "laviplan.fde_hard": ("laviplan", "sft_same_samples", "rft", "fde_pct", "hard", "lower"),
    "advisor.bar_vs_regex": ("advisor", "dag_regex", "dag_bar", "match", None, "higher"),
    "advisor.bar_vs_sip": ("advisor", "sip", "dag_bar", "match", None, "higher"),
    "planner.rft_vs_same_steps": ("planner", "reference_same_steps", "rft", "pdms", None, "higher"),
}

#: Context, not claims: each arm against its common starting point (every seed, gate ignored), so
#: a reader can tell a method that improves from a baseline arm that degrades.
CONTEXT: dict[str, tuple[str, str, str, str, str | None, str]] = {
    "laviplan.rft_vs_sft.ade_easy": ("laviplan", "sft", "rft", "ade_pct", "easy", "lower"),
    "laviplan.rft_vs_sft.ade_hard": ("laviplan", "sft", "rft", "ade_pct", "hard", "lower"),
    "laviplan.same_samples_vs_sft.ade_easy": ("laviplan", "sft", "sft_same_samples", "ade_pct", "easy", "lower"),
    "laviplan.same_samples_vs_sft.ade_hard": ("laviplan", "sft", "sft_same_samples", "ade_pct", "hard", "lower"),
    "laviplan.rft_vs_sft.fde_easy": ("laviplan", "sft", "rft", "fde_pct", "easy", "lower"),
    "laviplan.rft_vs_sft.fde_hard": ("laviplan", "sft", "rft", "fde_pct", "hard", "lower"),
    "laviplan.same_samples_vs_sft.fde_easy": ("laviplan", "sft", "sft_same_samples", "fde_pct", "easy", "lower"),
    "laviplan.same_samples_vs_sft.fde_hard": ("laviplan", "sft", "sft_same_samples", "fde_pct", "hard", "lower"),
    "advisor.regex_vs_sip": ("advisor", "sip", "dag_regex", "match", None, "higher"),
    "planner.rft_vs_reference": ("planner", "reference", "rft", "pdms", None, "higher"),
    "planner.same_steps_vs_reference": ("planner", "reference", "reference_same_steps", "pdms", None, "higher"),
}

LABELS = {
    "laviplan.ade_easy": "LaViPlan: RFT vs SFT + same samples, ADE % (Easy)",
    "laviplan.ade_hard": "LaViPlan: RFT vs SFT + same samples, ADE % (Hard)",
    "laviplan.fde_easy": "LaViPlan: RFT vs SFT + same samples, FDE % (Easy)",
    "laviplan.fde_hard": "LaViPlan: RFT vs SFT + same samples, FDE % (Hard)",
    "advisor.bar_vs_regex": "Advisor: DAG-BAR vs DAG-regex, all-match",
    "advisor.bar_vs_sip": "Advisor: DAG-BAR vs SIP, all-match",
    "planner.rft_vs_same_steps": "Planner: RFT vs reference + same steps (BC only), PDMS",
    "laviplan.rft_vs_sft.ade_easy": "LaViPlan: RFT vs SFT, ADE % (Easy)",
    "laviplan.rft_vs_sft.ade_hard": "LaViPlan: RFT vs SFT, ADE % (Hard)",
    "laviplan.same_samples_vs_sft.ade_easy": "LaViPlan: SFT + same samples vs SFT, ADE % (Easy)",
    "laviplan.same_samples_vs_sft.ade_hard": "LaViPlan: SFT + same samples vs SFT, ADE % (Hard)",
    "laviplan.rft_vs_sft.fde_easy": "LaViPlan: RFT vs SFT, FDE % (Easy)",
    "laviplan.rft_vs_sft.fde_hard": "LaViPlan: RFT vs SFT, FDE % (Hard)",
    "laviplan.same_samples_vs_sft.fde_easy": "LaViPlan: SFT + same samples vs SFT, FDE % (Easy)",
    "laviplan.same_samples_vs_sft.fde_hard": "LaViPlan: SFT + same samples vs SFT, FDE % (Hard)",
    "advisor.regex_vs_sip": "Advisor: DAG-regex vs SIP, all-match",
    "planner.rft_vs_reference": "Planner: RFT vs reference, PDMS",
    "planner.same_steps_vs_reference": "Planner: reference + same steps vs reference, PDMS",
}


def _pairs(result: dict[str, Any], a: str, b: str, key: str, subset: str | None) -> tuple[list[float], list[float]]:
    rows_a = {r["id"]: r for r in result["scenes"][a]}
    xs, ys = [], []
    for rb in result["scenes"][b]:
        ra = rows_a.get(rb["id"])
        if ra is None or (subset is not None and rb.get("subset") != subset):
            continue
        if ra.get(key) is None or rb.get(key) is None:  # an unparsed LaViPlan answer: not common ground
            continue
        xs.append(float(ra[key]))
        ys.append(float(rb[key]))
    return xs, ys


def build_claims(results: dict[str, dict[int, dict[str, Any]]], n_boot: int = 10_000) -> dict[str, Any]:
    """``{claim: {...paired bootstrap..., "seeds", "gate_failed_seeds", "all_seeds"}}`` for every
    claim whose system has results (``results[system][seed]``)."""
    claims: dict[str, Any] = {}
    for name, (system, a, b, key, subset, better) in CLAIMS.items():
        per_seed = results.get(system) or {}
        if not per_seed:
            continue
        pairs = {s: _pairs(r, a, b, key, subset) for s, r in sorted(per_seed.items())}
        gated = [s for s, r in sorted(per_seed.items()) if r.get("gate") is None or r["gate"]["passed"]]
        claim = paired_bootstrap({s: pairs[s] for s in gated}, better, n_boot=n_boot)
        claim.update({"seeds": gated, "gate_failed_seeds": [s for s in sorted(per_seed) if s not in gated],
                      "arms": [a, b], "value": key, "subset": subset})
        if claim["gate_failed_seeds"]:
            claim["all_seeds"] = paired_bootstrap(pairs, better, n_boot=n_boot)
        claims[name] = claim
    return claims


def build_context(results: dict[str, dict[int, dict[str, Any]]], n_boot: int = 10_000) -> dict[str, Any]:
    """:data:`CONTEXT` comparisons over every seed (no gate), like claims but never claimed."""
    out: dict[str, Any] = {}
    for name, (system, a, b, key, subset, better) in CONTEXT.items():
        per_seed = results.get(system) or {}
        if per_seed:
            pairs = {s: _pairs(r, a, b, key, subset) for s, r in sorted(per_seed.items())}
            out[name] = {**paired_bootstrap(pairs, better, n_boot=n_boot), "arms": [a, b], "value": key,
                         "subset": subset, "seeds": sorted(per_seed)}
    return out


def _num(v: Any, pct: bool = False) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.1f}" if pct else f"{v:.3f}"


def _cells(c: dict[str, Any], pct: bool) -> str:
    """``better | a | b | diff | 95% CI | n`` of one paired-bootstrap result."""
    lo, hi = c["ci95"]
    ci = "-" if lo is None else f"[{_num(lo, pct)}, {_num(hi, pct)}]"
    return f"{c['better']} | {_num(c['a'], pct)} | {_num(c['b'], pct)} | {_num(c['diff'], pct)} | {ci} | {c['n']}"


def format_markdown(report: dict[str, Any]) -> str:
    """The claims table (and the gate's numbers per seed) as Markdown."""
    lines = [
        f"Seeds {report['seeds']}; paired bootstrap over test scenes within seeds ({report['n_boot']} draws); "
        "a = baseline arm, b = method, diff = b - a.",
        "",
        "| Claim | better | a | b | diff | 95% CI | n | holds | seeds used |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, c in report["claims"].items():
        pct = c["value"] in ("match", "pdms")
        failed = f"; gate failed: {', '.join(map(str, c['gate_failed_seeds']))}" if c["gate_failed_seeds"] else ""
        lines.append(f"| {LABELS[name]} | {_cells(c, pct)} | {'yes' if c['holds'] else 'no'} | "
                     f"{', '.join(map(str, c['seeds'])) or 'none'}{failed} |")
        if "all_seeds" in c:
            a = c["all_seeds"]
            lines.append(f"| (same, every seed, gate ignored) | {_cells(a, pct)} | {'yes' if a['holds'] else 'no'} | all |")
    if report.get("context"):
        lines += ["", "Context (not claims; every seed, gate ignored): each arm against its starting point.", "",
                  "| Comparison | better | a | b | diff | 95% CI | n |", "|---|---|---|---|---|---|---|"]
        for name, c in report["context"].items():
            lines.append(f"| {LABELS[name]} | {_cells(c, c['value'] in ('match', 'pdms'))} |")
    lines += ["", "All-match and PDMS in %; ADE / FDE in % of resolution.", "",
              "Gate of each SFT model (answer-NLL gap shuffled - true images, 95% CI, teacher-forced after the true "
              "reasoning; the reasoning tokens' gap for context; distinct answered classes / classes with 5% support; "
              "accuracy / majority share):", "",
              "| System | seed | answer NLL gap | CI | reasoning NLL gap | distinct / classes | accuracy | majority | passed |",
              "|---|---|---|---|---|---|---|---|---|"]
    for system, seeds in report["gate"].items():
        for seed, g in seeds.items():
            im, cl = g["image_use"], g["classes"]
            think = (None if im.get("think_nll_true") is None or im.get("think_nll_shuffled") is None
                     else im["think_nll_shuffled"] - im["think_nll_true"])
            lines.append(f"| {system} | {seed} | {im['gap']:.4f} | [{im['gap_ci95'][0]:.4f}, {im['gap_ci95'][1]:.4f}] | "
                         f"{_f(think, 4)} | "
                         f"{cl['n_distinct']} / {cl['n_classes']} | {cl['accuracy']:.3f} | {cl['majority_share']:.3f} | "
                         f"{'yes' if g['passed'] else 'no'} |")
    baselines = report.get("baselines") or {}
    text_only = baselines.get("advisor.text_only_lookup")
    if text_only and text_only.get("all_match") is not None:
        lines += ["", f"Advisor baseline without the image: the train scenes' most common primitive per (driving "
                  f"command, speed in 2 m/s bins, acceleration sign at +-0.3 m/s^2, speed limit), all of it in the "
                  f"prompt's text, scores {100 * text_only['all_match']:.1f}% all-match on the {text_only['n']} test "
                  f"scenes ({text_only['keys']} keys; majority class {100 * text_only['majority_share']:.1f}%)."]
    probe, shuffled = baselines.get("advisor.image_probe"), baselines.get("advisor.image_probe_shuffled_images")
    if probe and shuffled and probe.get("all_match") is not None:
        lines += ["", f"Advisor baseline with the image: a small CNN on the advisor image plus the prompt's numbers, "
                  f"trained on the train scenes (epoch chosen on val), scores {100 * probe['all_match']:.1f}% "
                  f"all-match on the test scenes; with the images shuffled within each split "
                  f"{100 * shuffled['all_match']:.1f}%. What the picture holds of the decision is the gap."]
    lines += diagnosis_lines(report)
    return "\n".join(lines) + "\n"


def _get(d: dict[str, Any] | None, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _f(v: Any, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def diagnosis_lines(report: dict[str, Any]) -> list[str]:
    """Per system and seed: the reward's spread within GRPO groups, the KL, distinct answers and
    whether the starting policy ever samples a better answer than its greedy one."""
    diag = report.get("diagnostics") or {}
    lines: list[str] = []
    if diag.get("laviplan"):
        lines += ["", "LaViPlan RFT diagnosis per seed (reward std within groups; KL last / max; distinct answer "
                  "manoeuvres SFT / SFT + same / RFT on the test scenes; the SFT policy's samples: share of prompts "
                  "with a sample better than greedy, mean best-of-G ADE% vs greedy ADE%; parse rates):", "",
                  "| seed | reward std | KL last / max | distinct | better sample | best-of-G vs greedy ADE% | parse SFT / same / RFT |",
                  "|---|---|---|---|---|---|---|"]
        for seed, d in diag["laviplan"].items():
            da, pr, sm = d.get("distinct_answers", {}), d.get("parse_rate", {}), d.get("sft_sampling") or {}
            lines.append(f"| {seed} | {_f(d.get('reward_group_std_mean'))} | {_f(d.get('kl_last'), 4)} / {_f(d.get('kl_max'), 4)} | "
                         f"{da.get('sft')} / {da.get('sft_same_samples')} / {da.get('rft')} | "
                         f"{_f(sm.get('share_with_a_better_sample'))} | {_f(sm.get('best_of_g_ade_pct'), 2)} vs "
                         f"{_f(sm.get('greedy_ade_pct'), 2)} | " + " / ".join(_f(pr.get(k)) for k in ("sft", "sft_same_samples", "rft")) + " |")
    if diag.get("advisor"):
        lines += ["", "Advisor DAG diagnosis per seed (DAG-BAR / DAG-regex: reward std within groups, share of groups "
                  "with zero std, mean KL; distinct primitives SIP / regex / BAR on the test scenes; the SIP policy's "
                  "samples: greedy accuracy, pass@G, share of greedy-wrong prompts where a sample is right):", "",
                  "| seed | reward std | zero-std groups | KL | distinct | greedy / pass@G | wrong but sampled right |",
                  "|---|---|---|---|---|---|---|"]
        for seed, d in diag["advisor"].items():
            bar, rgx, da, sm = _get(d, "dag", "dag_bar"), _get(d, "dag", "dag_regex"), d.get("distinct_answers", {}), d.get("sip_sampling") or {}
            lines.append(f"| {seed} | {_f(_get(bar, 'reward_group_std_mean'))} / {_f(_get(rgx, 'reward_group_std_mean'))} | "
                         f"{_f(_get(bar, 'frac_reward_zero_std_mean'))} / {_f(_get(rgx, 'frac_reward_zero_std_mean'))} | "
                         f"{_f(_get(bar, 'kl_mean'), 4)} / {_f(_get(rgx, 'kl_mean'), 4)} | "
                         f"{da.get('sip')} / {da.get('dag_regex')} / {da.get('dag_bar')} | "
                         f"{_f(sm.get('greedy_accuracy'))} / {_f(sm.get('pass_at_g'))} | {_f(sm.get('greedy_wrong_but_sampled_right'))} |")
    if diag.get("planner"):
        lines += ["", "Planner GRPO diagnosis per seed:", "",
                  "| seed | reward std in group | KL final | train reward first -> last | train collision share |",
                  "|---|---|---|---|---|"]
        for seed, d in diag["planner"].items():
            lines.append(f"| {seed} | {_f(d.get('reward_std_in_group'))} | {_f(d.get('kl_final'))} | "
                         f"{_f(d.get('train_reward_first'))} -> {_f(d.get('train_reward_last'))} | "
                         f"{_f(d.get('train_collision_share_mean'))} |")
    return lines


def draw_system(report: dict[str, Any], system: str, path: Path) -> Path | None:
    """One forest plot per system (:func:`laviplan.viz.plots.forest_figure`): each claim's headline
    interval and difference, each seed's difference, 0 marked, the better side shaded, "holds"
    written beside the row."""
    from laviplan.viz.plots import forest_figure, save_figure

    claims = {k: c for k, c in report["claims"].items() if k.startswith(system + ".")}
    if not claims:
        return None
    unit = {"laviplan": "difference in % of resolution (RFT - baseline arm)",
            "advisor": "difference in all-match share (method - baseline arm)",
            "planner": "difference in PDMS, 0-1 (method - baseline arm)"}.get(system, "difference (method - baseline)")
    labels = {k: LABELS.get(k, k).split(": ", 1)[-1] for k in claims}
    fig = forest_figure(claims, labels, title=f"{system}: claims over seeds {report.get('seeds')}", unit=unit)
    save_figure(fig, path)
    return path

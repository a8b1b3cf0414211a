"""Claims from the per-seed results: ``reproduce.json``, ``reproduce.md`` and one PNG per system.

A claim is about the training procedure: every seed trains a baseline arm ``a`` and a method ``b``
and scores both on the same test scenes; :func:`laviplan.metrics.inference.procedure_claim` turns
the ``(seed, scene)`` table of paired differences into the headline interval (crossed seed x
scene, it counts seed variance and the scenes the seeds share), each seed's own scene-bootstrap
interval, the pooled scene interval of these trained models (``scene_ci95``) and the guards.
Which scenes pair:

- LaViPlan (ADE% / FDE%, Easy / Hard; lower is better): on common ground, the test scenes on
  which both arms' answers parsed in every seed used; and, penalised, every test scene with an
  unparsed answer replaced by the straight-ahead baseline path
  (:func:`laviplan.eval.roadwork.straight_baseline`). The claim holds only if both variants hold;
- the advisor (all-match, 0/1, higher is better): every test scene; an unparsed answer is wrong;
- the planner (PDMS, higher is better): every test scene, with the advisor's advice.

The gate (:mod:`laviplan.reproduce.gate`, on development scenes): a VLM claim uses only the seeds
whose SFT model passed it (a seed without a gate record counts as failed), and holds only if its
method arm passes criteria 2 and 3 on the same dev scenes in every seed it uses. The same claim
over every seed is kept under ``all_seeds``, so a failed gate never hides a number. The planner's
claims state their advisor's gate per seed. Each system names one primary claim
(``ReproduceConfig.primary``). Holm's adjusted p-value decides ``holds`` with the other guards:
the primary claims are adjusted over the primaries, every other (secondary) claim over all claims.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from laviplan.metrics.inference import ALPHA, MIN_SEEDS, holm_adjust, procedure_claim
from laviplan.reproduce.claims import CLAIMS, CONTEXT, PRIMARY, Claim

__all__ = ["Claim", "CLAIMS", "CONTEXT", "GATED", "build_claims", "build_context", "planner_trends", "format_markdown",
           "draw_system"]

#: Systems whose SFT model has a gate.
GATED = ("laviplan", "advisor")
#: The equal-budget control arms: a claim against one needs ``arms.equal`` (when a seed records it).
CONTROLS = ("sft_same_samples", "sip_same_steps", "reference_same_steps")


def _budgets(arms: dict[str, Any]) -> str:
    return "; ".join(f"{arm}: " + ", ".join(f"{k} {v}" for k, v in b.items()) for arm, b in arms.items()
                     if isinstance(b, dict))


def _pairs(result: dict[str, Any], a: str, b: str, key: str, subset: str | None,
           cap: float | None = None) -> tuple[list[str], list[float], list[float]]:
    """Scene ids and the two arms' values of the scenes where both have ``key`` (a LaViPlan value
    is None when the answer did not parse: not common ground), each value at most ``cap``."""
    rows_a = {r["id"]: r for r in result["scenes"].get(a, [])}
    ids, xs, ys = [], [], []
    for rb in result["scenes"].get(b, []):
        ra = rows_a.get(rb["id"])
        if ra is None or (subset is not None and rb.get("subset") != subset):
            continue
        if ra.get(key) is None or rb.get(key) is None:
            continue
        ids.append(rb["id"])
        xs.append(float(ra[key]) if cap is None else min(float(ra[key]), cap))
        ys.append(float(rb[key]) if cap is None else min(float(rb[key]), cap))
    return ids, xs, ys


def _gate_status(result: dict[str, Any]) -> tuple[bool, str]:
    """(passed, why) of one seed's gate record; no record counts as failed."""
    g = result.get("gate")
    if not g:
        return False, "no gate record"
    return bool(g.get("passed")), "passed" if g.get("passed") else "; ".join(g.get("failed") or ["failed"])


def _arm_gate(result: dict[str, Any], arm: str) -> dict[str, Any] | None:
    """One arm's dev-scene figures (criteria 2 and 3) from a seed's gate record, or None."""
    rec = ((result.get("gate") or {}).get("arms") or {}).get(arm)
    if not rec:
        return None
    c = rec["classes"]
    return {"passed": rec["passed"], "failed": rec["failed"], "accuracy": c["accuracy"],
            "accuracy_lower95": c["accuracy_lower95"], "majority_share": c["majority_share"], "recall": c["recall"]}


def _compare(per_seed: dict[int, dict[str, Any]], c: Claim, n_boot: int, key: str | None = None,
             cap: float | None = None) -> dict[str, Any]:
    """The claim on ``key`` (default ``c.value``); a capped value (``cap``, the LaViPlan claims)
    also carries the means of the same pairs uncapped, under ``uncapped``."""
    pairs = {s: _pairs(r, c.a, c.b, key or c.value, c.subset, cap) for s, r in sorted(per_seed.items())}
    out = procedure_claim(pairs, c.better, binary=c.binary, n_boot=n_boot)
    if cap is not None:
        raw = procedure_claim({s: _pairs(r, c.a, c.b, key or c.value, c.subset) for s, r in sorted(per_seed.items())},
                              c.better, n_boot=100)
        out.update(cap=cap, uncapped={k: raw[k] for k in ("a", "b", "diff", "ci95")})
    return out


def _has_arms(per_seed: dict[int, dict[str, Any]], c: Claim) -> str | None:
    """Why the claim cannot be computed (an arm in no seed's result), or None."""
    missing = [arm for arm in (c.a, c.b) if not any(arm in r["scenes"] for r in per_seed.values())]
    return f"no {c.system} result has the arm(s) {', '.join(missing)}" if missing else None


def _one_claim(c: Claim, results: dict[str, dict[int, dict[str, Any]]], n_boot: int,
               pct_cap: float | None = None) -> dict[str, Any]:
    per_seed = results[c.system]
    gated = c.system in GATED
    status = {s: _gate_status(r) if gated else (True, "no gate") for s, r in sorted(per_seed.items())}
    used = {s: r for s, r in sorted(per_seed.items()) if status[s][0]}
    cap = pct_cap if c.value.endswith("_pct") else None
    claim = _compare(used, c, n_boot, cap=cap)
    blocking = [] if claim["holds"] else [claim["holds_reason"]]
    if c.penalised:
        pen = _compare(used, c, n_boot, key=c.penalised, cap=cap)
        claim["penalised"] = pen
        if not pen["holds"]:
            blocking.append(f"penalised (unparsed = straight path): {pen['holds_reason']}")
        claim["p"] = None if claim["p"] is None or pen["p"] is None else max(claim["p"], pen["p"])
    if gated:
        claim["arm_gate"] = {arm: {str(s): _arm_gate(r, arm) for s, r in per_seed.items()} for arm in (c.a, c.b)}
        for s in used:
            g = claim["arm_gate"][c.b][str(s)]
            if g is None:
                blocking.append(f"seed {s}: no dev-scene figures for the method arm {c.b}")
            elif not g["passed"]:
                blocking.append(f"seed {s}: the method arm {c.b} fails the dev gate ({'; '.join(g['failed'])})")
    if set(CONTROLS) & {c.a, c.b}:  # an equal-budget comparison: the budgets must have been equal
        for s, r in used.items():
            if (r.get("arms") or {}).get("equal") is False:
                blocking.append(f"seed {s}: the compared arms' budgets differ ({_budgets(r['arms'])})")
    failed = {str(s): why for s, (ok, why) in status.items() if not ok}
    claim["gate_failed_seeds"] = failed
    notes = [f"gate failed in seed(s) {', '.join(failed)} (left out)"] if failed else []
    if failed:
        claim["all_seeds"] = _compare(per_seed, c, n_boot, cap=cap)
    if c.system == "planner":
        claim["advisor_gate"] = {str(s): ("no advisor result" if s not in results.get("advisor", {})
                                          else _gate_status(results["advisor"][s])[1]) for s in per_seed}
    claim["holds"] = not blocking
    claim["holds_reason"] = "; ".join(notes + (blocking or [claim["holds_reason"]]))
    claim.update(arms=[c.a, c.b], value=c.value, subset=c.subset, binary=c.binary)
    return claim


def build_claims(results: dict[str, dict[int, dict[str, Any]]], n_boot: int = 10_000,
                 primary: dict[str, str] | None = None,
                 pct_cap: float | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    """``(claims, skipped)``: every claim whose system has results (``results[system][seed]``),
    with ``primary``, ``role`` and ``p_holm`` (:func:`_holm_decides`); ``skipped[name]`` says why a
    claim of a system that ran could not be computed (an arm no result has). ``pct_cap`` caps each
    scene's ADE % / FDE % in the LaViPlan claims (``LaViPlanSizes.pct_cap``)."""
    primary = PRIMARY if primary is None else primary
    claims: dict[str, Any] = {}
    skipped: dict[str, str] = {}
    for name, c in CLAIMS.items():
        per_seed = results.get(c.system) or {}
        if not per_seed:
            continue
        why = _has_arms(per_seed, c)
        if why:
            skipped[name] = why
            continue
        claims[name] = {**_one_claim(c, results, n_boot, pct_cap), "primary": primary.get(c.system) == name}
    _holm_decides(claims)
    return claims, skipped


def _holm_decides(claims: dict[str, Any]) -> None:
    """Holm's adjusted p-value of every claim, and ``holds`` only where it is below ALPHA.

    The primary claims (one per system, named before any run) form their own family; each other
    claim is ``secondary`` and is adjusted over every claim computed, primaries included. A claim
    that passed every other guard but not this one says so in ``holds_reason``."""
    primaries = [k for k, v in claims.items() if v["primary"]]
    adjusted = {"primary": holm_adjust({k: claims[k]["p"] for k in primaries}),
                "secondary": holm_adjust({k: v["p"] for k, v in claims.items()})}
    for name, c in claims.items():
        role = "primary" if c["primary"] else "secondary"
        p = adjusted[role][name]
        family = f"the {len(primaries)} primary claims" if role == "primary" else f"all {len(claims)} claims"
        c.update(role=role, p_holm=p, holm_family=family)
        if p is not None and p < ALPHA:
            continue
        why = f"Holm-adjusted p {'undefined' if p is None else f'= {p:.3g}'} not below {ALPHA} (over {family})"
        c["holds_reason"] = why if c["holds"] else f"{c['holds_reason']}; {why}"
        c["holds"] = False


def build_context(results: dict[str, dict[int, dict[str, Any]]], n_boot: int = 10_000) -> dict[str, Any]:
    """:data:`CONTEXT` comparisons over every seed (no gate), like claims but never claimed."""
    out: dict[str, Any] = {}
    for name, c in CONTEXT.items():
        per_seed = results.get(c.system) or {}
        if per_seed and not _has_arms(per_seed, c):
            out[name] = {**_compare(per_seed, c, n_boot), "arms": [c.a, c.b], "value": c.value, "subset": c.subset}
    return out


LABELS = {name: c.label for name, c in {**CLAIMS, **CONTEXT}.items()}


def _num(v: Any, pct: bool = False) -> str:
    """Four significant digits (a bound never rounds to 0); values in % when ``pct``."""
    if v is None:
        return "-"
    v = 100 * v if pct else v
    return f"{v:.4g}" if v != 0 else "0"


def _ci(ci: list | None, pct: bool) -> str:
    return "-" if not ci or ci[0] is None else f"[{_num(ci[0], pct)}, {_num(ci[1], pct)}]"


def _cells(c: dict[str, Any], pct: bool, seeds: list) -> str:
    """``better | a | b | diff | 95% CI | scene CI | each seed's diff... | n`` of one claim result."""
    per = c.get("per_seed") or {}
    each = " | ".join(_num(per[str(s)]["diff"], pct) if str(s) in per else "-" for s in seeds)
    return (f"{c['better']} | {_num(c['a'], pct)} | {_num(c['b'], pct)} | {_num(c['diff'], pct)} | "
            f"{_ci(c['ci95'], pct)} | {_ci(c.get('scene_ci95'), pct)} | {each} | {c['n']}")


def _p(v: Any) -> str:
    return "-" if v is None else f"{v:.3g}"


def _used(c: dict[str, Any]) -> str:
    pairs = c.get("pairs_per_seed") or {}
    text = ", ".join(f"{s} ({n})" for s, n in pairs.items()) or "none"
    if c.get("gate_failed_seeds"):
        text += f"; gate failed: {', '.join(c['gate_failed_seeds'])}"
    if c.get("advisor_gate"):
        text += "; advisor gate: " + ", ".join(f"{s} {'passed' if g == 'passed' else 'failed'}"
                                               for s, g in c["advisor_gate"].items())
    return text


def _pct(c: dict[str, Any]) -> bool:
    return c["value"] in ("match", "pdms")


def _uncapped_row(label: str, c: dict[str, Any], seeds: list) -> str:
    """The means of a capped claim's pairs with every scene's value uncapped (context, no test)."""
    u = c["uncapped"]
    blanks = " | " * (len(seeds) + 5)
    return (f"| ({label}, uncapped: the claim caps each scene at {_num(c['cap'])}) | {c['better']} | {_num(u['a'])} | "
            f"{_num(u['b'])} | {_num(u['diff'])} | {_ci(u['ci95'], False)} |{blanks}|")


def claim_lines(report: dict[str, Any]) -> list[str]:
    """The claims table, one row per claim (plus its penalised and every-seed rows), then why each
    claim that does not hold fails."""
    seeds = report["seeds"]
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        f"Seeds {seeds}. a = baseline arm, b = method, diff = b - a. 95% CI: the training procedure "
        "(t interval of a crossed seed x scene model: counts seed variance and the test scenes the seeds share); "
        f"scene CI: these trained models (scene bootstrap within seeds, {report['n_boot']} draws); n: scene x seed "
        f"pairs. holds: the 95% CI and every seed's diff on the better side, >= {MIN_SEEDS} seeds, >= 30 pairs per "
        "seed, the method arm through the dev gate, and p Holm < 0.05; 0/1 values also >= 10 discordant pairs and "
        "exact McNemar p < 0.05. p: the claim's two-sided p; p Holm: a primary claim (marked *, one per system, "
        "named before any run) adjusted over the primary claims, a secondary claim over every claim.",
        "",
        f"| Claim | better | a | b | diff | 95% CI | scene CI | {head} | n | p | p Holm | holds | seeds used (pairs) |",
        "|---|---|---|---|---|---|---|" + "---|" * len(seeds) + "---|---|---|---|---|",
    ]
    why = []
    for name, c in report["claims"].items():
        pct = _pct(c)
        star = " *" if c.get("primary") else ""
        lines.append(f"| {LABELS.get(name, name)}{star} | {_cells(c, pct, seeds)} | {_p(c['p'])} | {_p(c.get('p_holm'))} | "
                     f"{'yes' if c['holds'] else 'no'} | {_used(c)} |")
        if "uncapped" in c:
            lines.append(_uncapped_row("same", c, seeds))
        if "penalised" in c:
            pen = c["penalised"]
            lines.append(f"| (same, unparsed = straight path) | {_cells(pen, pct, seeds)} | {_p(pen['p'])} | | "
                         f"{'yes' if pen['holds'] else 'no'} | {_used(pen)} |")
            if "uncapped" in pen:
                lines.append(_uncapped_row("same, unparsed = straight path", pen, seeds))
        if "all_seeds" in c:
            a = c["all_seeds"]
            lines.append(f"| (same, every seed, gate ignored) | {_cells(a, pct, seeds)} | {_p(a['p'])} | | "
                         f"{'yes' if a['holds'] else 'no'} | {_used(a)} |")
        if not c["holds"]:
            why.append(f"- {name}: {c['holds_reason']}")
    lines += ["", "Why each claim that does not hold fails:", "", *why] if why else []
    for name, reason in (report.get("skipped") or {}).items():
        lines.append(f"- {name}: not computed ({reason})")
    return lines


def gate_lines(report: dict[str, Any]) -> list[str]:
    """The gate of each SFT model per seed and every arm's dev-scene figures."""
    lines = ["", "Gate of each SFT model, on development scenes (own greedy completion scored with its own vs another "
             "scene's image: NLL gap per token, 95% CI, must exceed the minimum effect; placebo: the same gap between "
             "two other scenes' images, the noise floor; the answer part and the reasoning part for context; share of "
             "probe answers that change with another image; the lowest recall of a supported class; accuracy with "
             "its one-sided 95% lower bound against the majority share):", "",
             "| System | seed | dev scenes | completion NLL gap | CI | min | placebo [CI] | answer gap | reasoning gap | "
             "answers changed | lowest recall | accuracy (lower 95%) | majority | passed |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    arms = []
    for system, seeds in report["gate"].items():
        for seed, g in seeds.items():
            im, cl = g.get("image_use") or {}, g.get("classes") or {}
            whole, ans, placebo = im.get("completion") or {}, im.get("answer") or {}, im.get("placebo") or {}
            think = (None if im.get("think_nll_true") is None or im.get("think_nll_shuffled") is None
                     else im["think_nll_shuffled"] - im["think_nll_true"])
            recall = min((cl.get("recall") or {}).values(), default=None)
            lines.append(f"| {system} | {seed} | {cl.get('n', '-')} | {_num(whole.get('gap'))} | {_ci(whole.get('gap_ci95'), False)} | "
                         f"{_num(g.get('min_gap'))} | {_num(placebo.get('gap'))} {_ci(placebo.get('gap_ci95'), False)} | "
                         f"{_num(ans.get('gap'))} | {_num(think)} | {_num(im.get('answer_change_rate'))} | "
                         f"{_num(recall)} | {_num(cl.get('accuracy'))} ({_num(cl.get('accuracy_lower95'))}) | "
                         f"{_num(cl.get('majority_share'))} | {'yes' if g.get('passed') else 'no'} |")
            for arm, rec in (g.get("arms") or {}).items():
                c = rec["classes"]
                arms.append(f"| {system} | {seed} | {arm} | {_num(c['accuracy'])} ({_num(c['accuracy_lower95'])}) | "
                            f"{_num(c['majority_share'])} | {_num(min(c['recall'].values(), default=None))} | "
                            f"{c['n_distinct']} | {'yes' if rec['passed'] else 'no: ' + '; '.join(rec['failed'])} |")
    if arms:
        lines += ["", "Every arm on the same dev scenes (criteria 2 and 3; a claim's method arm must pass them):", "",
                  "| System | seed | arm | accuracy (lower 95%) | majority | lowest recall | distinct answers | passed |",
                  "|---|---|---|---|---|---|---|---|", *arms]
    return lines


def format_markdown(report: dict[str, Any]) -> str:
    """The claims table, context, the gate's numbers per seed and the diagnosis, as Markdown."""
    lines = claim_lines(report)
    seeds = report["seeds"]
    if report.get("context"):
        lines += ["", "Context (not claims; every seed, gate ignored): each arm against its starting point.", "",
                  f"| Comparison | better | a | b | diff | 95% CI | scene CI | {' | '.join(f'seed {s}' for s in seeds)} | n |",
                  "|---|---|---|---|---|---|---|" + "---|" * len(seeds) + "---|"]
        for name, c in report["context"].items():
            lines.append(f"| {LABELS[name]} | {_cells(c, _pct(c), seeds)} |")
    lines += ["", "All-match and PDMS in %; ADE / FDE in % of resolution."]
    lines += gate_lines(report)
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
    lines += cpu_lines(report)
    return "\n".join(lines) + "\n"


#: The RL stages of each system, whose share of the CPU time the report states.
RL_STAGES = {"laviplan": ("rft",), "advisor": ("dag_regex", "dag_bar"), "planner": ("rft", "rft_pdms")}
#: the equal-budget controls: their steps are their RL arm's, so they grow with the RL steps too
RL_CONTROLS = {"laviplan": ("sft_same_samples",), "advisor": ("control",), "planner": ("reference_same_steps",)}


def cpu_table(results: dict[str, dict[int, dict[str, Any]]]) -> dict[str, dict[str, float]]:
    """``{system: {stage: CPU seconds summed over the seeds}}`` from each job's ``cpu_seconds``
    (largest first); a job written before the clock existed adds nothing."""
    out: dict[str, dict[str, float]] = {}
    for system, per in results.items():
        total: dict[str, float] = {}
        for r in per.values():
            for name, sec in (r.get("cpu_seconds") or {}).items():
                total[name] = total.get(name, 0.0) + float(sec)
        if total:
            out[system] = {k: round(v, 1) for k, v in sorted(total.items(), key=lambda kv: -kv[1])}
    return out


def cpu_lines(report: dict[str, Any]) -> list[str]:
    """Where the CPU time goes: each system's stages, summed over the seeds, with their shares."""
    table = report.get("cpu_seconds") or {}
    if not table:
        return []
    lines = ["", "CPU seconds per stage, summed over the seeds (each job: one process of one torch thread; "
             "other: what no stage claimed, e.g. imports and tables):", "",
             "| System | stage | CPU s | share |", "|---|---|---|---|"]
    for system, stages in table.items():
        total = sum(stages.values()) or 1.0
        rl = sum(v for k, v in stages.items() if k in RL_STAGES.get(system, ()))
        for name, sec in stages.items():
            lines.append(f"| {system} | {name} | {sec:.0f} | {100 * sec / total:.1f}% |")
        lines.append(f"| {system} | **all** (RL stages {100 * rl / total:.1f}%) | {total:.0f} | 100% |")
    return lines


def _get(d: dict[str, Any] | None, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _f(v: Any, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def planner_trends(diagnostics: dict[str, Any]) -> dict[str, Any]:
    """Per planner arm, over the seeds: which seeds' fixed-scene training reward rises (its slope's
    95 % interval above 0) under the training sampler and at eta 0, and in which the denoiser's
    epsilon error stays within 2x the reference's; ``every_seed`` is true when all three hold in
    every seed that has the arm.

    >>> d = {"0": {"trends": {"rft": {"track/reward": {"rises": True}, "track_eta0/reward": {"rises": True},
    ...                               "eps_within_2x": True}}},
    ...      "1": {"trends": {"rft": {"track/reward": {"rises": False}, "track_eta0/reward": {"rises": True},
    ...                               "eps_within_2x": True}}}}
    >>> planner_trends(d)["rft"]
    {'seeds': ['0', '1'], 'rises': ['0'], 'rises_eta0': ['0', '1'], 'eps_within_2x': ['0', '1'], 'every_seed': False}
    """
    out: dict[str, Any] = {}
    for seed, d in diagnostics.items():
        for arm, tr in (d.get("trends") or {}).items():
            row = out.setdefault(arm, {"seeds": [], "rises": [], "rises_eta0": [], "eps_within_2x": []})
            row["seeds"].append(seed)
            for name, ok in (("rises", (tr.get("track/reward") or {}).get("rises")),
                             ("rises_eta0", (tr.get("track_eta0/reward") or {}).get("rises")),
                             ("eps_within_2x", tr.get("eps_within_2x"))):
                if ok:
                    row[name].append(seed)
    for row in out.values():
        row["every_seed"] = all(len(row[k]) == len(row["seeds"]) for k in ("rises", "rises_eta0", "eps_within_2x"))
    return out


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
                  "with zero std, mean KL; distinct primitives SIP / SIP + same steps / regex / BAR on the test scenes; the SIP policy's "
                  "samples: greedy accuracy, pass@G, share of greedy-wrong prompts where a sample is right):", "",
                  "| seed | reward std | zero-std groups | KL | distinct | greedy / pass@G | wrong but sampled right |",
                  "|---|---|---|---|---|---|---|"]
        for seed, d in diag["advisor"].items():
            bar, rgx, da, sm = _get(d, "dag", "dag_bar"), _get(d, "dag", "dag_regex"), d.get("distinct_answers", {}), d.get("sip_sampling") or {}
            lines.append(f"| {seed} | {_f(_get(bar, 'reward_group_std_mean'))} / {_f(_get(rgx, 'reward_group_std_mean'))} | "
                         f"{_f(_get(bar, 'frac_reward_zero_std_mean'))} / {_f(_get(rgx, 'frac_reward_zero_std_mean'))} | "
                         f"{_f(_get(bar, 'kl_mean'), 4)} / {_f(_get(rgx, 'kl_mean'), 4)} | "
                         f"{da.get('sip')} / {da.get('sip_same_steps', '-')} / {da.get('dag_regex')} / {da.get('dag_bar')} | "
                         f"{_f(sm.get('greedy_accuracy'))} / {_f(sm.get('pass_at_g'))} | {_f(sm.get('greedy_wrong_but_sampled_right'))} |")
    if diag.get("planner"):
        lines += ["", "Planner diagnosis per seed (the pretrained reference: best val step of its early stopping; each "
                  "GRPO arm's fixed-scene training reward under its training sampler and at eta 0: slope per step "
                  "[95% CI] and first -> last; the denoiser's epsilon error at the end over the reference's, worst t):", "",
                  "| seed | reference best / stopped step | arm | reward slope (training sampler) | first -> last | "
                  "reward slope (eta 0) | first -> last | eps error / reference |",
                  "|---|---|---|---|---|---|---|---|"]
        for seed, d in diag["planner"].items():
            pre = d.get("pretrain") or {}
            for arm, tr in (d.get("trends") or {}).items():
                cells = []
                for key in ("track/reward", "track_eta0/reward"):
                    t = tr.get(key) or {}
                    ci = t.get("ci95") or [None, None]
                    cells.append(f"{_f(t.get('slope'), 5)} [{_f(ci[0], 5)}, {_f(ci[1], 5)}] | "
                                 f"{_f(t.get('first'))} -> {_f(t.get('last'))}")
                eps = max((tr.get("eps_ratio") or {}).values(), default=None)
                lines.append(f"| {seed} | {pre.get('best_step', '-')} / {pre.get('stopped_step', '-')} | {arm} | "
                             f"{cells[0]} | {cells[1]} | {_f(eps)} |")
        lines += [""] + [f"- {arm}: the fixed-scene reward rises (interval above 0) in {len(t['rises'])} of "
                         f"{len(t['seeds'])} seeds under its training sampler ({', '.join(t['rises']) or 'none'}), "
                         f"{len(t['rises_eta0'])} of {len(t['seeds'])} at eta 0 ({', '.join(t['rises_eta0']) or 'none'}); "
                         f"epsilon error within 2x the reference's in {len(t['eps_within_2x'])} of {len(t['seeds'])}"
                         for arm, t in planner_trends(diag["planner"]).items()]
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

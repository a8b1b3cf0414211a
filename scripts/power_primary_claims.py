"""The power of the final ``holds`` rule for the primary claims, at measured variance components.

    python scripts/power_primary_claims.py \\
        --components docs/notebook/2026-12-24_reproduce_perceived_teacher_human_log.json \\
        --out docs/notebook/2026-12-25_power_of_the_primary_claims.json

``--components`` is a ``laviplan reproduce`` report (``reproduce.json``) or any JSON of its shape:
``primary`` (system -> claim name) and ``claims/<name>/components`` or, where the claim's own seeds
gave none (a gate left too few), ``claims/<name>/all_seeds/components``: the seed, scene and
residual variances of the paired per-scene difference as
:func:`laviplan.metrics.inference.crossed_interval` estimates them, with ``n_scenes``, ``better``
and ``binary`` beside them.

For each primary claim with components, ``--draws`` runs of ``--seeds`` seeds x ``n_scenes`` shared
scenes are simulated (fixed rng; the same noise at every effect, common random numbers) with the
difference ``d[s, i] = mu + seed[s] + scene[i] + e[s, i]`` and those components, and each run goes
through the library's own :func:`~laviplan.metrics.inference.procedure_claim` (every guard of a
claim: >= 3 seeds, >= 30 pairs, the crossed t interval with df capped at k - 1 wholly on the better
side, every seed's difference on the better side, for 0/1 values >= 10 discordant pairs and the
exact McNemar p; ``p`` the larger of the t and McNemar p-values), then through the report's own
Holm step (:func:`laviplan.reproduce.report._holm_decides`, called on plain dicts) in a family of
the three primary claims, in two cases:

- ``alone``: the other two primaries fail (p = 1): this claim's Holm p is 3 p, so it needs p < 0.05 / 3;
- ``all_true``: the other two hold with p = 0: this claim is Holm's last step and needs p < 0.05.

``n_boot`` of ``procedure_claim`` is 1: the scene bootstrap (``scene_ci95`` and each seed's
``ci95``) enters no guard; each seed's ``diff`` (the sign rule) is its plain mean
(``tests/test_power_primary_claims.py`` checks that ``holds``, ``p`` and ``holds_reason`` do not
change with ``n_boot``).

Values: a continuous claim (PDMS, ADE %) draws normal components; the baseline arm is 0 and the
method arm is ``d``. A 0/1 claim (the advisor's all-match) draws 0/1 pairs whose difference has
the components in expectation: each cell's mean ``m = mu + seed[s] + scene[i]`` (normal, clipped to
[-1, 1]) and discordance ``q = min(1, |m| + c)``, ``d = +1`` with probability ``(q + m) / 2`` and
``-1`` with ``(q - m) / 2``, ``c`` chosen so that ``E[q - m^2]`` (the within-cell variance, the
residual) equals the measured residual at each effect; ``d = +1`` is ``(a, b) = (0, 1)``, ``-1`` is
``(1, 0)``, ``0`` is ``(0, 0)`` (which concordant pair does not enter any guard). The json's
``calibration`` holds the components re-estimated from the simulated tables at effect 0.

Per claim the json and the table give the false-holds rate at effect 0, the power at a grid of true
effects (``--effects``, in standard errors of the headline estimate at ``--seeds`` seeds,
``sqrt(seed / k + scene / n + residual / (k n))``, and in the claim's units), which guard failed how
often, and the smallest effect with power >= ``--target`` (bisection on the effect, common random
numbers, to ``--tol`` standard errors) for each Holm case. A primary claim without components
(LaViPlan's ``ade_hard`` in a run without LaViPlan) gets a grid instead, labelled not measured:
continuous values, effects in standard errors, the standard error split between seed, scene and
residual parts in the shares of ``--grid-shares``, ``--grid-scenes`` shared scenes, ``--grid-draws``
runs per point, the smallest effect by linear interpolation on the grid.

Not simulated (they are not statistics of a table): the gates (a VLM claim uses only the seeds whose
SFT model passed, and the method arm must pass the dev gate in each), the equal-budget record, and
LaViPlan's second table (the penalised variant must hold too; the claim's p is the larger of both).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from laviplan.metrics.inference import ALPHA, procedure_claim
from laviplan.reproduce.claims import CLAIMS, PRIMARY
from laviplan.reproduce.report import _holm_decides

#: Holm cases: the other primaries' (p, holds).
CASES = {"alone": (1.0, False), "all_true": (0.0, True)}
#: Which guard a simulated claim failed, from the words of ``holds_reason``.
GUARDS = {"interval": ("95% interval", "zero-width"), "every_seed": ("not on the better side",),
          "mcnemar": ("McNemar",), "discordant": ("discordant pairs <",), "seeds_or_pairs": ("seed(s) with pairs", "pairs per seed <")}
DEFAULT_EFFECTS = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0)
DEFAULT_SHARES = ((0.1, 0.0), (0.1, 0.45), (0.5, 0.0), (0.5, 0.25), (0.9, 0.0), (0.9, 0.05))


def standard_error(components: dict[str, float], k: int, n: int) -> float:
    """The headline estimate's standard error, ``sqrt(seed / k + scene / n + residual / (k n))``."""
    return math.sqrt(components["seed"] / k + components["scene"] / n + components["residual"] / (k * n))


def _folded_moments(mu: float, var: float) -> tuple[float, float]:
    """``(E|m|, E m^2)`` of ``m ~ N(mu, var)``."""
    if var <= 0:
        return abs(mu), mu * mu
    sd = math.sqrt(var)
    e_abs = sd * math.sqrt(2 / math.pi) * math.exp(-mu * mu / (2 * var)) + mu * math.erf(mu / (sd * math.sqrt(2)))
    return e_abs, mu * mu + var


def discordance_offset(components: dict[str, float], mu: float) -> float:
    """``c`` of a 0/1 claim's cells, ``q = |m| + c``: ``E[q - m^2]`` is the residual (at least 0)."""
    e_abs, e_sq = _folded_moments(mu, components["seed"] + components["scene"])
    return max(0.0, components["residual"] - e_abs + e_sq)


def simulate_table(components: dict[str, float], k: int, n: int, mu: float, binary: bool,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One simulated run: the ``(k, n)`` tables of the baseline arm ``a`` and the method ``b``."""
    seed = rng.standard_normal((k, 1)) * math.sqrt(components["seed"])
    scene = rng.standard_normal((1, n)) * math.sqrt(components["scene"])
    if not binary:
        d = mu + seed + scene + rng.standard_normal((k, n)) * math.sqrt(components["residual"])
        return np.zeros((k, n)), d
    m = np.clip(mu + seed + scene, -1.0, 1.0)
    q = np.minimum(1.0, np.abs(m) + discordance_offset(components, mu))
    u = rng.random((k, n))
    d = np.where(u < (q + m) / 2, 1.0, np.where(u > 1 - (q - m) / 2, -1.0, 0.0))
    return (d < 0).astype(float), (d > 0).astype(float)


def anova_components(d: np.ndarray) -> dict[str, float]:
    """The unbiased (untruncated) ANOVA estimates of a table's components (the calibration check)."""
    k, n = d.shape
    grand = d.mean()
    ms_seed = n * ((d.mean(1) - grand) ** 2).sum() / (k - 1)
    ms_scene = k * ((d.mean(0) - grand) ** 2).sum() / (n - 1)
    resid = d - d.mean(1, keepdims=True) - d.mean(0, keepdims=True) + grand
    ms_err = (resid**2).sum() / ((k - 1) * (n - 1))
    return {"seed": (ms_seed - ms_err) / n, "scene": (ms_scene - ms_err) / k, "residual": ms_err}


def holm_holds(name: str, claim: dict[str, Any], primaries: list[str], case: str) -> tuple[bool, float | None]:
    """``(holds, p_holm)`` of ``claim`` after the report's Holm step over ``primaries``, the others as ``case``."""
    p_other, holds_other = CASES[case]
    family = {other: {"primary": True, "p": p_other, "holds": holds_other, "holds_reason": "simulated"}
              for other in primaries if other != name}
    family[name] = {"primary": True, "p": claim["p"], "holds": claim["holds"], "holds_reason": claim["holds_reason"]}
    _holm_decides(family)
    return bool(family[name]["holds"]), family[name]["p_holm"]


def run_point(name: str, spec: dict[str, Any], primaries: list[str], k: int, mu_se: float, draws: int,
              rng_seed: int, n_boot: int = 1, calibrate: bool = False) -> dict[str, Any]:
    """Rates over ``draws`` simulated runs at a true effect of ``mu_se`` standard errors."""
    comp, n, better, binary = spec["components"], spec["n_scenes"], spec["better"], spec["binary"]
    se = standard_error(comp, k, n)
    sign = 1.0 if better == "higher" else -1.0
    rng = np.random.default_rng(rng_seed)  # the same noise at every effect
    ids = [f"s{i}" for i in range(n)]
    pre = 0
    holm = dict.fromkeys(CASES, 0)
    fails = dict.fromkeys(GUARDS, 0)
    est = {"seed": 0.0, "scene": 0.0, "residual": 0.0}
    se_sim = 0.0
    for _ in range(draws):
        a, b = simulate_table(comp, k, n, sign * mu_se * se, binary, rng)
        c = procedure_claim({s: (ids, a[s], b[s]) for s in range(k)}, better, binary=binary, n_boot=n_boot)
        pre += c["holds"]
        for case in CASES:
            holm[case] += holm_holds(name, c, primaries, case)[0]
        for guard, words in GUARDS.items():
            fails[guard] += any(w in c["holds_reason"] for w in words) and not c["holds"]
        se_sim += c["se"] or 0.0
        if calibrate:
            for key, v in anova_components(b - a).items():
                est[key] += v / draws
    out = {"effect_se": mu_se, "effect": round(mu_se * se, 6), "holds_before_holm": pre / draws,
           **{f"holds_{case}": holm[case] / draws for case in CASES}, "guard_failed": {g: v / draws for g, v in fails.items()},
           "mean_se_simulated": round(se_sim / draws, 6)}
    if calibrate:
        out["components_reestimated"] = {key: round(float(v), 6) for key, v in est.items()}
    return out


def smallest_effect(evaluate, points: dict[float, dict[str, Any]], key: str, target: float, tol: float) -> dict[str, Any]:
    """Smallest effect (in SE) whose rate ``key`` reaches ``target``: the grid's bracket, then bisection."""
    grid = sorted(points)
    above = [x for x in grid if points[x][key] >= target]
    if not above:
        return {"effect_se": None, "note": f"power below {target} at every effect up to {grid[-1]} SE"}
    hi = above[0]
    below = [x for x in grid if x < hi]
    lo = below[-1] if below else 0.0
    while hi - lo > tol:
        mid = round((lo + hi) / 2, 6)
        if mid not in points:
            points[mid] = evaluate(mid)
        lo, hi = (mid, hi) if points[mid][key] < target else (lo, mid)
    return {"effect_se": hi, "power": points[hi][key], "bracket_se": [lo, hi]}


def interpolated_effect(points: dict[float, dict[str, Any]], key: str, target: float) -> float | None:
    """Linear interpolation of the grid for the effect at which ``key`` reaches ``target``."""
    grid = sorted(points)
    for x0, x1 in zip(grid, grid[1:]):
        y0, y1 = points[x0][key], points[x1][key]
        if y0 < target <= y1:
            return round(x0 + (target - y0) * (x1 - x0) / (y1 - y0), 3)
    return grid[0] if points[grid[0]][key] >= target else None


def claim_spec(report: dict[str, Any], name: str) -> dict[str, Any] | None:
    """Components, ``n_scenes``, ``better`` and ``binary`` of a primary claim, and where they were read."""
    c = (report.get("claims") or {}).get(name)
    if not c:
        return None
    for where, block in ((f"claims/{name}", c), (f"claims/{name}/all_seeds", c.get("all_seeds") or {})):
        if block.get("components"):
            spec = {"source": f"{where}/components", "components": dict(block["components"]),
                    "n_scenes": int(block.get("n_scenes") or c["n_scenes"]), "better": block.get("better", c["better"]),
                    "binary": bool(c.get("binary", False)), "measured_seeds": list(block.get("seeds") or []),
                    "measured_diff": block.get("diff"), "measured_se": block.get("se")}
            k = len(spec["measured_seeds"])
            if k >= 2:
                spec["measured_se_formula"] = round(standard_error(spec["components"], k, spec["n_scenes"]), 6)
            return spec
    return None


def power_of_claim(name: str, spec: dict[str, Any], primaries: list[str], k: int, effects: list[float],
                   draws: int, rng_seed: int, target: float, tol: float, n_boot: int = 1) -> dict[str, Any]:
    """The grid, the Holm cases and the smallest effects of one claim with components."""
    se = standard_error(spec["components"], k, spec["n_scenes"])

    def evaluate(x: float) -> dict[str, Any]:
        return run_point(name, spec, primaries, k, x, draws, rng_seed, n_boot, calibrate=x == 0.0)

    points = {float(x): evaluate(float(x)) for x in effects}
    grid = [points[float(x)] for x in effects]
    smallest = {}
    for case in CASES:
        s = smallest_effect(evaluate, points, f"holds_{case}", target, tol)
        if s["effect_se"] is not None:
            s["effect"] = round(s["effect_se"] * se, 6)
        smallest[case] = s
    out = {**spec, "k": k, "se": round(se, 6), "se_parts": {
        "seed": round(spec["components"]["seed"] / k / se**2, 4),
        "scene": round(spec["components"]["scene"] / spec["n_scenes"] / se**2, 4),
        "residual": round(spec["components"]["residual"] / (k * spec["n_scenes"]) / se**2, 4)},
        "grid": grid, "smallest_effect": smallest,
        "searched": [points[x] for x in sorted(points) if x not in {float(e) for e in effects}]}
    if spec["binary"]:
        out["discordance_offset_at_0"] = round(discordance_offset(spec["components"], 0.0), 6)
    null = points.get(0.0)
    if null:
        out["false_holds"] = {case: null[f"holds_{case}"] for case in ("before_holm", *CASES)}
        out["calibration"] = {"components_input": spec["components"],
                              "components_reestimated_at_0": null["components_reestimated"],
                              "se_formula": round(se, 6), "mean_se_simulated_at_0": null["mean_se_simulated"]}
    return out


def unmeasured_grid(name: str, primaries: list[str], k: int, n: int, shares: list[tuple[float, float]],
                    effects: list[float], draws: int, rng_seed: int, target: float, n_boot: int = 1) -> dict[str, Any]:
    """Power of a claim without components, in standard errors, for splits of the standard error."""
    c = CLAIMS[name]
    rows = []
    for seed_share, scene_share in shares:
        resid_share = 1.0 - seed_share - scene_share
        comp = {"seed": seed_share * k, "scene": scene_share * n, "residual": resid_share * k * n}  # SE = 1
        spec = {"components": comp, "n_scenes": n, "better": c.better, "binary": c.binary}
        points = {float(x): run_point(name, spec, primaries, k, float(x), draws, rng_seed, n_boot) for x in effects}
        rows.append({"se_share": {"seed": seed_share, "scene": scene_share, "residual": round(resid_share, 6)},
                     "grid": [{key: p[key] for key in ("effect_se", "holds_before_holm", *(f"holds_{cs}" for cs in CASES))}
                              | {"guard_failed": p["guard_failed"]} for p in points.values()],
                     "smallest_effect_se_interpolated": {case: interpolated_effect(points, f"holds_{case}", target)
                                                         for case in CASES}})
    return {"measured": False, "better": c.better, "binary": c.binary, "k": k, "n_scenes": n, "draws": draws,
            "units": "standard errors of the headline estimate; se_share: the seed, scene and residual parts of "
                     "SE^2 = seed / k + scene / n + residual / (k n); continuous normal values, one table (the "
                     "penalised variant is not simulated); smallest effect by linear interpolation of the grid",
            "rows": rows}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def _git_head() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).resolve().parent).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def markdown(result: dict[str, Any]) -> str:
    """Short tables of the json: one per claim with components, one per unmeasured claim's grid."""
    lines = [f"Power of the final `holds` at {result['seeds']} seeds, {result['draws']} draws per point "
             f"(Holm over {len(result['primaries'])} primaries; alone: p < {ALPHA}/{len(result['primaries'])}, "
             f"all true: p < {ALPHA})", ""]
    lines += ["| claim | components from | SE | false holds alone / all true | smallest effect, power >= "
              f"{result['target']}: alone | all true |", "|---|---|---|---|---|---|"]
    for name, c in result["claims"].items():
        if not c.get("measured", True):
            lines.append(f"| {name} | not measured (grid below) | - | - | - | - |")
            continue
        s = c["smallest_effect"]
        cell = {case: ("-" if s[case]["effect_se"] is None else f"{s[case]['effect_se']:.3g} SE = {_num(s[case]['effect'])}")
                for case in CASES}
        lines.append(f"| {name} | {c['source']} | {_num(c['se'])} | {_pct(c['false_holds']['alone'])} / "
                     f"{_pct(c['false_holds']['all_true'])} | {cell['alone']} | {cell['all_true']} |")
    for name, c in result["claims"].items():
        lines += ["", f"{name}:" if c.get("measured", True) else f"{name} (NOT MEASURED: a grid in SE units, "
                  f"{c['k']} seeds x {c['n_scenes']} scenes, {c['draws']} draws):", ""]
        if c.get("measured", True):
            lines += ["| effect (SE) | effect | holds before Holm | alone | all true | interval fails | a seed fails | McNemar fails |",
                      "|---|---|---|---|---|---|---|---|"]
            for p in c["grid"]:
                g = p["guard_failed"]
                lines.append(f"| {p['effect_se']:g} | {_num(p['effect'])} | {_pct(p['holds_before_holm'])} | "
                             f"{_pct(p['holds_alone'])} | {_pct(p['holds_all_true'])} | {_pct(g['interval'])} | "
                             f"{_pct(g['every_seed'])} | {_pct(g['mcnemar']) if c['binary'] else '-'} |")
        else:
            effects = [p["effect_se"] for p in c["rows"][0]["grid"]]
            lines += ["| SE share seed / scene / residual | " + " | ".join(f"{e:g} SE" for e in effects)
                      + " | smallest, alone | all true |", "|---|" + "---|" * (len(effects) + 2)]
            for r in c["rows"]:
                sh, sm = r["se_share"], r["smallest_effect_se_interpolated"]
                cells = " | ".join(f"{_pct(p['holds_alone'])} / {_pct(p['holds_all_true'])}" for p in r["grid"])
                lines.append(f"| {sh['seed']:g} / {sh['scene']:g} / {sh['residual']:g} | {cells} | "
                             f"{_num(sm['alone'])} SE | {_num(sm['all_true'])} SE |")
    return "\n".join(lines)


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _shares(text: str) -> list[tuple[float, float]]:
    out = []
    for part in text.split(";"):
        seed, scene = (float(x) for x in part.split("/"))
        if seed < 0 or scene < 0 or seed + scene > 1:
            raise SystemExit(f"--grid-shares: {part!r} is not seed/scene shares summing to at most 1")
        out.append((seed, scene))
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--components", type=Path, required=True, help="a reproduce.json (or a JSON of its shape)")
    ap.add_argument("--out", type=Path, help="the json to write")
    ap.add_argument("--seeds", type=int, default=5, help="seeds of the simulated run (the confirmatory run: 5)")
    ap.add_argument("--draws", type=int, default=2000)
    ap.add_argument("--rng", type=int, default=2026)
    ap.add_argument("--effects", default=",".join(f"{x:g}" for x in DEFAULT_EFFECTS), help="in standard errors")
    ap.add_argument("--target", type=float, default=0.8)
    ap.add_argument("--tol", type=float, default=0.125, help="bisection tolerance, standard errors")
    ap.add_argument("--grid-draws", type=int, default=500)
    ap.add_argument("--grid-scenes", type=int, default=50)
    ap.add_argument("--grid-effects", default="0,1,2,3,4,5,6,8")
    ap.add_argument("--grid-shares", default=";".join(f"{a:g}/{b:g}" for a, b in DEFAULT_SHARES),
                    help="seed/scene shares of the standard error's square, ';'-separated")
    args = ap.parse_args(argv)
    t0, c0 = time.time(), time.process_time()
    report = json.loads(args.components.read_text(encoding="utf-8"))
    primary = report.get("primary") or PRIMARY
    primaries = list(primary.values())
    effects = _floats(args.effects)
    if 0.0 not in effects:
        effects = [0.0, *effects]
    claims: dict[str, Any] = {}
    for name in primaries:
        spec = claim_spec(report, name)
        if spec is None:
            claims[name] = {"measured": False, "why": f"{args.components.name} stores no components for {name}",
                            **unmeasured_grid(name, primaries, args.seeds, args.grid_scenes, _shares(args.grid_shares),
                                              _floats(args.grid_effects), args.grid_draws, args.rng, args.target)}
        else:
            claims[name] = {"measured": True, **power_of_claim(name, spec, primaries, args.seeds, effects, args.draws,
                                                                args.rng, args.target, args.tol)}
    result = {"components_file": str(args.components), "components_sha256": _sha(args.components),
              "components_run": report.get("run"), "primary": primary, "primaries": primaries, "seeds": args.seeds,
              "draws": args.draws, "rng": args.rng, "target": args.target, "tol_se": args.tol, "alpha": ALPHA,
              "holm_cases": {"alone": "the other primaries p = 1, fail: this claim's Holm p = 3 p",
                             "all_true": "the other primaries p = 0, hold: this claim's Holm p = p"},
              "n_boot": 1, "script_sha256": _sha(Path(__file__)), "git_head": _git_head(),
              "command": " ".join(["python scripts/power_primary_claims.py", *(sys.argv[1:] if argv is None else argv)]),
              "claims": claims}
    result["cpu_seconds"] = round(time.process_time() - c0, 1)
    result["wall_seconds"] = round(time.time() - t0, 1)
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(markdown(result))
    print(f"\n{result['cpu_seconds']} CPU s, {result['wall_seconds']} s wall")
    return result


if __name__ == "__main__":
    main()

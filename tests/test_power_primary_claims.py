"""scripts/power_primary_claims.py: the standard error, the Holm cases and the 0/1 tables by hand, and
the simulated false-holds rate and power on a hand-made components file (a few seconds)."""

import json
import math

import numpy as np
import pytest

from laviplan.metrics.inference import procedure_claim

PRIMARIES = ["laviplan.ade_hard", "advisor.bar_vs_sip_same_steps", "planner.rft_vs_same_steps"]


def test_standard_error_by_hand(load_script):
    # seed 0.002 / 5 = 0.0004, scene 0.12 / 300 = 0.0004, residual 0.15 / 1500 = 0.0001: sqrt(0.0009) = 0.03
    mod = load_script("power_primary_claims")
    assert mod.standard_error({"seed": 0.002, "scene": 0.12, "residual": 0.15}, 5, 300) == pytest.approx(0.03)
    # the stored 3-seed standard errors of the 2026-12-24 run come back from their components (k = 3)
    assert mod.standard_error({"seed": 8.9e-05, "scene": 0.000209, "residual": 0.012228}, 3, 300) == pytest.approx(
        0.006629, abs=2e-6)


def test_holm_cases_by_hand(load_script):
    """Three primaries: alone, a claim's Holm p is 3 p; with the other two at p = 0 it is p."""
    mod = load_script("power_primary_claims")
    name = PRIMARIES[2]

    def claim(p, holds=True):
        return {"p": p, "holds": holds, "holds_reason": "every guard"}

    assert mod.holm_holds(name, claim(0.01), PRIMARIES, "alone") == (True, 0.03)
    assert mod.holm_holds(name, claim(0.01), PRIMARIES, "all_true") == (True, 0.01)
    assert mod.holm_holds(name, claim(0.02), PRIMARIES, "alone") == (False, 0.06)
    assert mod.holm_holds(name, claim(0.02), PRIMARIES, "all_true") == (True, 0.02)
    assert mod.holm_holds(name, claim(0.001, holds=False), PRIMARIES, "all_true") == (False, 0.001)


def test_the_bootstrap_enters_no_guard(load_script):
    """holds, p and holds_reason of procedure_claim are the same with 1 and 500 bootstrap draws."""
    mod = load_script("power_primary_claims")
    rng = np.random.default_rng(3)
    comp = {"seed": 0.0002, "scene": 0.03, "residual": 0.2}
    ids = [f"s{i}" for i in range(300)]
    for binary in (False, True):
        for mu in (0.0, 0.02, 0.05):
            a, b = mod.simulate_table(comp, 5, 300, mu, binary, rng)
            one, many = (procedure_claim({s: (ids, a[s], b[s]) for s in range(5)}, "higher", binary=binary, n_boot=nb)
                         for nb in (1, 500))
            assert (one["holds"], one["p"], one["holds_reason"]) == (many["holds"], many["p"], many["holds_reason"])


def test_binary_tables_carry_the_components(load_script):
    mod = load_script("power_primary_claims")
    # no seed or scene part: every cell's discordance is the residual, q = c = 0.25, m = 0
    assert mod.discordance_offset({"seed": 0.0, "scene": 0.0, "residual": 0.25}, 0.0) == 0.25
    # with a scene part of variance 0.04 (sd 0.2): E|m| = 0.2 sqrt(2 / pi), E m^2 = 0.04
    assert mod.discordance_offset({"seed": 0.0, "scene": 0.04, "residual": 0.25}, 0.0) == pytest.approx(
        0.25 - 0.2 * math.sqrt(2 / math.pi) + 0.04)
    comp = {"seed": 0.0004, "scene": 0.03, "residual": 0.22}
    rng = np.random.default_rng(5)
    est = {key: 0.0 for key in comp}
    draws = 300
    for _ in range(draws):
        a, b = mod.simulate_table(comp, 5, 300, 0.03, True, rng)
        assert set(np.unique(a)) <= {0.0, 1.0} and set(np.unique(b)) <= {0.0, 1.0}
        for key, v in mod.anova_components(b - a).items():
            est[key] += v / draws
    assert est["residual"] == pytest.approx(0.22, rel=0.02)
    assert est["scene"] == pytest.approx(0.03, rel=0.1)
    assert est["seed"] == pytest.approx(0.0004, abs=0.0002)


def test_power_on_a_hand_made_components_file(tmp_path, load_script):
    """A continuous claim (components of its own seeds) and a 0/1 claim (components under all_seeds),
    LaViPlan's without any: at effect 0 the claims hold in at most 5 % of 150 runs in every Holm case;
    the power rises with the effect; alone needs the larger effect; LaViPlan gets the unmeasured grid."""
    mod = load_script("power_primary_claims")
    report = {"primary": dict(zip(("laviplan", "advisor", "planner"), PRIMARIES)), "claims": {
        "planner.rft_vs_same_steps": {"better": "higher", "binary": False, "n_scenes": 300, "seeds": [0, 1, 2],
                                      "components": {"seed": 1e-4, "scene": 2e-4, "residual": 0.012}},
        "advisor.bar_vs_sip_same_steps": {"better": "higher", "binary": True, "n_scenes": 300, "components": None,
                                          "all_seeds": {"better": "higher", "n_scenes": 300, "seeds": [0, 1, 2],
                                                        "components": {"seed": 1e-4, "scene": 0.03, "residual": 0.23}}}}}
    src = tmp_path / "report.json"
    src.write_text(json.dumps(report))
    out = tmp_path / "power.json"
    res = mod.main(["--components", str(src), "--out", str(out), "--draws", "150", "--effects", "0,2,6",
                    "--tol", "10", "--grid-draws", "40", "--grid-effects", "0,8", "--grid-shares", "0.5/0"])
    assert json.loads(out.read_text())["claims"].keys() == set(PRIMARIES)
    lav = res["claims"]["laviplan.ade_hard"]
    assert lav["measured"] is False and lav["better"] == "lower" and lav["rows"][0]["grid"][0]["holds_all_true"] <= 0.1
    for name in PRIMARIES[1:]:
        c = res["claims"][name]
        assert c["measured"] and c["k"] == 5
        assert all(v <= 0.05 for v in c["false_holds"].values()), c["false_holds"]
        rates = [p["holds_all_true"] for p in c["grid"]]
        assert rates[0] < rates[1] < rates[2] and rates[2] >= 0.8, rates
        assert all(p["holds_alone"] <= p["holds_all_true"] for p in c["grid"])
        s = c["smallest_effect"]
        assert s["all_true"]["effect_se"] <= s["alone"]["effect_se"]
        assert s["all_true"]["effect"] == pytest.approx(s["all_true"]["effect_se"] * c["se"], rel=1e-4)
    assert res["claims"]["advisor.bar_vs_sip_same_steps"]["source"].endswith("/all_seeds/components")
    assert res["claims"]["planner.rft_vs_same_steps"]["se"] == pytest.approx(
        math.sqrt(1e-4 / 5 + 2e-4 / 300 + 0.012 / 1500), abs=1e-6)

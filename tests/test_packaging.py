"""Import hygiene, the CLI surface, and every shipped config."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.config import load_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("module", ["laviplan", "laviplan.rewards", "laviplan.metrics", "laviplan.actions", "laviplan.cli"])
def test_light_modules_do_not_import_torch(module):
    code = (
        f"import sys, {module}; heavy = [m for m in ('torch', 'transformers', 'trl', 'peft') if m in sys.modules];"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{module} imports {out.stdout.strip()}"


def shipped_configs():
    return sorted(p for p in (ROOT / "configs").rglob("*.yaml") if "accelerate" not in p.parts)


def test_there_are_shipped_configs():
    assert shipped_configs()


#: The command named in a shipped config's header comment -> the config class that command loads.
COMMAND_CONFIGS = {
    "laviplan sft": "laviplan.train.sft_config:SFTRunConfig",
    "laviplan rft": "laviplan.train.rft_config:RFTConfig",
    "laviplan diffusion pretrain": "laviplan.train.diffusion_config:DiffusionPretrainConfig",
    "laviplan diffusion rft": "laviplan.train.diffusion_config:DiffusionRFTConfig",
    "laviplan reproduce": "laviplan.reproduce.config:ReproduceConfig",
}
#: Configs that no command reads whole (loaded in Python).
PYTHON_CONFIGS = {"configs/laviplan/default_rewards.yaml": "laviplan.rewards.config:RewardsConfig",
                  **{f"configs/demo/{stage}.yaml": f"laviplan.pipeline.stage_config:{cls}" for stage, cls in (
                      ("laviplan", "LaViPlanStage"), ("advisor", "AdvisorStage"), ("planner", "PlannerStage"),
                      ("scenes", "ScenesStage"), ("quick", "QuickStages"))}}


def config_class(path: Path):
    """The class of a shipped config: from the command its header runs it with, which every
    shipped config states (``# laviplan sft --config configs/...``)."""
    import importlib
    import re

    rel = str(path.relative_to(ROOT))
    target = PYTHON_CONFIGS.get(rel)
    if target is None:
        header = "".join(line for line in path.read_text().splitlines(True) if line.startswith("#"))
        m = re.search(r"(laviplan (?:diffusion )?\w+) --config " + re.escape(rel), header)
        assert m, f"{rel}: the header comment must give the command that runs it"
        target = COMMAND_CONFIGS[m.group(1)]
    module, _, cls = target.partition(":")
    return getattr(importlib.import_module(module), cls)


@pytest.mark.parametrize("path", shipped_configs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_config_loads(path):
    load_config(config_class(path), path)


def test_config_modules_import_without_torch_or_transformers():
    """Validating a recipe needs neither torch nor transformers: every config module imports with
    both blocked."""
    modules = sorted({t.partition(":")[0] for t in [*COMMAND_CONFIGS.values(), *PYTHON_CONFIGS.values()]})
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'transformers', 'trl', 'peft', 'accelerate'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        f"import {', '.join(modules)}\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_metrics_import_nothing_from_rewards():
    """Layers: metrics sit below rewards, so importing them must not load any rewards module."""
    code = "import sys, laviplan.metrics; print([m for m in sys.modules if m.startswith('laviplan.rewards')])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


#: Layers, low to high: a module may import its own package and lower layers only (any import,
#: module-level or inside a function).
LAYERS = {
    "config": 0, "actions": 0, "threads": 0, "answers": 1, "metrics": 2, "data": 3, "rewards": 3,
    "models": 4, "viz": 4, "train": 5, "eval": 6, "pipeline": 7, "demo": 8, "reproduce": 9, "cli": 10,
}


def test_no_module_imports_a_layer_above_it():
    import ast

    src = ROOT / "src" / "laviplan"
    bad = []
    for path in sorted(src.rglob("*.py")):
        rel = path.relative_to(src)
        own = rel.parts[0].removesuffix(".py") if len(rel.parts) > 1 or rel.stem != "__init__" else None
        if own is None:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else (
                [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            for name in names:
                parts = name.split(".")
                if parts[0] != "laviplan" or len(parts) < 2 or parts[1] == own:
                    continue
                if LAYERS[parts[1]] >= LAYERS[own]:
                    bad.append(f"{rel}:{node.lineno} imports {name}")
    assert not bad, "\n".join(bad)


#: The longest a source file may be: past it, a file holds several concerns (split it by concern).
MAX_LINES = 700


def test_no_source_file_is_over_max_lines():
    """Every ``.py`` file under ``src/laviplan`` has at most :data:`MAX_LINES` lines."""
    long = {str(p.relative_to(ROOT)): n for p in sorted((ROOT / "src" / "laviplan").rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines (split by concern): {long}"


def import_graph(src: Path) -> dict[str, set[str]]:
    """Module -> the laviplan modules it imports, at module level or inside a function
    (``from pkg import name`` counts as ``pkg.name`` where that is a module, else as ``pkg``)."""
    import ast

    files = {}
    for path in sorted(src.rglob("*.py")):
        parts = ("laviplan", *path.relative_to(src).with_suffix("").parts)
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges = graph.setdefault(mod, set())
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                edges.update(a.name for a in node.names if a.name in files)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                for a in node.names:
                    target = f"{base}.{a.name}" if f"{base}.{a.name}" in files else base
                    if target in files and target != mod:
                        edges.add(target)
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (``[a, b, ..., a]``) per strongly connected group of modules that import each other."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    groups: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while True:
                w = stack.pop()
                on.discard(w)
                group.add(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for group in groups:  # a shortest way back to the start, inside the group
        start = min(group)
        paths, seen = [[start]], {start}
        while paths:
            path = paths.pop(0)
            nxt = sorted(w for w in graph[path[-1]] if w in group)
            if start in nxt:
                cycles.append([*path, start])
                break
            for w in nxt:
                if w not in seen:
                    seen.add(w)
                    paths.append([*path, w])
    return cycles


def test_import_cycles_are_found():
    """a -> b -> c -> a (c's import inside a function) is one cycle; d -> a is not in it."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "laviplan"
        (src / "pkg").mkdir(parents=True)
        (src / "__init__.py").write_text("")
        (src / "pkg" / "__init__.py").write_text("")
        (src / "pkg" / "a.py").write_text("from laviplan.pkg import b\n")
        (src / "pkg" / "b.py").write_text("from .c import X\n")
        (src / "pkg" / "c.py").write_text("X = 1\ndef f():\n    import laviplan.pkg.a\n")
        (src / "pkg" / "d.py").write_text("from laviplan.pkg.a import b\n")
        graph = import_graph(src)
        assert graph["laviplan.pkg.d"] == {"laviplan.pkg.a"}
        assert import_cycles(graph) == [["laviplan.pkg.a", "laviplan.pkg.b", "laviplan.pkg.c", "laviplan.pkg.a"]]


#: Import cycles that exist today, each with where it is: the test fails on any other cycle, and on
#: one of these once it is gone (so the entry is removed with the cycle).
KNOWN_CYCLES: dict[frozenset, str] = {}


def test_no_import_cycles():
    """No two modules of the package import each other, directly or through others."""
    cycles = import_cycles(import_graph(ROOT / "src" / "laviplan"))
    new = [c for c in cycles if frozenset(c) not in KNOWN_CYCLES]
    assert not new, "import cycles:\n" + "\n".join(" -> ".join(c) for c in new)
    gone = set(KNOWN_CYCLES) - {frozenset(c) for c in cycles}
    assert not gone, f"no longer a cycle, remove it from KNOWN_CYCLES: {[sorted(g) for g in gone]}"


def _commands(group, prefix=()):
    """Every (sub)command path of a Typer app, e.g. ("eval", "roadwork")."""
    import typer.main

    click_group = typer.main.get_command(group)
    out = []

    def walk(cmd, path):
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, (*path, name))
        else:
            out.append(path)

    walk(click_group, prefix)
    return out


@pytest.mark.parametrize("path", _commands(app), ids=" ".join)
def test_every_subcommand_has_help(path):
    res = CliRunner().invoke(app, [*path, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage:" in res.output and len(res.output.splitlines()) > 3


def test_cli_help_and_env():
    runner = CliRunner()
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0 and "demo" in res.output and "env" in res.output
    res = runner.invoke(app, ["env"])
    assert res.exit_code == 0 and "torch" in res.output and "device" in res.output


def test_demo_writes_summary(tmp_path):
    res = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--stage", "rewards"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    cases = {c["case"]: c for c in summary["rewards"]["cases"]}
    assert cases["exact"]["total"] == 1.0
    assert cases["off by 4 px"]["planning"] > cases["off by 20 px"]["planning"] > cases["garbage"]["planning"]
    assert "laviplan" not in summary  # only the requested stage ran
    res = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--stage", "nope"])
    assert res.exit_code == 2 and "unknown demo stage" in res.output


def test_demo_runs_the_laviplan_stage_in_a_second_process(tmp_path):
    """On 2+ cores the laviplan stage runs beside the others; its block lands in the summary in
    stage order, with its own seconds and its log."""
    from laviplan.demo import run_demo

    summary = run_demo(tmp_path, seed=0, stages=["laviplan", "rewards"], parallel=True)
    assert list(summary)[:3] == ["seed", "laviplan", "rewards"]
    assert summary["laviplan"]["rft_diagnostics"]["steps"] == 2 and summary["laviplan"]["arms"]["equal"]
    assert summary["seconds"]["laviplan"] > 0 and summary["seconds"]["wall"] > 0
    assert (tmp_path / "laviplan_stage.log").is_file()
    assert json.loads((tmp_path / "summary.json").read_text())["laviplan"]["common_ground"]["n"] == 8

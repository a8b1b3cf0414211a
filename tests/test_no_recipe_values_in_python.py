"""No recipe value in the Python of the stages, the demo or reproduce: they live in YAML.

``laviplan.pipeline`` (the stages), ``laviplan.demo`` and ``laviplan.reproduce`` run the shipped
recipes (``configs/laviplan/``, ``configs/advice/``) with the overrides of ``configs/demo/*.yaml``
and ``configs/reproduce.yaml``. A number or a bool that feeds a training config belongs there, next
to its reason, never in the code. The rule, on the syntax tree of every module of those packages:

1. *A settings table*: a module-level assignment whose value is a dict display holding, at any
   depth of nested dict / list / tuple displays, a numeric or bool literal as a value
   (``SETUP = {"sft_lr": 2e-3}``, ``RFT_TRAIN = {"lr": 1e-4}``).
2. *A literal in config-building code*: inside a function that names a training config class
   (``SFTRunConfig``, ``RFTConfig``, ``DiffusionPretrainConfig``, ``DiffusionRFTConfig``,
   ``DiTConfig``, ``SamplerConfig``) or calls ``load_config`` / ``recipe`` / ``model_validate``,
   a numeric or bool literal that is directly a dict display's value, a keyword argument's value
   in a call of one of those classes or functions, or a parameter's default
   (``{"logging_steps": 10}``, ``SamplerConfig(num_steps=10)``, ``def _sft(..., lr=2e-3)``).
3. *A literal override*: anywhere but a docstring, a string literal (or the literal part of an
   f-string) of the form ``dotted.key=<number | true | false | null>`` (``"train.save_steps=100000"``).

A value derived from another config (``f"train.lr={dag.train.lr}"``) or a rule over a config's
value (``max(steps // 2, 1)``) is not a literal of these forms and passes. ``None`` is no value.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "demo", "reproduce")
CONFIG_CLASSES = {"SFTRunConfig", "RFTConfig", "DiffusionPretrainConfig", "DiffusionRFTConfig", "DiTConfig",
                  "SamplerConfig"}
BUILDERS = {"load_config", "recipe", "model_validate"}
OVERRIDE = re.compile(r"(?:^|[\s\"'])[A-Za-z_]\w*(?:\.\w+)+=(?:-?\d|true\b|false\b|null\b|True\b|False\b|None\b)")


def _is_value(node: ast.AST) -> bool:
    """A numeric or bool literal (``-1`` too)."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        node = node.operand
    return isinstance(node, ast.Constant) and isinstance(node.value, (bool, int, float))


def _table_values(node: ast.AST) -> list[ast.AST]:
    """Numeric / bool literals held as values by a (nested) dict / list / tuple display."""
    if isinstance(node, ast.Dict):
        items = node.values
    elif isinstance(node, (ast.List, ast.Tuple, ast.Set)):
        items = node.elts
    else:
        return []
    out = []
    for v in items:
        out += [v] if _is_value(v) else _table_values(v)
    return out


def _callee(call: ast.Call) -> str:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""


def _builds_configs(fn: ast.AST) -> bool:
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and node.id in CONFIG_CLASSES | BUILDERS:
            return True
        if isinstance(node, ast.Attribute) and node.attr in CONFIG_CLASSES | BUILDERS:
            return True
        if isinstance(node, ast.alias) and node.name in CONFIG_CLASSES:
            return True
    return False


def recipe_literals(source: str, name: str = "<source>") -> list[str]:
    """Every breach of the module docstring's rules in ``source``, as ``name:line: what``."""
    tree = ast.parse(source)
    bad: list[str] = []
    for node in tree.body:  # rule 1
        value = node.value if isinstance(node, (ast.Assign, ast.AnnAssign)) else None
        if isinstance(value, ast.Dict):
            bad += [f"{name}:{v.lineno}: a settings table holds {ast.unparse(v)}" for v in _table_values(value)]
    for fn in ast.walk(tree):  # rule 2
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or not _builds_configs(fn):
            continue
        defaults = [*fn.args.defaults, *[d for d in fn.args.kw_defaults if d is not None]]
        bad += [f"{name}:{d.lineno}: {fn.name}() defaults a parameter to {ast.unparse(d)}" for d in defaults if _is_value(d)]
        for node in ast.walk(fn):
            if isinstance(node, ast.Dict):
                bad += [f"{name}:{v.lineno}: {fn.name}() sets {ast.unparse(k) if k else '**'}: {ast.unparse(v)}"
                        for k, v in zip(node.keys, node.values) if _is_value(v)]
            elif isinstance(node, ast.Call) and _callee(node) in CONFIG_CLASSES | BUILDERS:
                bad += [f"{name}:{kw.value.lineno}: {fn.name}() passes {kw.arg}={ast.unparse(kw.value)}"
                        for kw in node.keywords if _is_value(kw.value)]
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):  # rule 3
        if (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
                and OVERRIDE.search(node.value)):
            bad.append(f"{name}:{node.lineno}: a literal override {node.value!r}")
    return bad


def test_the_stages_demo_and_reproduce_hold_no_recipe_value():
    src = ROOT / "src" / "laviplan"
    bad = []
    for package in PACKAGES:
        for path in sorted((src / package).rglob("*.py")):
            bad += recipe_literals(path.read_text(), str(path.relative_to(ROOT)))
    assert not bad, "recipe values belong in configs/ (see this test's docstring):\n" + "\n".join(bad)


def test_the_rule_catches_the_tables_and_overrides_it_forbids():
    """Excerpts of the stage code before its values moved to configs/demo/ (the demo's ``SETUP``,
    the planner's ``RFT_TRAIN`` and its ``_configs``, the advisor's overrides) each breach a rule;
    a derived value and a rule over a config's value do not."""
    before = '''
SETUP = {"scenes": 1000, "model": {"hidden_size": 64}, "sft_lr": 2e-3, "rft_set_seed": None}
RFT_TRAIN = {"scenes_per_step": 8, "kl_coef": 1.0}
ARM_RECIPES = {"rft": {"sampler": {"stochastic_last_step": True}}}

def _configs(work, steps):
    from laviplan.train.diffusion_config import DiffusionPretrainConfig
    return DiffusionPretrainConfig.model_validate({"train": {"steps": steps, "batch_size": 64}})

def _sft(model, lr: float = 2e-3):
    from laviplan.train.sft_config import SFTRunConfig
    return SFTRunConfig(lr=lr, warmup=0.03)

def _train_same_steps(setup):
    return [f"train.max_steps={setup['dag_steps']}", "train.warmup_ratio=0.0", "data.options.qa_rows=false"]
'''
    found = recipe_literals(before)
    for what in ('holds 1000', 'holds 64', 'holds 0.002', 'holds 8', 'holds 1.0', 'holds True',
                 "_configs() sets 'batch_size': 64", "_sft() defaults a parameter to 0.002",
                 "_sft() passes warmup=0.03", "'train.warmup_ratio=0.0'", "'data.options.qa_rows=false'"):
        assert any(what in f for f in found), (what, found)
    assert len(found) == 11, found  # rft_set_seed None, steps=steps and the derived max_steps pass
    after = '''
def _configs(cfg, steps):
    from laviplan.train.diffusion_config import DiffusionRFTConfig
    rft = recipe(DiffusionRFTConfig, cfg.path, cfg.arms, paths=[f"train.lr_replay={cfg.out}"])
    rft.train.eval_every = max(rft.train.steps // 2, 1)
    return [f"train.lr={rft.train.lr}", "data.options.scene_split=dag"]
'''
    assert recipe_literals(after) == []

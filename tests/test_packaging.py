"""Import hygiene, the CLI surface, and every shipped config."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from laviplan.cli import app
from laviplan.config import config_class_for, load_config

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


@pytest.mark.parametrize("path", shipped_configs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_config_loads(path):
    cls = config_class_for(path)
    load_config(cls, path)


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

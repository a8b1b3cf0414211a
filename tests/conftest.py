"""Test isolation: every cache goes to a temporary folder and nothing touches the network."""

import importlib.util
import os
import tempfile
from pathlib import Path

import pytest

_CACHE = tempfile.mkdtemp(prefix="laviplan-test-cache-")
for _key, _val in {
    "HF_HOME": os.path.join(_CACHE, "hf"),
    "HF_DATASETS_CACHE": os.path.join(_CACHE, "hf", "datasets"),
    "TRANSFORMERS_CACHE": os.path.join(_CACHE, "hf", "transformers"),
    "XDG_CACHE_HOME": os.path.join(_CACHE, "xdg"),
    "MPLCONFIGDIR": os.path.join(_CACHE, "matplotlib"),
    "MPLBACKEND": "Agg",
    "HF_HUB_OFFLINE": "1",
    "HF_DATASETS_OFFLINE": "1",
    "TRANSFORMERS_OFFLINE": "1",
    "WANDB_MODE": "disabled",
    "TOKENIZERS_PARALLELISM": "false",
    "LAVIPLAN_DEMO_QUICK": "1",  # demo stages shrink to seconds inside tests
    "LAVIPLAN_THREADS": "1",  # every run one torch thread: the same numbers whatever else runs beside the tests
}.items():
    os.environ[_key] = _val



@pytest.fixture
def load_script():
    """``load_script("sweep_dag_dev")``: the module of ``scripts/<name>.py`` (scripts are no package)."""

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load

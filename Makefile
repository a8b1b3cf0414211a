# The two commands the README leads with: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.install-stamp
TORCH  := torch==2.13.0

.PHONY: demo test test-slow bench lint install clean reproduce

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch goes in first and pinned: an unpinned resolve would pull a multi-GB CUDA wheel.
$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/pip install -q $(TORCH)
	$(BIN)/pip install -q -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/laviplan demo

# The papers' claims over 5 seeds with 95 % intervals about the training procedure (outputs/reproduce/reproduce.json).
reproduce: $(STAMP)
	$(BIN)/laviplan reproduce --config configs/reproduce.yaml --out outputs/reproduce

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check src tests scripts

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python scripts/bench_rewards.py
	PYTHONPATH=src $(BIN)/python scripts/bench_rft.py

clean:
	rm -rf $(VENV) outputs .pytest_cache

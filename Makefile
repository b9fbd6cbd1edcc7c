# `make demo`: set up .venv and run the demo; `make test`: set up .venv with test extras and run pytest.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test clean train-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.core: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.dev: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@ $(VENV)/.core

demo: $(VENV)/.core
	$(BIN)/fruitloc demo --out demo_out

test: $(VENV)/.dev
	$(BIN)/python -m pytest

# Training (optional, heavy): a separate venv with torch and ultralytics, offline.
train-venv: .venv-train/bin/python
.venv-train/bin/python:
	$(PYTHON) -m venv .venv-train
	.venv-train/bin/pip install --quiet -e ".[train]"
	.venv-train/bin/pip install --quiet --no-deps ultralytics

clean:
	rm -rf $(VENV) demo_out

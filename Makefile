# `make demo`: set up .venv and run the demo; `make test`: set up .venv with every test
# dependency (torch and ultralytics included) and run ruff, the tests and the doctests;
# `make docs`: build the documentation site (MkDocs, strict) into site/.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Ultralytics goes in with --no-deps: its opencv-python would replace the headless OpenCV.
ULTRALYTICS := ultralytics==8.4.190

.PHONY: demo test lint docs bench clean train-venv proto

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.core: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.dev: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e ".[dev]"
	$(BIN)/pip install --quiet --no-deps $(ULTRALYTICS)
	touch $@ $(VENV)/.core

$(VENV)/.docs: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e ".[docs]"
	touch $@

demo: $(VENV)/.core
	$(BIN)/fruitloc demo --out demo_out

lint: $(VENV)/.dev
	$(BIN)/ruff check src tests bench

test: lint
	$(BIN)/python -m pytest

docs: $(VENV)/.docs
	$(BIN)/mkdocs build --strict --site-dir site

# The service's generated gRPC code, from its published .proto (grpcio-tools, once per change).
proto: $(VENV)/.dev
	$(BIN)/pip install --quiet grpcio-tools==1.86.0
	$(BIN)/python -m grpc_tools.protoc -I src --python_out=src --grpc_python_out=src \
		src/fruitloc/service/locator.proto

# The benchmarks (long; not run by CI): results go to bench/results/, stamped.
bench: $(VENV)/.dev
	$(BIN)/python bench/stereo.py
	$(BIN)/python bench/timing.py

# Training (optional, heavy): a separate venv with torch and ultralytics, offline.
train-venv: .venv-train/bin/python
.venv-train/bin/python:
	$(PYTHON) -m venv .venv-train
	.venv-train/bin/pip install --quiet -e ".[train]"
	.venv-train/bin/pip install --quiet --no-deps $(ULTRALYTICS)

clean:
	rm -rf $(VENV) demo_out site

# multigrasp: `make help` lists the targets.
PY ?= python3
VENV ?= .venv
# A CPU build of torch keeps the install small on CPU machines; on a GPU machine run
# `make setup TORCH=torch` (or any torch >= 2.1 you already have).
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin

.PHONY: help setup demo synth-demo test test-slow test-all lint format

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' Makefile | awk -F':.*## ' '{printf "  %-10s %s\n", $$1, $$2}'

$(BIN)/multigrasp: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -e ".[dev]"
	@touch $@

setup: $(BIN)/multigrasp  ## create .venv and install multigrasp with its test tools

demo: setup  ## the main job: recall with the shipped model on the shipped sample frames
	$(BIN)/multigrasp recall --samples --out out/demo

synth-demo: setup  ## synthesise a small dataset and write its preview figure
	$(BIN)/multigrasp synth --out out/synth-demo --objects 8 --workers 2
	$(BIN)/multigrasp show out/synth-demo

test: setup  ## run the test suite (slow tests excluded)
	$(BIN)/python -m pytest -q

test-slow: setup  ## run only the slow tests (toy learning, two-rank DDP, fine-tuning)
	$(BIN)/python -m pytest -q -m slow

test-all: setup  ## run every test, the slow ones too
	$(BIN)/python -m pytest -q -m "slow or not slow"

lint: setup  ## ruff lint and format check
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

format: setup  ## apply ruff formatting
	$(BIN)/ruff format src tests benchmarks
	$(BIN)/ruff check --fix src tests benchmarks

# multigrasp: `make help` lists the targets.
PY ?= python3
VENV ?= .venv
# torch is installed first, on its own: TORCH names it and TORCH_INDEX where to take it
# from. The default takes torch 2.13.0 from the configured index (on the project's CI
# machines a CPU build of it is on disk). On an ordinary CPU machine PyPI's torch is a
# CUDA build of several GB: `make setup TORCH=torch TORCH_INDEX=https://download.pytorch.org/whl/cpu`
# takes PyTorch's own CPU build instead; on a GPU machine `make setup TORCH=torch`.
TORCH ?= torch==2.13.0
TORCH_INDEX ?=
BIN := $(VENV)/bin

.PHONY: help setup demo synth-demo test test-slow test-all lint format

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' Makefile | awk -F':.*## ' '{printf "  %-10s %s\n", $$1, $$2}'

$(BIN)/multigrasp: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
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

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: install test lint bench clean

install:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# The CPU build of torch first: a looser requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e ".[dev]"

test:
	$(BIN)/python -m pytest

lint:
	$(BIN)/ruff check dexgen gqcnn tests benchmarks

bench:
	$(BIN)/python -m benchmarks.bench_quality
	$(BIN)/python -m benchmarks.bench_labels
	$(BIN)/python -m benchmarks.bench_render

clean:
	rm -rf $(VENV) build *.egg-info

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: install test lint bench dataset train evaluate clean

install:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# The CPU build of torch first: a looser requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install torch==2.13.0
	# The tested versions of everything else (constraints.txt), then this project with its extras.
	$(BIN)/pip install -c constraints.txt -e ".[dev]"

test:
	$(BIN)/python -m pytest

lint:
	$(BIN)/ruff check dexgen gqcnn tests benchmarks

bench:
	$(BIN)/python -m benchmarks.bench_quality
	$(BIN)/python -m benchmarks.bench_labels
	$(BIN)/python -m benchmarks.bench_render
	$(BIN)/python -m benchmarks.bench_dataset
	$(BIN)/python -m benchmarks.bench_on_policy
	$(BIN)/python -m benchmarks.bench_train --dataset data/datasets/default
	$(BIN)/python -m benchmarks.bench_plan
	$(BIN)/python -m benchmarks.bench_physics

TRAIN_OBJECTS ?= 600
HELDOUT_OBJECTS ?= 50
WORKERS ?= 2

data/meshes/train/manifest.json:
	$(BIN)/dexgen meshes generate data/meshes/train -n $(TRAIN_OBJECTS) -s 0 --workers $(WORKERS)

data/meshes/heldout/manifest.json:
	$(BIN)/dexgen meshes generate data/meshes/heldout -n $(HELDOUT_OBJECTS) -s 1 --workers $(WORKERS)

# The default dataset from the built-in procedural objects (no download); resumable.
dataset: data/meshes/train/manifest.json data/meshes/heldout/manifest.json
	$(BIN)/dexgen generate configs/default.yaml --out data/datasets/default --workers $(WORKERS)
	$(BIN)/dexgen inspect data/datasets/default > data/datasets/default/inspect.txt
	$(BIN)/dexgen show data/datasets/default --out data/datasets/default/datapoints.png
	tail -n 1 data/datasets/default/inspect.txt

# The default GQ-CNN: pretrained on every row of the default dataset, then fine-tuned on the
# planner's own candidates (its image-sampled rows); then its analysis. Resumes an interrupted run.
train:
	test -f data/datasets/default/manifest.json || $(MAKE) dataset
	$(BIN)/gqcnn train configs/train.yaml --dataset data/datasets/default --out data/models/default_pretrained --resume
	$(BIN)/gqcnn train configs/finetune.yaml --dataset data/datasets/default --out data/models/default --resume
	$(BIN)/gqcnn analyze data/models/default data/datasets/default > data/models/default/analysis_stdout.json
	python3 -c "import json; s=json.load(open('data/models/default/analysis.json')); print({k: s[k] for k in ('gqcnn', 'logistic_baseline')})"

# The policy and its baselines on the built-in held-out procedural objects.
evaluate:
	test -f data/models/default/baseline_logistic.json || $(MAKE) train
	$(BIN)/gqcnn evaluate data/models/default --meshes data/meshes/heldout --trials 200 --seed 0 --workers $(WORKERS) --out data/evaluations/default
	cat data/evaluations/default/report.md | head -12

clean:
	rm -rf $(VENV) build *.egg-info

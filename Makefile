PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: install test test-latest lint bench dataset train dense evaluate clutter clean

install:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# The CPU build of torch first: a looser requirement would pull a multi-GB CUDA build.
	$(BIN)/pip install torch==2.13.0
	# The tested versions of everything else (constraints.txt), then this project with its extras.
	$(BIN)/pip install -c constraints.txt -e ".[dev]"

test:
	$(BIN)/python -m pytest

# Drift, early: the newest release of every dependency this Python can take (no constraints.txt;
# torch stays at the CPU build), in its own environment, then the suite. Its versions land in
# .venv-latest/versions.txt; move constraints.txt to them once the suite is green.
LATEST := .venv-latest
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/pip install --upgrade pip
	$(LATEST)/bin/pip install torch==2.13.0
	$(LATEST)/bin/pip install --upgrade --upgrade-strategy eager torch==2.13.0 -e ".[dev]"
	$(LATEST)/bin/pip freeze --exclude-editable > $(LATEST)/versions.txt
	DEXGEN_REQUIRE_EXTRAS=1 $(LATEST)/bin/python -m pytest -p no:cacheprovider

lint:
	$(BIN)/ruff check dexgen gqcnn tests benchmarks studies

bench:
	$(BIN)/python -m benchmarks.bench_quality
	$(BIN)/python -m benchmarks.bench_labels
	$(BIN)/python -m benchmarks.bench_render
	$(BIN)/python -m benchmarks.bench_dataset
	$(BIN)/python -m benchmarks.bench_on_policy
	$(BIN)/python -m benchmarks.bench_train
	$(BIN)/python -m benchmarks.bench_plan
	$(BIN)/python -m benchmarks.bench_serve
	$(BIN)/python -m benchmarks.bench_physics

TRAIN_OBJECTS ?= 600
HELDOUT_OBJECTS ?= 50
WORKERS ?= 2

data/meshes/train/manifest.json:
	$(BIN)/dexgen meshes generate data/meshes/train -n $(TRAIN_OBJECTS) -s 0 --workers $(WORKERS)

data/meshes/heldout/manifest.json:
	$(BIN)/dexgen meshes generate data/meshes/heldout -n $(HELDOUT_OBJECTS) -s 1 --workers $(WORKERS)

# The gripper and camera (configs/setups/SETUP.yaml): dexnet2 (Dex-Net 2.0's, the default) or
# robotiq_d435. Each setup has its own folders: dexnet2's are data/*/default, another's
# data/*/SETUP.
SETUP ?= dexnet2
RUN := $(if $(filter dexnet2,$(SETUP)),default,$(SETUP))
DATASET := data/datasets/$(RUN)
MODEL := data/models/$(RUN)

# The default dataset from the built-in procedural objects (no download); resumable.
dataset: data/meshes/train/manifest.json data/meshes/heldout/manifest.json
	$(BIN)/dexgen generate configs/default.yaml --setup $(SETUP) --out $(DATASET) --workers $(WORKERS)
	$(BIN)/dexgen inspect $(DATASET) > $(DATASET)/inspect.txt
	$(BIN)/dexgen show $(DATASET) --out $(DATASET)/datapoints.png
	tail -n 1 $(DATASET)/inspect.txt

# The default GQ-CNN: pretrained on every row of the default dataset, then fine-tuned on the
# planner's own candidates (its image-sampled rows); then its analysis. Resumes an interrupted run.
train:
	test -f $(DATASET)/manifest.json || $(MAKE) dataset
	$(BIN)/gqcnn train configs/train.yaml --dataset $(DATASET) --out $(MODEL)_pretrained --resume
	$(BIN)/gqcnn train configs/finetune.yaml --init-from $(MODEL)_pretrained --dataset $(DATASET) --out $(MODEL) --resume
	$(BIN)/gqcnn analyze $(MODEL) $(DATASET) > $(MODEL)/analysis_stdout.json
	python3 -c "import json; s=json.load(open('$(MODEL)/analysis.json')); print({k: s[k] for k in ('gqcnn', 'logistic_baseline')})"

# The dense policy's network: the default dataset's rows with their crops cut again as the image
# lies, and the GQ-CNN with angular bins trained on them, then fine-tuned on the planner's
# candidates (about 15 min on 2 cores); then
# `make evaluate DENSE=data/models/angular_$(RUN)` runs the dense policy beside the CEM.
dense:
	test -f $(DATASET)/manifest.json || $(MAKE) dataset
	test -f $(DATASET)_unturned/manifest.json || $(BIN)/dexgen recrop $(DATASET) $(DATASET)_unturned --no-rotate --workers $(WORKERS)
	$(BIN)/gqcnn train configs/train_angular.yaml --dataset $(DATASET)_unturned --out data/models/angular_$(RUN)_pretrained --resume
	$(BIN)/gqcnn train configs/finetune_angular.yaml --init-from data/models/angular_$(RUN)_pretrained --dataset $(DATASET)_unturned --out data/models/angular_$(RUN) --resume

# The policy and its baselines on the built-in held-out procedural objects, with the model's
# setup (its camera takes the trial images, its gripper is judged). The ruler is MuJoCo: every
# policy's planned grasp and 8 first-round candidates per trial are executed (extra [physics]);
# the report opens with the plans that hold beside the physical oracle, then the ranking against
# what holds; the analytic figures (100 robust samples) follow.
evaluate:
	test -f $(MODEL)/baseline_logistic.json || $(MAKE) train
	$(BIN)/gqcnn evaluate $(MODEL) --meshes data/meshes/heldout --trials 200 --seed 0 --workers $(WORKERS) --ground-truth physics --physics-candidates 8 --robust-samples 100 $(if $(DENSE),--dense-model $(DENSE)) --out data/evaluations/$(RUN)
	head -19 data/evaluations/$(RUN)/report.md

# Clutter removal on the built-in held-out procedural objects: pile and packed heaps of 5,
# CLUTTER_ROUNDS rounds each, every grasp executed in MuJoCo; the GQ-CNN beside the logistic
# baseline, a random candidate and the physical oracle (GSR and DR). About 10 min on 2 cores.
CLUTTER_ROUNDS ?= 50
clutter:
	test -f $(MODEL)/baseline_logistic.json || $(MAKE) train
	for scene in pile packed; do \
	  $(BIN)/gqcnn clutter $(MODEL) --meshes data/meshes/heldout --scene $$scene --objects 5 --rounds $(CLUTTER_ROUNDS) --seed 0 --workers $(WORKERS) --out data/clutter/$(RUN)_$$scene || exit 1; \
	  sed -n 7,12p data/clutter/$(RUN)_$$scene/report.md; \
	done

clean:
	rm -rf $(VENV) $(LATEST) build *.egg-info

# Every target sets the workspace up first (tools/setup.sh: a no-op when nothing changed),
# then runs inside tools/env.sh: the venv, the built workspace and the ROS variables.
#   make lint                          make test [PYTEST_ARGS="-m 'not slow'"]
#   make run [ARGS="--steps 500"]      make train [ARGS="..."]      make bench
#   make experiments [PRESET=quick|full] [ARGS="--jobs 2"] [ARGS="--scheduler tcp://HOST:8786"]
#   make game [ARGS="--robot comfort --port 8080"]      make bots [ARGS="--count 12 --part1-s 160"]
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := test

ARGS ?=
PYTEST_ARGS ?=
IN_ENV := source tools/env.sh &&

.PHONY: setup lint test run bench train train-walkers experiments faults game bots clean distclean

setup:
	@bash tools/setup.sh

# ruff over src/ tests/ benchmarks/ tools/ (ruff.toml), mypy --strict (mypy.ini) over every package
# (vendored messages aside); CI (.ci/run) runs it before the tests.
MYPY_PACKAGES := crowd_wiring crowd_bags personality_estimator crowd_sim_node active_planner crowd_adapters crowd_study crowd_tools
lint: setup
	@$(IN_ENV) ruff check && mypy $(addprefix -p ,$(MYPY_PACKAGES))

# pytest exits 5 when it ran no test (none collected, or all deselected by -m): not a failure.
test: setup
	@bash tools/browser.sh
	@$(IN_ENV) { python -m pytest $(PYTEST_ARGS) || rc=$$?; \
	  if [ "$${rc:-0}" = 5 ]; then echo "make test: pytest ran no test"; exit 0; fi; \
	  exit "$${rc:-0}"; }

run: setup
	@$(IN_ENV) python -m crowd_tools.main_job $(ARGS)

bench: setup
	@$(IN_ENV) shopt -s nullglob; benches=(benchmarks/bench_*.py); \
	  if [ $${#benches[@]} = 0 ]; then echo "make bench: no benchmarks/bench_*.py"; fi; \
	  for bench in "$${benches[@]}"; do echo "== $$bench"; python "$$bench"; done

# The user study's game: serves the start page on http://127.0.0.1:8080/, then one session
# (trial, part I, part II) into sessions/<participant>-<time>/ (bag/ + session.yaml).
game: setup
	@$(IN_ENV) python -m crowd_study.play $(ARGS)

# Synthetic participants play part I into sessions/bots/, then `study` prints and saves the tables.
bots: setup
	@$(IN_ENV) python -m crowd_study.bots $(ARGS)

# Injects faults into a live estimator + planner graph and prints case | expected | observed | ok.
faults: setup
	@$(IN_ENV) python tools/fault_injection.py $(ARGS)

# Reproduces the shipped behaviour model: ORCA training and held-out sets, training with the
# squared error (the model predicts the mean velocity), a fine-tuning with the error length
# (L1: the median velocity, which free walkers keep to), a second fine-tuning on a set with a
# probing robot and counterfactual labels (ORCA's velocity for the same person in the same
# state with two other personalities: what makes the model's predictions depend on phi at a
# given state; in half of its episodes the humans walk with the simulator's heading noise, so
# that a wavering track does not read as a slow person), then the likelihood calibration on the held-out set. About 20 minutes on 2 cores.
MODEL ?= src/personality_estimator/personality_estimator/models/behaviour.pt
DATA_DIR ?= data
train: setup
	@$(IN_ENV) python -m crowd_tools.dataset --out $(DATA_DIR)/orca_train.npz --episodes 160 --seed 0 && \
	  python -m crowd_tools.dataset --out $(DATA_DIR)/orca_heldout.npz --episodes 30 --seed 1 && \
	  python -m crowd_tools.dataset --out $(DATA_DIR)/orca_counterfactual.npz --episodes 160 --seed 3 \
	    --probing-share 0.5 --near-robot-first --counterfactuals 2 --heading-noise-share 0.5 && \
	  python -m personality_estimator.train --data $(DATA_DIR)/orca_train.npz --out $(DATA_DIR)/behaviour_l2.pt \
	    --max-epochs 60 --patience-epochs 8 --batch-size 1024 --learning-rate 2e-3 $(ARGS) && \
	  python -m personality_estimator.train --data $(DATA_DIR)/orca_train.npz --out $(DATA_DIR)/behaviour_l1.pt \
	    --init $(DATA_DIR)/behaviour_l2.pt --loss l1 --max-epochs 6 --patience-epochs 8 --batch-size 1024 \
	    --learning-rate 5e-4 $(ARGS) && \
	  python -m personality_estimator.train --data $(DATA_DIR)/orca_counterfactual.npz --out $(MODEL) \
	    --init $(DATA_DIR)/behaviour_l1.pt --loss l1 --max-epochs 8 --patience-epochs 3 --batch-size 1024 \
	    --learning-rate 1e-3 --num-threads 2 $(ARGS) && \
	  python -m crowd_tools.calibrate --model $(MODEL) --data $(DATA_DIR)/orca_heldout.npz && \
	  python -m crowd_tools.calibrate --model $(MODEL) --distance-bands

# The model for real pedestrians (estimator model_path 'walkers'): trained with the L1 loss, from
# the simulation model's weights, on crowds in the walkers' personality space (speed, planning
# horizon and radius re-fitted to real walking; see personality.py) whose people stop to stand a
# while (once a minute on average, 1-20 s) and change velocity gradually (relaxation time 0.5 s),
# with the own speed among the model's inputs; the probing robot, counterfactual labels and heading
# noise as in the last stage above; then the likelihood calibration on a held-out walkers' crowd.
# About 15 minutes on 2 cores.
WALKERS_MODEL ?= src/personality_estimator/personality_estimator/models/walkers.pt
WALKERS_CROWD = --personality-space walkers --stop-rate-per-min 1 --inertia-s 0.5 --own-speed
train-walkers: setup
	@$(IN_ENV) python -m crowd_tools.dataset --out $(DATA_DIR)/walkers_train.npz --episodes 160 --seed 5 $(WALKERS_CROWD) \
	    --probing-share 0.5 --near-robot-first --counterfactuals 2 --heading-noise-share 0.5 && \
	  python -m crowd_tools.dataset --out $(DATA_DIR)/walkers_heldout.npz --episodes 30 --seed 6 $(WALKERS_CROWD) && \
	  python -m personality_estimator.train --data $(DATA_DIR)/walkers_train.npz --out $(WALKERS_MODEL) \
	    --init $(MODEL) --loss l1 --max-epochs 12 --patience-epochs 3 --batch-size 1024 \
	    --learning-rate 1e-3 --num-threads 2 $(ARGS) && \
	  python -m crowd_tools.calibrate --model $(WALKERS_MODEL) --data $(DATA_DIR)/walkers_heldout.npz

# The paper's simulation experiments through the orchestrator, evaluated from the bags into
# RESULTS.md (full) or results/$(PRESET)/RESULTS.md (others) with the plots in results/$(PRESET)/; complete runs under bags/experiments/ or recorded in results/$(PRESET)/runs/ are skipped (resume).
# Each run is a Dask task: a local cluster of --jobs workers, or the cluster of --scheduler.
PRESET ?= quick
experiments: setup
	@$(IN_ENV) python -m crowd_tools.experiments --preset $(PRESET) $(ARGS)

# Build outputs only; the venv (slow to recreate) stays. distclean removes it too.
clean:
	rm -rf build install log .pytest_cache

distclean: clean
	rm -rf .venv .setup.lock

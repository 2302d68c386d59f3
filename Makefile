# Every target sets the workspace up first (tools/setup.sh: a no-op when nothing changed),
# then runs inside tools/env.sh: the venv, the built workspace and the ROS variables.
#   make test [PYTEST_ARGS="-m 'not slow'"]
#   make run [ARGS="--steps 500"]      make train [ARGS="..."]      make bench
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := test

ARGS ?=
PYTEST_ARGS ?=
IN_ENV := source tools/env.sh &&

.PHONY: setup test run bench train clean distclean

setup:
	@bash tools/setup.sh

# pytest exits 5 when it ran no test (none collected, or all deselected by -m): not a failure.
test: setup
	@$(IN_ENV) { python -m pytest $(PYTEST_ARGS) || rc=$$?; \
	  if [ "$${rc:-0}" = 5 ]; then echo "make test: pytest ran no test"; exit 0; fi; \
	  exit "$${rc:-0}"; }

run: setup
	@$(IN_ENV) python -m crowd_sim_node.orchestrate --config config/default.yaml $(ARGS)

bench: setup
	@$(IN_ENV) shopt -s nullglob; benches=(benchmarks/bench_*.py); \
	  if [ $${#benches[@]} = 0 ]; then echo "make bench: no benchmarks/bench_*.py"; fi; \
	  for bench in "$${benches[@]}"; do echo "== $$bench"; python "$$bench"; done

train: setup
	@$(IN_ENV) python -m personality_estimator.train $(ARGS)

# Build outputs only; the venv (slow to recreate) stays. distclean removes it too.
clean:
	rm -rf build install log .pytest_cache

distclean: clean
	rm -rf .venv .setup.lock

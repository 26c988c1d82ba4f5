# Bellmanian Bandit Network reproduction.  `make` lists the targets.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.bbn-env
export MPLBACKEND := Agg
export PYTHONHASHSEED := 0

# The interpreter: PYTHON=python3.12 (a name on PATH or a path), else the newest of Python 3.13, 3.12,
# 3.11 on PATH that runs (a pyenv shim of a version that is not selected does not run).
ifeq ($(origin PYTHON),undefined)
PYTHON = $(firstword $(foreach v,3.13 3.12 3.11,$(shell python$(v) -c 'print("python$(v)")' 2>/dev/null)))
endif
# The installer: uv (pinned, installed into build/uv by pip the first time; pip when that fails), or pip.
INSTALLER ?= uv
UV_VERSION := 0.13.15
export INSTALLER UV_VERSION
# The quick test selection of `make test-matrix`: all but the notebooks and the full regeneration.
QUICK_TESTS := --ignore=tests/test_notebooks.py --ignore=tests/test_regeneration.py

.DEFAULT_GOAL := help
.PHONY: help venv figures data test test-matrix bench lab kernel clean clean-data FORCE

help: ## list the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  make %-12s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

# env/venv.sh returns at once when .venv matches the interpreter, environment file and pyproject.toml,
# and rewrites $(STAMP) only when it (re)built .venv, so targets below re-run only then.
$(STAMP): FORCE
	@env/venv.sh $(VENV) "$(PYTHON)"

venv: $(STAMP) ## create .venv from environment.txt, or rebuild it when the Python or the pins changed (automatic)

data: $(STAMP) ## run the three experiments (20 runs x 3000 steps, all agents) into data/
	@for e in stationary single-change periodic-change; do $(PY) -m bbn run $$e || exit $$?; done

NOTEBOOKS := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
EXECUTED := build/notebooks.executed

figures: $(EXECUTED) ## execute notebooks/NN_*.ipynb in place: data/ (cached) and figures/ (the main job)

# Only the notebooks that changed run again; all of them when src/, the environment, data/ or figures/ changed
# (a deleted data file or figure changes its directory).  bbn.notebooks prints each wall time and the total.
$(EXECUTED): $(STAMP) $(NOTEBOOKS) $(wildcard src/bbn/*.py src/bbn/*/*.py) data/ figures/
	$(PY) -m bbn.notebooks $(if $(filter-out $(NOTEBOOKS),$?),$(NOTEBOOKS),$(filter $(NOTEBOOKS),$?))
	@mkdir -p $(@D) && touch $@

test: $(STAMP) ## run the test suite (unit, property, CLI, doctests, quick notebooks)
	$(PY) -m pytest

bench: $(STAMP) ## print agent-steps per second of every agent and the experiments' wall time
	$(PY) -m bbn.bench

test-matrix: ## the quick tests under every supported Python on PATH (3.11, 3.12, 3.13), each in build/venv-X.Y
	@env/test-matrix.sh $(QUICK_TESTS)

lab: $(STAMP) ## open Jupyter Lab on the notebooks with the project's environment
	$(PY) -m jupyter lab $(if $(filter 0,$(shell id -u)),--allow-root) notebooks/

kernel: $(STAMP) ## register .venv as the Jupyter kernel "bbn" (for VS Code or a Jupyter of your own)
	$(PY) -m ipykernel install --user --name bbn --display-name "Python (bbn .venv)"

clean-data: ## delete generated data files (figures and committed data come back with make figures)
	rm -f data/*.npz data/*.json

clean: ## delete the virtual environments and the bootstrapped uv
	rm -rf $(VENV) build/uv build/venv-3.*

FORCE:

# Bellmanian Bandit Network reproduction.  `make` lists the targets.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-from-environment.txt
export MPLBACKEND := Agg
export PYTHONHASHSEED := 0

.DEFAULT_GOAL := help
.PHONY: help venv figures data test bench lab clean clean-data

help: ## list the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  make %-12s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

$(STAMP): environment.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r environment.txt
	@touch $@

venv: $(STAMP) ## create .venv from environment.txt (automatic for every target below)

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

lab: $(STAMP) ## open Jupyter Lab on the notebooks with the project's environment
	$(PY) -m jupyter lab notebooks/

clean-data: ## delete generated data files (figures and committed data come back with make figures)
	rm -f data/*.npz data/*.json

clean: ## delete the virtual environment
	rm -rf $(VENV)
